"""Plain vectorised numpy implementation of the attention and transport error rule of DESIGN.md, over
the pose sets the core reports. The Rust metrics are checked against it (tests) and compared with it
(benchmarks)."""

from __future__ import annotations

import numpy as np

HIT_RADIUS = 0.01
TIE = 1e-12


def angle_distance(a, b, order):
    period = 2 * np.pi / order
    r = np.mod(a - b, period)
    return np.maximum(np.minimum(r, period - r), 0.0)


def segment_errors(points, thetas, starts, ends, angles, order):
    """(N, S) translation to each segment and rotation error against its angle."""
    ab = ends - starts  # (S, 2)
    len2 = np.einsum("sd,sd->s", ab, ab)
    ap = points[:, None, :] - starts[None, :, :]  # (N, S, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(len2 > 0, np.einsum("nsd,sd->ns", ap, ab) / len2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    nearest = starts[None] + t[..., None] * ab[None]
    trans = np.linalg.norm(points[:, None, :] - nearest, axis=-1)
    if order is None:
        return trans, np.zeros_like(trans)
    return trans, angle_distance(thetas[:, None], angles[None, :], order)


def arc_errors(points, thetas, centre, radius, arcs, order, offset=0.0):
    """(N,) translation and rotation against one arc set (gripper angle = polar angle + offset)."""
    d = points - np.asarray(centre)
    if radius == 0.0:
        rot = np.full(len(points), np.pi)
        for s, e in arcs:
            period = 2 * np.pi / order
            if e - s >= period:
                rot[:] = 0.0
                continue
            r = np.mod(thetas - (s + offset), period)
            inside = r <= e - s
            edge = np.minimum(angle_distance(thetas, s + offset, order), angle_distance(thetas, e + offset, order))
            rot = np.minimum(rot, np.where(inside, 0.0, edge))
        return np.linalg.norm(d, axis=1), rot
    phi = np.arctan2(d[:, 1], d[:, 0])
    on = np.zeros(len(points), bool)
    for s, e in arcs:
        on |= (e - s >= 2 * np.pi) | (np.mod(phi - s, 2 * np.pi) <= e - s)
    ends = np.array([x for arc in arcs for x in arc])
    nearest_end = ends[np.argmin(angle_distance(phi[:, None], ends[None, :], 1), axis=1)]
    q_phi = np.where(on, phi, nearest_end)
    q = radius * np.stack([np.cos(q_phi), np.sin(q_phi)], axis=1)
    return np.linalg.norm(d - q, axis=1), angle_distance(thetas, q_phi + offset, order)


def best(trans, rot):
    """The rule over (N, S) candidates: smallest rotation among hits (ties: nearer), else nearest."""
    hit_any = (trans < HIT_RADIUS).any(axis=1)
    rot_hit = np.where(trans < HIT_RADIUS, rot, np.inf)
    r_min = rot_hit.min(axis=1, initial=np.inf)
    tie = rot_hit <= r_min[:, None] + TIE
    t_hit = np.where(tie, trans, np.inf).min(axis=1)
    t_min = trans.min(axis=1)
    near = trans <= t_min[:, None] + TIE
    r_near = np.where(near, rot, np.inf).min(axis=1)
    return np.where(hit_any, t_hit, t_min), np.where(hit_any, r_min, r_near), hit_any


def attention_error(segments, picks):
    """segments: p3.GraspSegment list; picks (N, 3). Returns (mm, deg, hit)."""
    points, thetas = picks[:, :2], picks[:, 2]
    columns_t, columns_r = [], []
    lines = [s for s in segments if s.kind == "segment"]
    if lines:
        t, r = segment_errors(
            points,
            thetas,
            np.array([s.start for s in lines]),
            np.array([s.end for s in lines]),
            np.array([s.angle for s in lines]),
            2,
        )
        columns_t.append(t)
        columns_r.append(r)
    for s in (s for s in segments if s.kind == "arc"):
        t, r = arc_errors(points, thetas, s.centre, s.radius, s.arcs, 2)
        columns_t.append(t[:, None])
        columns_r.append(r[:, None])
    t, r, hit = best(np.concatenate(columns_t, axis=1), np.concatenate(columns_r, axis=1))
    return t * 1e3, np.degrees(r), hit


def transport_error(place_poses, places):
    """place_poses: (M, 3) valid places, every symmetric turn of the object among them; places (N, 3).
    Rotations are compared over the full turn."""
    p = np.asarray(place_poses)
    t, r = segment_errors(places[:, :2], places[:, 2], p[:, :2], p[:, :2], p[:, 2], 1)
    t, r, hit = best(t, r)
    return t * 1e3, np.degrees(r), hit

"""The jaw-closing scene of p3's simulator rebuilt in pymunk (Chipmunk), an independent second engine:
an object with Coulomb table friction, two light jaws on a groove along the closing axis, each driven
towards the centre at the closing speed by a force-limited velocity constraint. Same masses, friction
coefficients, grip force, speed and time step as the rapier version (`p3.sim.SIM_PARAMS`)."""

from __future__ import annotations

import math

import numpy as np
import pymunk

import p3

JAW_MASS = 0.05  # as in the rapier version


def close_jaws(shape_name: str, object_in_gripper: p3.SE2, half_opening: float, pad_friction: float | None = None) -> tuple[bool, p3.SE2, float]:
    """(held, object pose in the gripper frame, gap between the pads) after closing."""
    params = p3.sim.SIM_PARAMS
    pad_friction = params["pad_friction"] if pad_friction is None else pad_friction
    gripper = p3.Gripper()
    shape = p3.shapes.get(shape_name)
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.iterations = 30
    # Metre-scale bodies: a small slop, and overlaps corrected within a few steps (Chipmunk's defaults
    # suit pixel units and let the grip force press the pads into the block).
    space.collision_slop = 1e-5
    space.collision_bias = 1e-12
    dt = params["dt"]

    outline = [tuple(p) for p in shape.outline]
    mass = params["object_mass"]
    moment = pymunk.moment_for_poly(mass, outline)
    body = pymunk.Body(mass, moment)
    body.position = (object_in_gripper.x, object_in_gripper.y)
    body.angle = object_in_gripper.theta
    # Concave outlines: convex pieces, as in the rapier collider.
    pieces = pymunk.autogeometry.convex_decomposition(outline + outline[:1], 1e-6) if len(outline) > 4 else [outline]
    for piece in pieces:
        poly = pymunk.Poly(body, [tuple(p) for p in piece])
        poly.friction = 1.0  # Chipmunk multiplies frictions: 1.0 x pad 0.8 = 0.8
        poly.elasticity = 0.0
        poly.mass = mass / len(pieces)
    body.mass, body.moment = mass, moment
    space.add(body, *body.shapes)

    # Table friction: the same Coulomb law with an elliptic force-torque limit as p3 applies, on the
    # velocities after each step (the engines are compared on contacts and constraints, not on it).
    max_impulse = params["table_friction"] * mass * params["gravity"] * dt
    max_angular = max_impulse * p3._core.friction_radius(shape_name)

    def table_friction() -> None:
        v, w = body.velocity, body.angular_velocity
        load = math.hypot(mass * v.length / max_impulse, moment * abs(w) / max_angular)
        keep = 0.0 if load <= 1.0 else 1.0 - 1.0 / load
        body.velocity, body.angular_velocity = (v.x * keep, v.y * keep), w * keep

    half_t, half_w = gripper.jaw_thickness / 2, gripper.pad_width / 2
    jaws = []
    for side in (-1.0, 1.0):
        jaw = pymunk.Body(JAW_MASS, float("inf"))
        jaw.position = (side * (half_opening + half_t), 0.0)
        box = pymunk.Poly.create_box(jaw, (2 * half_t, 2 * half_w))
        box.friction, box.elasticity = pad_friction, 0.0
        groove = pymunk.GrooveJoint(space.static_body, jaw, (-1.0, 0.0), (1.0, 0.0), (0.0, 0.0))
        driver = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        driver.velocity = (-side * params["closing_speed"], 0.0)
        drive = pymunk.PivotJoint(driver, jaw, (0, 0), (0, 0))
        drive.max_bias, drive.max_force = 0.0, params["grip_force"]
        space.add(jaw, box, groove, driver, drive)
        jaws.append(jaw)

    steps = int(2 * half_opening / (params["closing_speed"] * dt)) + 200
    rest = 0.02 * params["closing_speed"]
    settled = 0
    for _ in range(steps):
        space.step(dt)
        table_friction()
        still = all(abs(j.velocity.x) < rest for j in jaws) and body.velocity.length < rest
        settled = settled + 1 if still else 0
        if settled >= 100:
            break
    gap = jaws[1].position.x - jaws[0].position.x - gripper.jaw_thickness
    touching = [bool(space.shape_query(next(iter(j.shapes)))) for j in jaws]
    held = all(touching) and gap > 1e-4
    return held, p3.SE2(body.position.x, body.position.y, body.angle), gap


def misalignment_grid() -> list[tuple[float, float, float]]:
    """Offsets (dx along the closing axis, dy along the pads, dtheta) of a pick from a centred one."""
    return [(dx, dy, dt) for dx in (-0.01, -0.004, 0.0, 0.006, 0.01) for dy in (0.0, 0.004) for dt in np.radians([-20, -8, 0, 5, 15, 20])]

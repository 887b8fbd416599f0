//! Rendering of 2.5D scenes: prisms (a footprint between a base and a top height) on a table.
//!
//! - [`ortho`]: the exact top-down heightmap and colormap on the workspace grid, sampled at pixel
//!   centres: for speed and for tests.
//! - [`camera`]: a pinhole camera's colour and depth images, ray-cast against the tops and side walls
//!   of the prisms and the table, with optional Gaussian depth noise. Fused with
//!   [`crate::projection::fuse`], these give what a real camera pipeline gives the networks.
//!
//! The table is drawn 10 micrometres above z = 0 so that rounding in a float32 depth image never moves
//! it below the workspace's `z_min` (points below it are dropped by the heightmap rule).

use rayon::prelude::*;

use crate::oracle::SplitMix64;
use crate::polygon::{self, Point};
use crate::projection::{Camera, Heightmap};
use crate::shapes::Footprint;
use crate::workspace::Workspace;

/// Height at which the table is drawn (metres).
pub const TABLE_Z: f64 = 1e-5;
pub const TABLE_COLOR: [u8; 3] = [96, 92, 88];
/// Side walls are drawn darker than tops, as under a light from above.
const SIDE_SHADE: f64 = 0.7;

/// One prism of a scene, in the world frame.
#[derive(Clone, Debug)]
pub struct Prism {
    pub footprint: Footprint,
    pub base: f64,
    pub top: f64,
    pub color: [u8; 3],
    centre: Point,
    radius: f64,
    bbox: [f64; 4],
}

impl Prism {
    pub fn new(footprint: Footprint, base: f64, top: f64, color: [u8; 3]) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for p in &footprint.outer {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        let centre = [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
        let radius = footprint
            .outer
            .iter()
            .map(|p| polygon::norm(polygon::sub(*p, centre)))
            .fold(0.0, f64::max);
        Prism {
            footprint,
            base,
            top,
            color,
            centre,
            radius,
            bbox: [x0, y0, x1, y1],
        }
    }
}

/// The exact top-down view: per pixel centre, the top of the highest prism there (the table elsewhere).
pub fn ortho(prisms: &[Prism], ws: &Workspace) -> Heightmap {
    let (rows, cols) = ws.shape();
    let z_min = ws.bounds()[2][0];
    let mut height = vec![(TABLE_Z - z_min) as f32; rows * cols];
    let mut color: Vec<u8> = TABLE_COLOR
        .iter()
        .copied()
        .cycle()
        .take(rows * cols * 3)
        .collect();
    let mut best = vec![TABLE_Z; rows * cols];
    for prism in prisms {
        let [x0, y0, x1, y1] = prism.bbox;
        let (r0, c0) = ws.world_to_pixel(x0, y0);
        let (r1, c1) = ws.world_to_pixel(x1, y1);
        for r in r0.max(0)..=r1.min(rows as i64 - 1) {
            for c in c0.max(0)..=c1.min(cols as i64 - 1) {
                let (x, y) = ws.pixel_to_world(r as f64, c as f64);
                let i = r as usize * cols + c as usize;
                if prism.top > best[i] && prism.footprint.contains([x, y]) {
                    best[i] = prism.top;
                    height[i] = (prism.top - z_min) as f32;
                    color[3 * i..3 * i + 3].copy_from_slice(&prism.color);
                }
            }
        }
    }
    Heightmap {
        rows,
        cols,
        height,
        color,
    }
}

/// The nearest hit of the ray `o + t d` (t > 0) on a prism's top or side walls, with its shading.
fn hit_prism(p: &Prism, o: [f64; 3], d: [f64; 3]) -> Option<(f64, f64)> {
    if d[2] >= 0.0 {
        return None; // looking up: the cameras of p3 look down
    }
    // The t interval in which the ray is between base and top.
    let (t_top, t_base) = ((p.top - o[2]) / d[2], (p.base - o[2]) / d[2]);
    if t_base <= 0.0 {
        return None;
    }
    // Bounding-circle rejection: the xy segment between t_top and t_base must pass near the centre.
    let a = [o[0] + t_top * d[0], o[1] + t_top * d[1]];
    let b = [o[0] + t_base * d[0], o[1] + t_base * d[1]];
    if polygon::point_segment_distance(p.centre, a, b).0 > p.radius {
        return None;
    }
    if t_top > 0.0 && p.footprint.contains(a) {
        return Some((t_top, 1.0));
    }
    // Side walls: the first crossing of the xy segment a -> b with a boundary edge.
    let ab = polygon::sub(b, a);
    let mut best: Option<f64> = None;
    for (e0, e1) in p.footprint.edges() {
        let e = polygon::sub(e1, e0);
        let denom = polygon::cross(ab, e);
        if denom.abs() < 1e-15 {
            continue;
        }
        let w = polygon::sub(e0, a);
        let s = polygon::cross(w, e) / denom; // along a -> b
        let u = polygon::cross(w, ab) / denom; // along the edge
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&u) {
            let t = t_top + s * (t_base - t_top);
            if t > 0.0 && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    }
    best.map(|t| (t, SIDE_SHADE))
}

/// The image rectangle `[u0, u1] x [v0, v1]` (pixels, inclusive) that a prism's bounding box projects
/// into; the whole image when part of the box lies behind the camera.
fn image_box(p: &Prism, cam: &Camera) -> [f64; 4] {
    let (h, w) = cam.image_size();
    let whole = [0.0, w as f64, 0.0, h as f64];
    let t = cam.pose();
    let k = cam.intrinsics();
    let [x0, y0, x1, y1] = p.bbox;
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for &x in &[x0, x1] {
        for &y in &[y0, y1] {
            for &z in &[p.base, p.top] {
                // World to camera: R^T (p - o).
                let d = [x - t[(0, 3)], y - t[(1, 3)], z - t[(2, 3)]];
                let c: Vec<f64> = (0..3)
                    .map(|i| t[(0, i)] * d[0] + t[(1, i)] * d[1] + t[(2, i)] * d[2])
                    .collect();
                if c[2] <= 1e-6 {
                    return whole;
                }
                let (xn, yn) = (c[0] / c[2], c[1] / c[2]);
                let (u, v) = (
                    k[(0, 0)] * xn + k[(0, 1)] * yn + k[(0, 2)],
                    k[(1, 1)] * yn + k[(1, 2)],
                );
                b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
            }
        }
    }
    // One pixel of margin against rounding at the edges.
    [b[0] - 1.0, b[1] + 1.0, b[2] - 1.0, b[3] + 1.0]
}

/// Colour `(H, W, 3)` and depth `(H, W)` images of `camera` looking at `prisms` on the table; depth is
/// along the optical axis (metres), with Gaussian noise of `depth_noise` metres when positive.
///
/// Each prism is tested only by the rays inside the image rectangle its bounding box projects into.
pub fn camera(prisms: &[Prism], cam: &Camera, depth_noise: f64, seed: u64) -> (Vec<u8>, Vec<f32>) {
    let (h, w) = cam.image_size();
    let k = cam.intrinsics();
    let t = cam.pose();
    let (fx, fy, cx, cy, skew) = (k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)], k[(0, 1)]);
    let o = [t[(0, 3)], t[(1, 3)], t[(2, 3)]];
    let boxes: Vec<[f64; 4]> = prisms.iter().map(|p| image_box(p, cam)).collect();
    let mut color = vec![0u8; h * w * 3];
    let mut depth = vec![0f32; h * w];
    color
        .par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, (crow, drow))| {
            let mut rng = SplitMix64::new(seed ^ (v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let vf = v as f64;
            let in_row: Vec<usize> = (0..prisms.len())
                .filter(|&i| boxes[i][2] <= vf && vf <= boxes[i][3])
                .collect();
            let yn = (vf - cy) / fy;
            // The world direction of a ray per unit of depth (camera z = 1) is `t0 * xn + row`, where
            // `row` holds the terms that stay the same along the image row.
            let row = [
                t[(0, 1)] * yn + t[(0, 2)],
                t[(1, 1)] * yn + t[(1, 2)],
                t[(2, 1)] * yn + t[(2, 2)],
            ];
            let (inv_fx, x_offset) = (1.0 / fx, cx + skew * yn);
            for u in 0..w {
                let uf = u as f64;
                let xn = (uf - x_offset) * inv_fx;
                let d = [
                    t[(0, 0)] * xn + row[0],
                    t[(1, 0)] * xn + row[1],
                    t[(2, 0)] * xn + row[2],
                ];
                let mut best: Option<(f64, f64, [u8; 3])> = None;
                if d[2] < 0.0 {
                    best = Some(((TABLE_Z - o[2]) / d[2], 1.0, TABLE_COLOR));
                }
                for &i in &in_row {
                    if uf < boxes[i][0] || uf > boxes[i][1] {
                        continue;
                    }
                    if let Some((tp, shade)) = hit_prism(&prisms[i], o, d)
                        && best.is_none_or(|b| tp < b.0)
                    {
                        best = Some((tp, shade, prisms[i].color));
                    }
                }
                if let Some((tp, shade, rgb)) = best.filter(|b| b.0 > 0.0) {
                    let noise = if depth_noise > 0.0 {
                        depth_noise * gaussian(&mut rng)
                    } else {
                        0.0
                    };
                    drow[u] = (tp + noise) as f32;
                    let px = &mut crow[3 * u..3 * u + 3];
                    if shade == 1.0 {
                        px.copy_from_slice(&rgb); // the table and every top face
                    } else {
                        // Round half up through truncation (both non-negative): `round` is a libm call
                        // on baseline x86-64.
                        for c in 0..3 {
                            px[c] = (f64::from(rgb[c]) * shade + 0.5) as u8;
                        }
                    }
                }
            }
        });
    (color, depth)
}

/// A standard normal sample (Box-Muller).
fn gaussian(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

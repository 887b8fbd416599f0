//! From RGB-D cameras to the networks' input: pinhole back-projection of depth images, points to a
//! heightmap and colormap on the [`Workspace`] grid, and fusion of several cameras.
//!
//! Image conventions: pixel `(v, u)` is row `v`, column `u`, with integer coordinates at pixel centres
//! (so `cx = 320` is the middle of a 640-pixel-wide image). The camera frame is the optical one: z
//! forward along the view, x right, y down. A [`Camera`]'s pose maps camera-frame points to the world.
//! A depth of 0, a negative depth, NaN or inf marks an invalid pixel.
//!
//! Heightmap rule: a cell's height is `z - z_min` of the highest point falling into it (half-open
//! bounds on every axis) and its colour is that point's colour; empty cells are 0. Ties go to the point
//! that comes later (in camera order, then row-major pixel order), so the result never depends on
//! thread scheduling.

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use rayon::prelude::*;

use crate::error::{Error, Result, ensure_finite, ensure_rows};
use crate::workspace::Workspace;

/// A pinhole camera: 3x3 intrinsics `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` (pixels), a 4x4
/// camera-to-world pose (metres) and the image size `(height, width)` in pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    intrinsics: Matrix3<f64>,
    pose: Matrix4<f64>,
    image_size: (usize, usize),
}

/// The inverse pinhole model, precomputed: `y_n = (v - cy) / fy`, `x_n = (u - cx - s*y_n) / fx`.
#[derive(Clone, Copy, Debug)]
struct PixelRays {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    skew: f64,
}

impl PixelRays {
    fn try_from_intrinsics(k: &Matrix3<f64>) -> Result<Self> {
        ensure_finite("intrinsics", k.as_slice())?;
        let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
        if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
            return Err(Error::invalid(
                "intrinsics",
                format!(
                    "expected a pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got \
                     rows [{}, {}, {}] and [{}, {}, {}]",
                    k[(1, 0)],
                    k[(1, 1)],
                    k[(1, 2)],
                    k[(2, 0)],
                    k[(2, 1)],
                    k[(2, 2)]
                ),
            ));
        }
        if fx.abs() < 1e-9 || fy.abs() < 1e-9 {
            return Err(Error::invalid(
                "intrinsics",
                format!("singular: the focal lengths must be non-zero, got fx = {fx}, fy = {fy}"),
            ));
        }
        Ok(PixelRays {
            fx,
            fy,
            cx: k[(0, 2)],
            cy: k[(1, 2)],
            skew: k[(0, 1)],
        })
    }

    /// The camera-frame point seen at pixel `(v, u)` with depth `d` (valid depth only).
    #[inline]
    fn point(&self, v: usize, u: usize, d: f64) -> [f64; 3] {
        let yn = (v as f64 - self.cy) / self.fy;
        let xn = (u as f64 - self.cx - self.skew * yn) / self.fx;
        [xn * d, yn * d, d]
    }
}

#[inline]
fn valid_depth(d: f64) -> bool {
    d.is_finite() && d > 0.0
}

impl Camera {
    /// # Errors
    /// [`Error::NonFinite`] for NaN or inf entries; [`Error::InvalidParameter`] for intrinsics that are
    /// not a non-singular pinhole matrix, a pose whose last row is not `[0, 0, 0, 1]` or whose rotation
    /// block is not a rotation (within 1e-6), or an empty image size.
    pub fn try_new(
        intrinsics: Matrix3<f64>,
        pose: Matrix4<f64>,
        image_size: (usize, usize),
    ) -> Result<Self> {
        PixelRays::try_from_intrinsics(&intrinsics)?;
        ensure_finite("pose", pose.as_slice())?;
        let last = pose.row(3);
        if last[0] != 0.0 || last[1] != 0.0 || last[2] != 0.0 || last[3] != 1.0 {
            return Err(Error::invalid(
                "pose",
                format!(
                    "the last row of a camera-to-world pose must be [0, 0, 0, 1], got [{}, {}, {}, {}]",
                    last[0], last[1], last[2], last[3]
                ),
            ));
        }
        let r = pose.fixed_view::<3, 3>(0, 0);
        let err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if err > 1e-6 || r.determinant() < 0.0 {
            return Err(Error::invalid(
                "pose",
                "the upper-left 3x3 block must be a rotation (orthonormal, det +1)",
            ));
        }
        if image_size.0 == 0 || image_size.1 == 0 {
            return Err(Error::invalid(
                "image_size",
                format!("must be positive (height, width), got {image_size:?}"),
            ));
        }
        Ok(Camera {
            intrinsics,
            pose,
            image_size,
        })
    }

    /// A camera at `position` whose orientation is given by Euler angles `(roll, pitch, yaw)` about the
    /// fixed x, y, z axes (`R = Rz(yaw) Ry(pitch) Rx(roll)`), the convention ravens' configs use.
    ///
    /// # Errors
    /// As [`Camera::try_new`].
    pub fn try_from_euler(
        intrinsics: Matrix3<f64>,
        position: [f64; 3],
        euler_xyz: [f64; 3],
        image_size: (usize, usize),
    ) -> Result<Self> {
        ensure_finite("euler angles", &euler_xyz)?;
        let r = Rotation3::from_euler_angles(euler_xyz[0], euler_xyz[1], euler_xyz[2]);
        let mut pose = Matrix4::identity();
        pose.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
        pose.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&Vector3::from(position));
        Camera::try_new(intrinsics, pose, image_size)
    }

    /// The three RealSense D415-like cameras of ravens: 480x640, fx = fy = 450, cx = 320, cy = 240,
    /// front (1, 0, 0.75), left (0, 0.5, 0.75) and right (0, -0.5, 0.75), all looking down at the
    /// workspace.
    pub fn ravens_default() -> [Camera; 3] {
        let k = Matrix3::new(450.0, 0.0, 320.0, 0.0, 450.0, 240.0, 0.0, 0.0, 1.0);
        let pi = std::f64::consts::PI;
        let make = |position, euler| {
            Camera::try_from_euler(k, position, euler, (480, 640)).expect("valid default camera")
        };
        [
            make([1.0, 0.0, 0.75], [pi / 4.0, pi, -pi / 2.0]),
            make([0.0, 0.5, 0.75], [pi / 4.5, pi, pi / 4.0]),
            make([0.0, -0.5, 0.75], [pi / 4.5, pi, 3.0 * pi / 4.0]),
        ]
    }

    pub fn intrinsics(&self) -> &Matrix3<f64> {
        &self.intrinsics
    }

    pub fn pose(&self) -> &Matrix4<f64> {
        &self.pose
    }

    /// `(height, width)` in pixels.
    pub fn image_size(&self) -> (usize, usize) {
        self.image_size
    }

    fn rays(&self) -> PixelRays {
        PixelRays::try_from_intrinsics(&self.intrinsics).expect("validated at construction")
    }
}

/// Back-projects a row-major `(rows, cols)` depth image (metres) to camera-frame points, a flat
/// `(rows, cols, 3)` buffer; invalid pixels give NaN points.
///
/// # Errors
/// [`Error::Shape`] when `depth.len() != rows * cols`; [`Error::InvalidParameter`] or
/// [`Error::NonFinite`] for bad intrinsics.
pub fn depth_to_points(
    depth: &[f64],
    rows: usize,
    cols: usize,
    intrinsics: &Matrix3<f64>,
) -> Result<Vec<f64>> {
    let rays = PixelRays::try_from_intrinsics(intrinsics)?;
    if depth.len() != rows * cols {
        return Err(Error::shape(
            "depth",
            format!("({rows}, {cols})"),
            format!("{} values", depth.len()),
        ));
    }
    let mut out = vec![f64::NAN; depth.len() * 3];
    if out.is_empty() {
        return Ok(out); // an image without pixels (and chunks of zero length are not allowed)
    }
    out.par_chunks_mut(cols * 3)
        .enumerate()
        .for_each(|(v, row)| {
            for u in 0..cols {
                let d = depth[v * cols + u];
                if valid_depth(d) {
                    row[3 * u..3 * u + 3].copy_from_slice(&rays.point(v, u, d));
                }
            }
        });
    Ok(out)
}

/// A fused heightmap and colormap, row-major on the workspace grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Heightmap {
    pub rows: usize,
    pub cols: usize,
    /// `(rows, cols)`: height above `z_min` in metres, 0 where nothing was seen.
    pub height: Vec<f32>,
    /// `(rows, cols, 3)`: colour of the highest point, black where nothing was seen.
    pub color: Vec<u8>,
}

/// Per cell, the best point so far: the highest, ties to the latest (largest order key).
struct Accumulator {
    z: Vec<f64>,
    key: Vec<u64>,
    color: Vec<[u8; 3]>,
}

impl Accumulator {
    fn new(cells: usize) -> Self {
        Accumulator {
            z: vec![f64::NEG_INFINITY; cells],
            key: vec![0; cells],
            color: vec![[0; 3]; cells],
        }
    }

    #[inline]
    fn offer(&mut self, cell: usize, z: f64, key: u64, rgb: [u8; 3]) {
        let (bz, bk) = (self.z[cell], self.key[cell]);
        if z > bz || (z == bz && key > bk) {
            self.z[cell] = z;
            self.key[cell] = key;
            self.color[cell] = rgb;
        }
    }

    fn merge(mut self, other: Accumulator) -> Accumulator {
        for c in 0..self.z.len() {
            if other.z[c] != f64::NEG_INFINITY {
                self.offer(c, other.z[c], other.key[c], other.color[c]);
            }
        }
        self
    }

    fn finish(self, ws: &Workspace) -> Heightmap {
        let z_min = ws.bounds()[2][0];
        let (rows, cols) = ws.shape();
        let mut height = vec![0.0f32; rows * cols];
        let mut color = vec![0u8; rows * cols * 3];
        for c in 0..self.z.len() {
            if self.z[c] != f64::NEG_INFINITY {
                height[c] = (self.z[c] - z_min) as f32;
                color[3 * c..3 * c + 3].copy_from_slice(&self.color[c]);
            }
        }
        Heightmap {
            rows,
            cols,
            height,
            color,
        }
    }
}

/// Work is split into about this many chunks per rayon thread, so that uneven chunks even out.
const CHUNKS_PER_THREAD: usize = 2;

/// Splits `0..n` into contiguous ranges, accumulates each in parallel and merges the results.
fn accumulate_parallel<F>(n: usize, cells: usize, fill: F) -> Accumulator
where
    F: Fn(std::ops::Range<usize>, &mut Accumulator) + Sync,
{
    let chunks = (rayon::current_num_threads() * CHUNKS_PER_THREAD).clamp(1, n.max(1));
    let step = n.div_ceil(chunks).max(1);
    (0..chunks)
        .into_par_iter()
        .map(|i| {
            let mut acc = Accumulator::new(cells);
            fill(i * step..((i + 1) * step).min(n), &mut acc);
            acc
        })
        .reduce_with(Accumulator::merge)
        .unwrap_or_else(|| Accumulator::new(cells))
}

/// Heightmap and colormap of world points: flat `(N, 3)` points (metres) and flat `(N, 3)` uint8
/// colours. Points outside the half-open bounds, and NaN points, are dropped.
///
/// # Errors
/// [`Error::Shape`] for ragged buffers or a colour count that differs from the point count.
pub fn heightmap(points: &[f64], colors: &[u8], ws: &Workspace) -> Result<Heightmap> {
    let n = ensure_rows("points", points.len(), 3)?;
    if colors.len() != points.len() {
        return Err(Error::shape(
            "colors",
            format!("({n}, 3) like the points"),
            format!("{} values", colors.len()),
        ));
    }
    let acc = accumulate_parallel(n, ws.num_cells(), |range, acc| {
        for i in range {
            let p = &points[3 * i..3 * i + 3];
            if let Some(cell) = ws.cell_index(p[0], p[1], p[2]) {
                let rgb = [colors[3 * i], colors[3 * i + 1], colors[3 * i + 2]];
                acc.offer(cell, p[2], i as u64, rgb);
            }
        }
    });
    Ok(acc.finish(ws))
}

/// Fuses several cameras' images into one heightmap: for each camera a row-major `(H, W, 3)` uint8
/// colour image and a `(H, W)` depth image in metres. The highest point over all cameras wins.
///
/// # Errors
/// [`Error::Shape`] when the counts of cameras, colour images and depth images differ, or an image does
/// not match its camera's image size.
pub fn fuse(
    cameras: &[Camera],
    colors: &[&[u8]],
    depths: &[&[f32]],
    ws: &Workspace,
) -> Result<Heightmap> {
    if colors.len() != cameras.len() || depths.len() != cameras.len() {
        return Err(Error::shape(
            "images",
            format!(
                "one colour and one depth image per camera ({})",
                cameras.len()
            ),
            format!("{} colour and {} depth images", colors.len(), depths.len()),
        ));
    }
    let mut offsets = Vec::with_capacity(cameras.len() + 1);
    offsets.push(0usize);
    for (i, cam) in cameras.iter().enumerate() {
        let (h, w) = cam.image_size();
        if depths[i].len() != h * w {
            return Err(Error::shape(
                &format!("depths[{i}]"),
                format!("({h}, {w})"),
                format!("{} values", depths[i].len()),
            ));
        }
        if colors[i].len() != h * w * 3 {
            return Err(Error::shape(
                &format!("colors[{i}]"),
                format!("({h}, {w}, 3)"),
                format!("{} values", colors[i].len()),
            ));
        }
        offsets.push(offsets[i] + h * w);
    }
    let transforms: Vec<(PixelRays, Matrix4<f64>)> =
        cameras.iter().map(|c| (c.rays(), *c.pose())).collect();
    let seeing: Vec<Vec<(usize, usize)>> = cameras.iter().map(|c| columns_seeing(c, ws)).collect();
    let total = *offsets.last().expect("offsets start with 0");

    let acc = accumulate_parallel(total, ws.num_cells(), |range, acc| {
        // Copies, not references: the accumulator's writes could alias anything behind a reference,
        // so the compiler would reload the transform and the bounds for every point.
        let ws = *ws;
        // A range may span cameras and start or end inside an image row; walk it row by row so the
        // per-row terms of the pinhole model are computed once.
        let mut start = range.start;
        while start < range.end {
            let cam = offsets.partition_point(|&o| o <= start) - 1;
            let (rays, t) = transforms[cam];
            let w = cameras[cam].image_size().1;
            let (depth, color) = (depths[cam], colors[cam]);
            let local = start - offsets[cam];
            let (v, u0) = (local / w, local % w);
            let u1 = w.min(u0 + (range.end - start));
            let yn = (v as f64 - rays.cy) / rays.fy;
            // Only the columns whose rays meet the workspace: every other point would be dropped.
            let (first, end) = seeing[cam][v];
            for u in u0.max(first)..u1.min(end) {
                let pixel = v * w + u;
                let d = f64::from(depth[pixel]);
                if !valid_depth(d) {
                    continue;
                }
                let xn = (u as f64 - rays.cx - rays.skew * yn) / rays.fx;
                let (x, y, z) = (xn * d, yn * d, d);
                let wx = t[(0, 0)] * x + t[(0, 1)] * y + t[(0, 2)] * z + t[(0, 3)];
                let wy = t[(1, 0)] * x + t[(1, 1)] * y + t[(1, 2)] * z + t[(1, 3)];
                let wz = t[(2, 0)] * x + t[(2, 1)] * y + t[(2, 2)] * z + t[(2, 3)];
                if let Some(cell) = ws.cell_index(wx, wy, wz) {
                    let rgb = [color[3 * pixel], color[3 * pixel + 1], color[3 * pixel + 2]];
                    acc.offer(cell, wz, (offsets[cam] + pixel) as u64, rgb);
                }
            }
            start += u1 - u0;
        }
    });
    Ok(acc.finish(ws))
}

/// Per image row, the columns `[first, end)` whose rays can meet the workspace box: the point of any
/// other pixel, at any depth, lies outside the workspace and is dropped by the heightmap rule, so the
/// fusion need not compute it (with the default cameras 47% of all pixels).
///
/// The rays through the camera centre that meet a convex box form a convex cone, so a row's pixels
/// that see the box are one interval: the span of the row's crossings with the segments between the
/// box's projected corners (the convex hull's slice), widened by a pixel against rounding. Every column
/// when a corner lies behind the camera or in its focal plane, where that projection does not hold.
fn columns_seeing(cam: &Camera, ws: &Workspace) -> Vec<(usize, usize)> {
    let (h, w) = cam.image_size();
    let every = vec![(0, w); h];
    let (k, t) = (cam.intrinsics(), cam.pose());
    let [[x0, x1], [y0, y1], [z0, z1]] = ws.bounds();
    let mut corners = [[0.0f64; 2]; 8];
    for (i, corner) in corners.iter_mut().enumerate() {
        let p = [
            [x0, x1][i & 1] - t[(0, 3)],
            [y0, y1][(i >> 1) & 1] - t[(1, 3)],
            [z0, z1][i >> 2] - t[(2, 3)],
        ];
        // World to camera: R^T (p - o).
        let c: [f64; 3] =
            std::array::from_fn(|j| t[(0, j)] * p[0] + t[(1, j)] * p[1] + t[(2, j)] * p[2]);
        if c[2] <= 1e-9 {
            return every;
        }
        let (xn, yn) = (c[0] / c[2], c[1] / c[2]);
        *corner = [
            k[(0, 0)] * xn + k[(0, 1)] * yn + k[(0, 2)],
            k[(1, 1)] * yn + k[(1, 2)],
        ];
    }
    (0..h)
        .map(|v| {
            let v = v as f64;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for (i, a) in corners.iter().enumerate() {
                for b in &corners[i..] {
                    // Where the segment a-b crosses row v (the corner itself when a == b).
                    if (a[1] - v) * (b[1] - v) > 0.0 {
                        continue;
                    }
                    let u = if a[1] == b[1] {
                        if a[0] < b[0] {
                            a[0]..=b[0]
                        } else {
                            b[0]..=a[0]
                        }
                    } else {
                        let u = a[0] + (v - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                        u..=u
                    };
                    lo = lo.min(*u.start());
                    hi = hi.max(*u.end());
                }
            }
            if lo > hi {
                return (0, 0);
            }
            let first = (lo - 1.0).floor().clamp(0.0, w as f64) as usize;
            let end = (hi + 2.0).floor().clamp(0.0, w as f64) as usize;
            (first, end.max(first))
        })
        .collect()
}

/// Applies a 4x4 rigid transform to flat `(N, 3)` points (NaN points stay NaN).
///
/// # Errors
/// [`Error::Shape`] for a ragged buffer.
pub fn transform_points3(pose: &Matrix4<f64>, points: &[f64]) -> Result<Vec<f64>> {
    ensure_rows("points", points.len(), 3)?;
    let t = pose;
    Ok(points
        .chunks_exact(3)
        .flat_map(|p| {
            let (x, y, z) = (p[0], p[1], p[2]);
            [
                t[(0, 0)] * x + t[(0, 1)] * y + t[(0, 2)] * z + t[(0, 3)],
                t[(1, 0)] * x + t[(1, 1)] * y + t[(1, 2)] * z + t[(1, 3)],
                t[(2, 0)] * x + t[(2, 1)] * y + t[(2, 2)] * z + t[(2, 3)],
            ]
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_outside_the_intervals_never_see_the_workspace() {
        // Along the ray of every skipped pixel of the default cameras, points at many depths all fall
        // outside the workspace; and most pixels are skipped, or the intervals would save nothing.
        let ws = Workspace::default();
        let (mut kept, mut all) = (0, 0);
        for cam in Camera::ravens_default() {
            let (h, w) = cam.image_size();
            let (rays, t) = (cam.rays(), *cam.pose());
            for (v, &(first, end)) in columns_seeing(&cam, &ws).iter().enumerate() {
                assert!(first <= end && end <= w);
                kept += end - first;
                all += w;
                for u in (0..first).chain(end..w) {
                    for step in 1..=400 {
                        let [x, y, z] = rays.point(v, u, f64::from(step) * 0.005);
                        let wx = t[(0, 0)] * x + t[(0, 1)] * y + t[(0, 2)] * z + t[(0, 3)];
                        let wy = t[(1, 0)] * x + t[(1, 1)] * y + t[(1, 2)] * z + t[(1, 3)];
                        let wz = t[(2, 0)] * x + t[(2, 1)] * y + t[(2, 2)] * z + t[(2, 3)];
                        assert!(
                            ws.cell_index(wx, wy, wz).is_none(),
                            "pixel ({v}, {u}) sees the workspace"
                        );
                    }
                }
            }
            assert_eq!(all % (h * w), 0);
        }
        let share = kept as f64 / all as f64;
        assert!((0.3..0.6).contains(&share), "{share} of the pixels kept"); // 53%
    }
}

//! SE(2): planar rigid motions `(x, y, theta)` in metres and radians.
//!
//! Conventions (shared by every part of p3): theta is wrapped to (-pi, pi] and positive theta is
//! counter-clockwise seen from above (+z). `a.compose(&b)` is `a * b`: first `b`, then `a`, so a pose of
//! frame B in frame A composed with a point in B gives the point in A. Batched functions work on flat
//! `(N, 3)` row-major buffers and run in parallel (rayon) once a batch is large enough to pay for it.
//!
//! [`angle_distance`] is the symmetry-aware angle error used by every metric: the smallest rotation that
//! maps one orientation onto the other when the object looks the same every `2*pi/order`.

use std::f64::consts::{PI, TAU};

use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::error::{Error, Result, ensure_finite, ensure_rows};

/// Batches at least this long are processed in parallel.
pub const PARALLEL_MIN_LEN: usize = 1 << 14;

/// Wraps an angle in radians to (-pi, pi]. Angles already in range are returned unchanged, so the
/// wrap is exactly idempotent.
///
/// ```
/// use p3_core::se2::wrap_angle;
/// assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
/// assert_eq!(wrap_angle(-std::f64::consts::PI), std::f64::consts::PI);
/// ```
#[inline]
pub fn wrap_angle(angle: f64) -> f64 {
    if angle > -PI && angle <= PI {
        return angle;
    }
    let r = angle.rem_euclid(TAU); // [0, 2pi], the upper end only through rounding
    if r > PI { r - TAU } else { r }
}

/// Symmetry-aware distance between two angles: `min_j |wrap(a - b - 2*pi*j/order)|`, in [0, pi/order].
/// `order` is the rotational symmetry order of the object (1: none; the 2-jaw gripper has order 2).
///
/// ```
/// use p3_core::se2::angle_distance;
/// use std::f64::consts::PI;
/// assert!((angle_distance(0.1, PI + 0.1, 2)).abs() < 1e-12);
/// assert!((angle_distance(0.0, 0.75 * PI, 1) - 0.75 * PI).abs() < 1e-12);
/// ```
///
/// # Panics
/// Never; an `order` of 0 is treated as 1 (validate at the boundary with [`try_angle_distance`]).
#[inline]
pub fn angle_distance(a: f64, b: f64, order: u32) -> f64 {
    SymmetricAngle::new(order).distance(a, b)
}

/// [`angle_distance`] for one symmetry order, its period and the period's inverse computed once: the
/// metrics' hot loops call it per candidate and a division per call would dominate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SymmetricAngle {
    period: f64,
    inv_period: f64,
}

impl SymmetricAngle {
    /// An `order` of 0 is treated as 1, as in [`angle_distance`].
    pub fn new(order: u32) -> Self {
        let k = f64::from(order.max(1));
        SymmetricAngle {
            period: TAU / k,
            inv_period: k / TAU,
        }
    }

    /// `min_j |wrap(a - b - period * j)|`, in [0, period / 2].
    #[inline(always)]
    pub fn distance(self, a: f64, b: f64) -> f64 {
        let d = a - b;
        // `d mod period` through an integer truncation: much faster than `rem_euclid`'s exact
        // remainder (or a libm `floor` call on baseline x86-64) and off by at most a rounding error; the
        // clamp keeps the result in [0, period / 2]. Angles beyond 2^53 turns are not meaningful anyway.
        let q = d * self.inv_period;
        let mut turns = q as i64 as f64;
        if turns > q {
            turns -= 1.0;
        }
        let r = d - self.period * turns;
        r.min(self.period - r).clamp(0.0, self.period * 0.5)
    }
}

/// [`angle_distance`] over slices of equal length (or one of length 1, broadcast), into `out`.
///
/// # Errors
/// [`Error::InvalidParameter`] for `order == 0`, [`Error::Shape`] when the lengths do not broadcast,
/// [`Error::NonFinite`] for NaN or inf.
pub fn try_angle_distance(a: &[f64], b: &[f64], order: u32) -> Result<Vec<f64>> {
    if order == 0 {
        return Err(Error::invalid(
            "order",
            "the symmetry order must be >= 1, got 0",
        ));
    }
    ensure_finite("a", a)?;
    ensure_finite("b", b)?;
    let n = broadcast_len("a", a.len(), "b", b.len())?;
    let at = |s: &[f64], i: usize| if s.len() == 1 { s[0] } else { s[i] };
    let f = |i: usize| angle_distance(at(a, i), at(b, i), order);
    Ok(if n >= PARALLEL_MIN_LEN {
        (0..n).into_par_iter().map(f).collect()
    } else {
        (0..n).map(f).collect()
    })
}

/// A planar pose or rigid motion: translation `(x, y)` in metres and rotation `theta` in radians,
/// wrapped to (-pi, pi].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Default for Pose2 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose2 {
    pub const IDENTITY: Pose2 = Pose2 {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    /// A pose with `theta` wrapped to (-pi, pi]. Does not check for NaN; see [`Pose2::try_new`].
    #[inline]
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose2 {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// A pose from finite values.
    ///
    /// # Errors
    /// [`Error::NonFinite`] when any component is NaN or infinite.
    pub fn try_new(x: f64, y: f64, theta: f64) -> Result<Self> {
        ensure_finite("pose (x, y, theta)", &[x, y, theta])?;
        Ok(Self::new(x, y, theta))
    }

    /// A pure rotation about the origin.
    #[inline]
    pub fn rotation(theta: f64) -> Self {
        Self::new(0.0, 0.0, theta)
    }

    #[inline]
    pub fn from_array(a: [f64; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }

    #[inline]
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.theta]
    }

    /// `self * other`: apply `other` first, then `self`.
    #[inline]
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )
    }

    /// The inverse motion: `p.compose(&p.inverse())` is the identity.
    #[inline]
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            -(c * self.x + s * self.y),
            s * self.x - c * self.y,
            -self.theta,
        )
    }

    /// `other` expressed in the frame of `self`: `self.inverse() * other`.
    #[inline]
    pub fn relative(&self, other: &Pose2) -> Pose2 {
        self.inverse().compose(other)
    }

    /// Maps a point from this pose's frame to the parent frame.
    #[inline]
    pub fn transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }

    /// Maps a point from the parent frame into this pose's frame.
    #[inline]
    pub fn inverse_transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// Rotates a vector (no translation).
    #[inline]
    pub fn transform_vector(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }

    /// Straight-line interpolation of the translation and shortest-arc interpolation of the angle,
    /// which is how a gripper moves between two poses. `t = 0` gives `self`, `t = 1` gives `other`.
    #[inline]
    pub fn interpolate(&self, other: &Pose2, t: f64) -> Pose2 {
        Pose2::new(
            self.x + t * (other.x - self.x),
            self.y + t * (other.y - self.y),
            self.theta + t * wrap_angle(other.theta - self.theta),
        )
    }

    /// The homogeneous 3x3 matrix `[[c, -s, x], [s, c, y], [0, 0, 1]]`.
    pub fn to_matrix(&self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(c, -s, self.x, s, c, self.y, 0.0, 0.0, 1.0)
    }

    /// The pose of a homogeneous 3x3 rigid-motion matrix.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for NaN or inf entries; [`Error::InvalidParameter`] when the last row is not
    /// `[0, 0, 1]` or the upper-left block is not a rotation (orthonormal, determinant +1, within 1e-6).
    pub fn try_from_matrix(m: &Matrix3<f64>) -> Result<Pose2> {
        ensure_finite("matrix", m.as_slice())?;
        let tol = 1e-6;
        if m[(2, 0)].abs() > tol || m[(2, 1)].abs() > tol || (m[(2, 2)] - 1.0).abs() > tol {
            return Err(Error::invalid(
                "matrix",
                format!(
                    "the last row of an SE(2) matrix must be [0, 0, 1], got [{}, {}, {}]",
                    m[(2, 0)],
                    m[(2, 1)],
                    m[(2, 2)]
                ),
            ));
        }
        let r = m.fixed_view::<2, 2>(0, 0);
        let orthogonality = (r.transpose() * r - nalgebra::Matrix2::identity())
            .abs()
            .max();
        if orthogonality > tol || r.determinant() < 0.0 {
            return Err(Error::invalid(
                "matrix",
                format!(
                    "the upper-left 2x2 block must be a rotation (orthonormal, det +1), got \
                     [[{}, {}], [{}, {}]]",
                    r[(0, 0)],
                    r[(0, 1)],
                    r[(1, 0)],
                    r[(1, 1)]
                ),
            ));
        }
        Ok(Pose2::new(m[(0, 2)], m[(1, 2)], m[(1, 0)].atan2(m[(0, 0)])))
    }
}

impl std::ops::Mul for Pose2 {
    type Output = Pose2;
    fn mul(self, rhs: Pose2) -> Pose2 {
        self.compose(&rhs)
    }
}

fn broadcast_len(a_name: &str, a: usize, b_name: &str, b: usize) -> Result<usize> {
    match (a, b) {
        _ if a == b => Ok(a),
        (1, n) | (n, 1) => Ok(n),
        _ => Err(Error::shape(
            b_name,
            format!("{a} rows (as {a_name}) or 1 row"),
            format!("{b} rows"),
        )),
    }
}

/// Reads the poses of a flat `(N, 3)` buffer, failing on a ragged length or a non-finite value.
///
/// # Errors
/// [`Error::Shape`] when `flat.len()` is not a multiple of 3, [`Error::NonFinite`] for NaN or inf.
pub fn poses_from_flat(name: &str, flat: &[f64]) -> Result<Vec<Pose2>> {
    ensure_rows(name, flat.len(), 3)?;
    ensure_finite(name, flat)?;
    Ok(flat
        .chunks_exact(3)
        .map(|p| Pose2::new(p[0], p[1], p[2]))
        .collect())
}

/// Rows of `width` values computed by `f`, unless finite inputs overflowed into a non-finite result
/// (coordinates near f64's limit).
fn map_rows<F>(n: usize, width: usize, f: F) -> Result<Vec<f64>>
where
    F: Fn(usize, &mut [f64]) + Sync,
{
    let mut out = vec![0.0; n * width];
    if n >= PARALLEL_MIN_LEN {
        out.par_chunks_exact_mut(width)
            .enumerate()
            .for_each(|(i, row)| f(i, row));
    } else {
        out.chunks_exact_mut(width)
            .enumerate()
            .for_each(|(i, row)| f(i, row));
    }
    // Without an early exit, so that the check vectorises.
    let finite = out.iter().fold(true, |ok, v| ok & v.is_finite());
    if finite {
        return Ok(out);
    }
    let v = out
        .iter()
        .find(|v| !v.is_finite())
        .expect("a non-finite value");
    Err(Error::NonFinite {
        name: "result".to_owned(),
        value: format!("{v} (the inputs are too large: the arithmetic overflowed)"),
    })
}

fn pose_at(flat: &[f64], i: usize) -> Pose2 {
    let i = if flat.len() == 3 { 0 } else { i };
    Pose2::new(flat[3 * i], flat[3 * i + 1], flat[3 * i + 2])
}

fn checked_pair(a: &[f64], b: &[f64]) -> Result<usize> {
    let na = ensure_rows("a", a.len(), 3)?;
    let nb = ensure_rows("b", b.len(), 3)?;
    ensure_finite("a", a)?;
    ensure_finite("b", b)?;
    broadcast_len("a", na, "b", nb)
}

/// Batched `a[i] * b[i]` over flat `(N, 3)` buffers; a single pose on either side is broadcast.
///
/// # Errors
/// [`Error::Shape`] for ragged or non-broadcastable lengths, [`Error::NonFinite`] for NaN or inf in the
/// input or, when huge inputs overflow, in the result.
pub fn compose_batch(a: &[f64], b: &[f64]) -> Result<Vec<f64>> {
    let n = checked_pair(a, b)?;
    map_rows(n, 3, |i, row| {
        row.copy_from_slice(&pose_at(a, i).compose(&pose_at(b, i)).to_array())
    })
}

/// Batched `a[i]^-1 * b[i]`, the pose of `b` in the frame of `a`.
///
/// # Errors
/// As [`compose_batch`].
pub fn relative_batch(a: &[f64], b: &[f64]) -> Result<Vec<f64>> {
    let n = checked_pair(a, b)?;
    map_rows(n, 3, |i, row| {
        row.copy_from_slice(&pose_at(a, i).relative(&pose_at(b, i)).to_array())
    })
}

/// Batched interpolation (see [`Pose2::interpolate`]) with one `t` for the whole batch.
///
/// # Errors
/// As [`compose_batch`], and [`Error::NonFinite`] for a non-finite `t`.
pub fn interpolate_batch(a: &[f64], b: &[f64], t: f64) -> Result<Vec<f64>> {
    ensure_finite("t", &[t])?;
    let n = checked_pair(a, b)?;
    map_rows(n, 3, |i, row| {
        row.copy_from_slice(&pose_at(a, i).interpolate(&pose_at(b, i), t).to_array())
    })
}

/// Batched inverse over a flat `(N, 3)` buffer.
///
/// # Errors
/// [`Error::Shape`] for a ragged length, [`Error::NonFinite`] for NaN or inf (input or overflowed result).
pub fn inverse_batch(a: &[f64]) -> Result<Vec<f64>> {
    let n = ensure_rows("poses", a.len(), 3)?;
    ensure_finite("poses", a)?;
    map_rows(n, 3, |i, row| {
        row.copy_from_slice(&pose_at(a, i).inverse().to_array())
    })
}

/// Maps flat `(N, 2)` points by one pose (`inverse = false`) or by its inverse (`inverse = true`).
///
/// # Errors
/// [`Error::Shape`] for a ragged length, [`Error::NonFinite`] for NaN or inf in the pose or points (or in
/// the result, when huge inputs overflow).
pub fn transform_points_batch(pose: &Pose2, points: &[f64], inverse: bool) -> Result<Vec<f64>> {
    ensure_finite("pose", &pose.to_array())?;
    let n = ensure_rows("points", points.len(), 2)?;
    ensure_finite("points", points)?;
    // One sin/cos for the whole batch; `p' = R p + t`, or `R^T (p - t)` for the inverse.
    let (s, c) = pose.theta.sin_cos();
    let (x, y) = (pose.x, pose.y);
    map_rows(n, 2, |i, row| {
        let (px, py) = (points[2 * i], points[2 * i + 1]);
        let q = if inverse {
            let (dx, dy) = (px - x, py - y);
            [c * dx + s * dy, -s * dx + c * dy]
        } else {
            [x + c * px - s * py, y + s * px + c * py]
        };
        row.copy_from_slice(&q);
    })
}

/// Wraps every angle of a slice to (-pi, pi].
///
/// # Errors
/// [`Error::NonFinite`] for NaN or inf.
pub fn wrap_angles(angles: &[f64]) -> Result<Vec<f64>> {
    ensure_finite("angles", angles)?;
    Ok(angles.iter().map(|&a| wrap_angle(a)).collect())
}

//! The workspace grid: axis-aligned bounds in the world frame and a square pixel size, the single
//! definition of pixel <-> world used by projection, rendering, the oracle and the networks.
//!
//! Pixel `(row, col)` covers `[x_min + col*ps, x_min + (col+1)*ps) x [y_min + row*ps, y_min + (row+1)*ps)`:
//! the row index follows y and the column index follows x. World -> pixel is `floor`; pixel -> world
//! gives the pixel centre (+0.5 px), so a round trip through the centre is exact.

use crate::error::{Error, Result, ensure_finite};

/// Bounds `[[x_min, x_max], [y_min, y_max], [z_min, z_max]]` in metres and the pixel size in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    bounds: [[f64; 2]; 3],
    pixel_size: f64,
    rows: usize,
    cols: usize,
}

/// The ravens-compatible default: x in [0.25, 0.75], y in [-0.5, 0.5], z in [0, 0.28], 3.125 mm pixels,
/// so images are 320 rows x 160 cols.
pub const DEFAULT_BOUNDS: [[f64; 2]; 3] = [[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]];
pub const DEFAULT_PIXEL_SIZE: f64 = 0.003125;

/// The most pixels a grid may have along one axis; a guard against a pixel size typed in the wrong unit.
pub const MAX_PIXELS_PER_AXIS: usize = 1 << 15;

impl Default for Workspace {
    fn default() -> Self {
        Workspace::try_new(DEFAULT_BOUNDS, DEFAULT_PIXEL_SIZE)
            .expect("the default workspace is valid")
    }
}

/// Number of pixels covering `extent`: exact multiples (up to rounding) are not rounded up.
fn pixels_along(extent: f64, pixel_size: f64) -> f64 {
    let n = extent / pixel_size;
    if (n - n.round()).abs() < 1e-6 * n.max(1.0) {
        n.round()
    } else {
        n.ceil()
    }
}

impl Workspace {
    /// # Errors
    /// [`Error::NonFinite`] for NaN or inf, [`Error::InvalidParameter`] for inverted or empty bounds,
    /// a pixel size that is not positive, or a grid larger than [`MAX_PIXELS_PER_AXIS`] along an axis.
    pub fn try_new(bounds: [[f64; 2]; 3], pixel_size: f64) -> Result<Self> {
        ensure_finite("bounds", bounds.as_flattened())?;
        ensure_finite("pixel_size", &[pixel_size])?;
        if pixel_size <= 0.0 {
            return Err(Error::invalid(
                "pixel_size",
                format!("must be > 0 metres, got {pixel_size}"),
            ));
        }
        for (axis, [lo, hi]) in ["x", "y", "z"].iter().zip(bounds) {
            if lo >= hi {
                return Err(Error::invalid(
                    "bounds",
                    format!("{axis}_min must be < {axis}_max, got [{lo}, {hi}]"),
                ));
            }
        }
        let cols = pixels_along(bounds[0][1] - bounds[0][0], pixel_size);
        let rows = pixels_along(bounds[1][1] - bounds[1][0], pixel_size);
        let max = MAX_PIXELS_PER_AXIS as f64;
        if rows > max || cols > max {
            return Err(Error::invalid(
                "pixel_size",
                format!(
                    "{pixel_size} m gives a {rows} x {cols} grid, more than {MAX_PIXELS_PER_AXIS} \
                     pixels along an axis (is the pixel size in metres?)"
                ),
            ));
        }
        Ok(Workspace {
            bounds,
            pixel_size,
            rows: rows as usize,
            cols: cols as usize,
        })
    }

    pub fn bounds(&self) -> [[f64; 2]; 3] {
        self.bounds
    }

    pub fn pixel_size(&self) -> f64 {
        self.pixel_size
    }

    /// `(rows, cols)` of the grid: rows along y, cols along x.
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    pub fn num_cells(&self) -> usize {
        self.rows * self.cols
    }

    /// `(row, col)` of the pixel containing world `(x, y)`, by floor. Points outside the bounds give
    /// indices outside the grid (negative or too large); see [`Workspace::cell_index`].
    #[inline]
    pub fn world_to_pixel(&self, x: f64, y: f64) -> (i64, i64) {
        let col = ((x - self.bounds[0][0]) / self.pixel_size).floor();
        let row = ((y - self.bounds[1][0]) / self.pixel_size).floor();
        (row as i64, col as i64)
    }

    /// World `(x, y)` of the centre of pixel `(row, col)`; indices outside the grid extrapolate.
    #[inline]
    pub fn pixel_to_world(&self, row: f64, col: f64) -> (f64, f64) {
        (
            self.bounds[0][0] + (col + 0.5) * self.pixel_size,
            self.bounds[1][0] + (row + 0.5) * self.pixel_size,
        )
    }

    /// Whether a world point lies inside the half-open bounds `[min, max)` on all three axes.
    #[inline]
    pub fn contains(&self, x: f64, y: f64, z: f64) -> bool {
        let [[x0, x1], [y0, y1], [z0, z1]] = self.bounds;
        x >= x0 && x < x1 && y >= y0 && y < y1 && z >= z0 && z < z1
    }

    /// Row-major index of the cell holding a world point, or `None` when the point lies outside the
    /// half-open bounds (or is NaN).
    #[inline]
    pub fn cell_index(&self, x: f64, y: f64, z: f64) -> Option<usize> {
        if !self.contains(x, y, z) {
            return None;
        }
        let col = ((x - self.bounds[0][0]) / self.pixel_size) as usize; // >= 0: floor is truncation
        let row = ((y - self.bounds[1][0]) / self.pixel_size) as usize;
        (row < self.rows && col < self.cols).then_some(row * self.cols + col)
    }

    /// Batched [`Workspace::world_to_pixel`] over flat `(N, 2)` world `(x, y)`, giving flat `(N, 2)`
    /// `(row, col)`.
    ///
    /// # Errors
    /// [`Error::Shape`] for a ragged buffer, [`Error::NonFinite`] for NaN or inf.
    pub fn world_to_pixel_batch(&self, xy: &[f64]) -> Result<Vec<i64>> {
        crate::error::ensure_rows("xy", xy.len(), 2)?;
        ensure_finite("xy", xy)?;
        Ok(xy
            .chunks_exact(2)
            .flat_map(|p| {
                let (r, c) = self.world_to_pixel(p[0], p[1]);
                [r, c]
            })
            .collect())
    }

    /// Batched [`Workspace::pixel_to_world`] over flat `(N, 2)` `(row, col)`, giving flat `(N, 2)` `(x, y)`.
    /// Fractional indices are allowed (sub-pixel positions): `(r, c)` maps to the point `(r + 0.5, c + 0.5)`
    /// pixels from the grid's corner.
    ///
    /// # Errors
    /// [`Error::Shape`] for a ragged buffer, [`Error::NonFinite`] for NaN or inf.
    pub fn pixel_to_world_batch(&self, rc: &[f64]) -> Result<Vec<f64>> {
        crate::error::ensure_rows("rc", rc.len(), 2)?;
        ensure_finite("rc", rc)?;
        Ok(rc
            .chunks_exact(2)
            .flat_map(|p| {
                let (x, y) = self.pixel_to_world(p[0], p[1]);
                [x, y]
            })
            .collect())
    }
}

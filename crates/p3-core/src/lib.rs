//! p3-core: the geometry of precise planar pick-and-place, in pure Rust (no Python).
//!
//! - [`se2`]: planar poses, angle wrapping and the symmetry-aware angle distance.
//! - [`workspace`]: the workspace bounds and pixel grid, the one pixel <-> world definition.
//! - [`projection`]: pinhole cameras, depth to points, points to heightmaps, multi-camera fusion.
//! - [`error`]: the error type every fallible function returns.

pub mod error;
pub mod projection;
pub mod se2;
pub mod workspace;

pub use error::{Error, Result};
pub use projection::{Camera, Heightmap};
pub use se2::Pose2;
pub use workspace::Workspace;

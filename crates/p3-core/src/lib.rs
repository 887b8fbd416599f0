//! p3-core: the geometry of precise planar pick-and-place, in pure Rust (no Python).
//!
//! - [`se2`]: planar poses, angle wrapping and the symmetry-aware angle distance.
//! - [`workspace`]: the workspace bounds and pixel grid, the one pixel <-> world definition.
//! - [`projection`]: pinhole cameras, depth to points, points to heightmaps, multi-camera fusion.
//! - [`shapes`]: the object library (footprints, heights, colours, symmetries).
//! - [`fixtures`]: slots, fixture walls and the kit board.
//! - [`grasp`]: grasp segments of a 2-jaw parallel gripper.
//! - [`poseset`]: sets of gripper poses (segments and arcs) and the distance to them.
//! - [`oracle`]: scenes, their valid picks and places, and the seeded expert.
//! - [`metrics`]: attention, transport and execution errors.
//! - [`render`]: exact top-down and ray-cast camera rendering of 2.5D scenes.
//! - [`sim`]: the tasks, the environment and the rapier2d grasp physics.
//! - [`polygon`]: the polygon utilities underneath.
//! - [`error`]: the error type every fallible function returns.

pub mod error;
pub mod fixtures;
pub mod grasp;
pub mod metrics;
pub mod oracle;
pub mod polygon;
pub mod poseset;
pub mod projection;
pub mod render;
pub mod se2;
pub mod shapes;
pub mod sim;
pub mod workspace;

pub use error::{Error, Result};
pub use oracle::{Oracle, Scene, SceneObject, Target};
pub use projection::{Camera, Heightmap};
pub use se2::Pose2;
pub use shapes::{Shape, Symmetry};
pub use workspace::Workspace;

//! The 2.5D task simulator: tasks and their seeded scenes, the gripper's pick-and-place phases, and
//! physics where precision is decided (closing the jaws, in rapier2d).

pub mod closing;
pub mod env;
pub mod tasks;

pub use closing::{ClosingResult, SimParams, close_jaws};
pub use env::{CameraImages, Env, Failure, Observation, RenderMode, StepResult, simulate_grasp};
pub use tasks::{Split, Task, task_names};

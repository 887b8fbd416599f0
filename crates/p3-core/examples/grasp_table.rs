//! Prints each shape's size and grasp segments (object frame, mm and degrees).
//!
//!     cargo run -p p3-core --example grasp_table

use p3_core::grasp::{GripperParams, object_grasps};
use p3_core::poseset::PoseSet;
use p3_core::shapes::library;

fn main() {
    let gripper = GripperParams::default();
    for shape in library() {
        let grasps = object_grasps(shape, &gripper).expect("default gripper is valid");
        let sets = grasps.pose_sets();
        let total: f64 = sets.iter().map(PoseSet::length).sum();
        println!(
            "{:14} area {:7.1} cm2  circumradius {:5.1} mm  symmetry {:?}  {} grasp sets, {:.1} mm in all",
            shape.name,
            shape.footprint.area() * 1e4,
            shape.footprint.circumradius() * 1e3,
            shape.symmetry,
            sets.len(),
            total * 1e3
        );
        for s in &sets {
            match s {
                PoseSet::Segment { a, b, theta } => println!(
                    "    segment ({:6.1}, {:6.1}) -> ({:6.1}, {:6.1}) at {:5.1} deg",
                    a[0] * 1e3,
                    a[1] * 1e3,
                    b[0] * 1e3,
                    b[1] * 1e3,
                    theta.to_degrees()
                ),
                PoseSet::Arc { radius, arcs, .. } => {
                    println!("    arc radius {:.1} mm over {:?}", radius * 1e3, arcs)
                }
            }
        }
    }
}

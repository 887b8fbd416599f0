use p3_core::grasp::GripperParams;
use p3_core::se2::Pose2;
use p3_core::shapes::by_name;
use p3_core::sim::{SimParams, simulate_grasp};
fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let r = simulate_grasp(
        by_name("cube").unwrap(),
        &Pose2::new(0.5, 0.0, a[2]),
        &Pose2::new(0.5 + a[0], a[1], 0.0),
        &GripperParams::default(),
        &SimParams::default(),
    )
    .unwrap();
    println!("{r:?}");
}

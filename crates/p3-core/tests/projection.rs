//! Projection: the camera model, back-projection and the heightmap rule.

use nalgebra::{Matrix3, Matrix4};
use p3_core::projection::{self, Camera};
use p3_core::{Error, Workspace};

fn k() -> Matrix3<f64> {
    Matrix3::new(450.0, 0.0, 320.0, 0.0, 450.0, 240.0, 0.0, 0.0, 1.0)
}

#[test]
fn principal_point_back_projects_onto_the_optical_axis() {
    let mut depth = vec![0.0; 480 * 640];
    depth[240 * 640 + 320] = 2.0;
    depth[240 * 640 + 320 + 45] = 1.0;
    let pts = projection::depth_to_points(&depth, 480, 640, &k()).unwrap();
    let at = |v: usize, u: usize| &pts[3 * (v * 640 + u)..3 * (v * 640 + u) + 3];
    assert_eq!(at(240, 320), &[0.0, 0.0, 2.0]);
    // 45 px right of centre at 1 m: x = 45 / 450 = 0.1 m (x right in the optical frame).
    assert!((at(240, 365)[0] - 0.1).abs() < 1e-12);
    assert!(at(0, 0).iter().all(|v| v.is_nan()), "depth 0 is invalid");
}

#[test]
fn default_cameras_look_down_at_the_workspace() {
    let ws = Workspace::default();
    for cam in Camera::ravens_default() {
        let t = cam.pose();
        let forward = [t[(0, 2)], t[(1, 2)], t[(2, 2)]];
        assert!(
            forward[2] < -0.5,
            "camera z axis must point down, got {forward:?}"
        );
        // The optical axis meets the table (z = 0) near the workspace.
        let s = -t[(2, 3)] / forward[2];
        let (x, y) = (t[(0, 3)] + s * forward[0], t[(1, 3)] + s * forward[1]);
        let [[x0, x1], [y0, y1], _] = ws.bounds();
        assert!(
            x > x0 - 0.1 && x < x1 + 0.1 && y > y0 - 0.1 && y < y1 + 0.1,
            "axis hits ({x}, {y})"
        );
    }
}

#[test]
fn highest_point_wins_and_ties_go_to_the_later_point() {
    let ws = Workspace::default();
    let (x, y) = ws.pixel_to_world(10.0, 20.0);
    let points = [x, y, 0.01, x, y, 0.05, x, y, 0.03, x, y, 0.05];
    let colors = [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4];
    let hm = projection::heightmap(&points, &colors, &ws).unwrap();
    let cell = 10 * 160 + 20;
    assert_eq!(hm.height[cell], 0.05f32);
    assert_eq!(&hm.color[3 * cell..3 * cell + 3], &[4, 4, 4]);
    assert_eq!(hm.height.iter().filter(|&&h| h != 0.0).count(), 1);
}

#[test]
fn fusion_of_a_flat_table_seen_from_above_is_flat() {
    // One camera straight down at (0.5, 0, 1): x right = world -y... any rotation works; use Rx(pi).
    let mut pose = Matrix4::identity();
    pose[(1, 1)] = -1.0;
    pose[(2, 2)] = -1.0;
    pose[(0, 3)] = 0.5;
    pose[(2, 3)] = 1.0;
    let cam = Camera::try_new(k(), pose, (480, 640)).unwrap();
    let depth = vec![0.9f32; 480 * 640]; // a plane at z = 0.1
    let color = vec![200u8; 480 * 640 * 3];
    let ws = Workspace::default();
    let hm = projection::fuse(&[cam], &[&color], &[&depth], &ws).unwrap();
    let seen: Vec<f32> = hm.height.iter().copied().filter(|&h| h != 0.0).collect();
    assert!(seen.len() > 10_000);
    assert!(seen.iter().all(|&h| (h - 0.1).abs() < 1e-6));
}

#[test]
fn bad_cameras_and_images_are_errors() {
    let mut singular = k();
    singular[(0, 0)] = 0.0;
    assert!(matches!(
        Camera::try_new(singular, Matrix4::identity(), (480, 640)),
        Err(Error::InvalidParameter { .. })
    ));
    let mut skewed = Matrix4::identity();
    skewed[(0, 1)] = 0.3;
    assert!(Camera::try_new(k(), skewed, (480, 640)).is_err());
    assert!(Camera::try_new(k(), Matrix4::identity(), (0, 640)).is_err());
    let cam = Camera::try_new(k(), Matrix4::identity(), (4, 4)).unwrap();
    let ws = Workspace::default();
    let err = projection::fuse(&[cam], &[&[0u8; 48]], &[&[0.0f32; 15]], &ws).unwrap_err();
    assert!(err.to_string().contains("depths[0]"), "{err}");
    assert!(projection::heightmap(&[0.0; 6], &[0u8; 3], &ws).is_err());
}

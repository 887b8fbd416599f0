//! The workspace grid: the default shape, pixel <-> world round trips and the half-open cell rule.

use p3_core::Workspace;
use proptest::prelude::*;

#[test]
fn default_is_ravens_grid() {
    let ws = Workspace::default();
    assert_eq!(ws.shape(), (320, 160));
    assert_eq!(ws.pixel_size(), 0.003125);
    // The first pixel's centre is half a pixel in from the corner.
    let (x, y) = ws.pixel_to_world(0.0, 0.0);
    assert!((x - 0.2515625).abs() < 1e-12 && (y + 0.4984375).abs() < 1e-12);
}

#[test]
fn row_follows_y_and_col_follows_x() {
    let ws = Workspace::default();
    assert_eq!(ws.world_to_pixel(0.25 + 0.01, -0.5 + 0.5), (160, 3));
}

#[test]
fn bounds_are_half_open() {
    let ws = Workspace::default();
    assert!(ws.cell_index(0.25, -0.5, 0.0).is_some());
    assert!(ws.cell_index(0.75, 0.0, 0.1).is_none());
    assert!(ws.cell_index(0.5, 0.5, 0.1).is_none());
    assert!(ws.cell_index(0.5, 0.0, 0.28).is_none());
    assert!(ws.cell_index(0.5, 0.0, -1e-9).is_none());
    assert!(ws.cell_index(f64::NAN, 0.0, 0.1).is_none());
    assert_eq!(
        ws.cell_index(0.75 - 1e-12, 0.5 - 1e-12, 0.0),
        Some(320 * 160 - 1)
    );
}

#[test]
fn non_multiple_extent_rounds_up() {
    let ws = Workspace::try_new([[0.0, 0.1], [0.0, 0.05], [0.0, 1.0]], 0.03).unwrap();
    assert_eq!(ws.shape(), (2, 4));
}

#[test]
fn invalid_workspaces_are_errors() {
    let b = [[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]];
    assert!(Workspace::try_new(b, -0.001).is_err());
    assert!(Workspace::try_new(b, 0.0).is_err());
    assert!(Workspace::try_new(b, f64::NAN).is_err());
    assert!(Workspace::try_new([[0.75, 0.25], b[1], b[2]], 0.003).is_err());
    assert!(Workspace::try_new([b[0], b[1], [0.3, 0.3]], 0.003).is_err());
    assert!(
        Workspace::try_new(b, 1e-9).is_err(),
        "a grid of 10^9 columns must be refused"
    );
}

proptest! {
    #[test]
    fn pixel_centre_round_trip(row in 0i64..320, col in 0i64..160) {
        let ws = Workspace::default();
        let (x, y) = ws.pixel_to_world(row as f64, col as f64);
        prop_assert_eq!(ws.world_to_pixel(x, y), (row, col));
        prop_assert_eq!(ws.cell_index(x, y, 0.0), Some((row * 160 + col) as usize));
    }

    #[test]
    fn world_round_trip_stays_within_half_a_pixel(x in 0.25..0.75f64, y in -0.5..0.5f64) {
        let ws = Workspace::default();
        let (r, c) = ws.world_to_pixel(x, y);
        let (cx, cy) = ws.pixel_to_world(r as f64, c as f64);
        let half = ws.pixel_size() / 2.0 + 1e-12;
        prop_assert!((cx - x).abs() <= half && (cy - y).abs() <= half);
    }

    #[test]
    fn any_valid_workspace_round_trips(x0 in -1.0..1.0f64, w in 0.05..2.0f64, y0 in -1.0..1.0f64,
                                       h in 0.05..2.0f64, ps in 0.001..0.02f64,
                                       fr in 0.0..1.0f64, fc in 0.0..1.0f64) {
        let ws = Workspace::try_new([[x0, x0 + w], [y0, y0 + h], [0.0, 1.0]], ps).unwrap();
        let (rows, cols) = ws.shape();
        let (r, c) = (((rows as f64) * fr) as i64, ((cols as f64) * fc) as i64);
        let (r, c) = (r.min(rows as i64 - 1), c.min(cols as i64 - 1));
        let (x, y) = ws.pixel_to_world(r as f64, c as f64);
        prop_assert_eq!(ws.world_to_pixel(x, y), (r, c));
    }
}

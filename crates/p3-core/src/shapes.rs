//! The object library: every object of the block-insertion and assembling-kits tasks, with its
//! footprint (a polygon in the object frame, metres; non-convex allowed; the ring has a hole), height,
//! colour and rotational symmetry.
//!
//! An object's frame sits at its centre of symmetry (the area centroid for objects without symmetry),
//! so that a symmetric object looks the same after a rotation of `2*pi/k` about its frame's origin. The
//! symmetry order is declared here and checked by the tests against the footprint itself.
//!
//! Round objects (the ring) carry their exact radii besides the polygon: the polygon (64 sides) is what
//! is rendered and simulated, the radii are what grasps and symmetry are computed from.

use std::sync::OnceLock;

use crate::error::{Error, Result};
use crate::polygon::{self, Point};

/// Rotational symmetry of an object about its frame's origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    /// Looks the same after rotations by `2*pi/k` (k = 1: no symmetry).
    Order(u32),
    /// Looks the same after any rotation (a disc or ring).
    Continuous,
}

impl Symmetry {
    /// The order used by `angle_distance`; `None` for continuous symmetry (every angle is equivalent).
    pub fn order(self) -> Option<u32> {
        match self {
            Symmetry::Order(k) => Some(k),
            Symmetry::Continuous => None,
        }
    }

    /// The symmetry-aware distance between two orientations of this object, in [0, pi/k].
    pub fn angle_distance(self, a: f64, b: f64) -> f64 {
        self.order()
            .map_or(0.0, |k| crate::se2::angle_distance(a, b, k))
    }
}

/// Exact radii of a round object (the ring): the outer circle and, for a ring, the hole.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Round {
    pub outer_radius: f64,
    pub inner_radius: Option<f64>,
}

/// A footprint: an outer boundary (counter-clockwise) and holes (clockwise), in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Footprint {
    pub outer: Vec<Point>,
    pub holes: Vec<Vec<Point>>,
}

impl Footprint {
    /// Builds a footprint, normalising orientations and merging collinear vertices.
    pub fn new(outer: Vec<Point>, holes: Vec<Vec<Point>>) -> Self {
        Footprint {
            outer: polygon::oriented(polygon::merge_collinear(outer), true),
            holes: holes
                .into_iter()
                .map(|h| polygon::oriented(polygon::merge_collinear(h), false))
                .collect(),
        }
    }

    pub fn area(&self) -> f64 {
        polygon::signed_area(&self.outer)
            + self
                .holes
                .iter()
                .map(|h| polygon::signed_area(h))
                .sum::<f64>()
    }

    /// Every boundary edge `(a, b)`, material on the left.
    pub fn edges(&self) -> impl Iterator<Item = (Point, Point)> + '_ {
        std::iter::once(self.outer.as_slice())
            .chain(self.holes.iter().map(Vec::as_slice))
            .flat_map(polygon::edges)
    }

    pub fn contains(&self, p: Point) -> bool {
        polygon::contains(&self.outer, &self.holes, p)
    }

    /// The largest distance of a boundary vertex from the frame origin.
    pub fn circumradius(&self) -> f64 {
        self.outer
            .iter()
            .map(|&p| polygon::norm(p))
            .fold(0.0, f64::max)
    }

    /// Grows the material by `d` on every side (holes shrink); `d < 0` shrinks it.
    pub fn grown(&self, d: f64) -> Footprint {
        Footprint {
            outer: polygon::offset(&self.outer, d),
            holes: self.holes.iter().map(|h| polygon::offset(h, d)).collect(),
        }
    }

    /// The footprint mapped by a pose (object frame -> world).
    pub fn transformed(&self, pose: &crate::se2::Pose2) -> Footprint {
        let map = |poly: &Vec<Point>| poly.iter().map(|&p| pose.transform_point(p)).collect();
        Footprint {
            outer: map(&self.outer),
            holes: self.holes.iter().map(map).collect(),
        }
    }
}

/// One object of the library.
#[derive(Clone, Debug, PartialEq)]
pub struct Shape {
    pub name: &'static str,
    pub footprint: Footprint,
    /// Height of the prism in metres.
    pub height: f64,
    pub color: [u8; 3],
    pub symmetry: Symmetry,
    pub round: Option<Round>,
}

/// Blocks of the block-insertion tasks (`block-insertion-NAME`).
pub const INSERTION_SHAPES: [&str; 7] = [
    "l",
    "t",
    "cuboid",
    "long-cuboid",
    "double-l",
    "cube",
    "cross",
];
/// Objects of `assembling-kits` (training).
pub const KIT_TRAIN_SHAPES: [&str; 7] = [
    "cube",
    "long-cuboid",
    "t",
    "cross",
    "u",
    "double-l",
    "parallelogram",
];
/// Objects of `assembling-kits-unseen` (testing on unseen objects).
pub const KIT_TEST_SHAPES: [&str; 4] = ["cuboid", "l", "ring", "hexagon"];

/// Height of every object, metres.
pub const OBJECT_HEIGHT: f64 = 0.04;
/// Sides of the polygon that stands for a circle.
pub const CIRCLE_SIDES: usize = 64;

fn mm(points: &[(f64, f64)]) -> Vec<Point> {
    points.iter().map(|&(x, y)| [x * 1e-3, y * 1e-3]).collect()
}

/// Moves an asymmetric outline so that its area centroid is the origin.
fn centred(outline: Vec<Point>) -> Vec<Point> {
    let c = polygon::centroid(&outline, &[]);
    outline
        .into_iter()
        .map(|p| [p[0] - c[0], p[1] - c[1]])
        .collect()
}

fn rect(w: f64, h: f64) -> Vec<Point> {
    mm(&[
        (-w / 2.0, -h / 2.0),
        (w / 2.0, -h / 2.0),
        (w / 2.0, h / 2.0),
        (-w / 2.0, h / 2.0),
    ])
}

fn shape(name: &'static str, outer: Vec<Point>, color: [u8; 3], symmetry: Symmetry) -> Shape {
    Shape {
        name,
        footprint: Footprint::new(outer, vec![]),
        height: OBJECT_HEIGHT,
        color,
        symmetry,
        round: None,
    }
}

fn build_library() -> Vec<Shape> {
    use Symmetry::{Continuous, Order};
    let parallelogram = {
        // Sides 70 mm and 35 mm at 60 degrees, centred on its centre of symmetry.
        let (a, b) = (70.0, 35.0);
        let (dx, dy) = (b * 0.5, b * 3f64.sqrt() / 2.0);
        let (cx, cy) = ((a + dx) / 2.0, dy / 2.0);
        mm(&[
            (-cx, -cy),
            (a - cx, -cy),
            (a + dx - cx, dy - cy),
            (dx - cx, dy - cy),
        ])
    };
    let ring = {
        let (ro, ri) = (0.035, 0.020);
        Shape {
            name: "ring",
            footprint: Footprint::new(
                polygon::regular(CIRCLE_SIDES, ro),
                vec![polygon::regular(CIRCLE_SIDES, ri)],
            ),
            height: OBJECT_HEIGHT,
            color: [230, 140, 40],
            symmetry: Continuous,
            round: Some(Round {
                outer_radius: ro,
                inner_radius: Some(ri),
            }),
        }
    };
    vec![
        shape(
            "l",
            centred(mm(&[
                (0., 0.),
                (70., 0.),
                (70., 30.),
                (30., 30.),
                (30., 70.),
                (0., 70.),
            ])),
            [220, 60, 60],
            Order(1),
        ),
        shape(
            "t",
            centred(mm(&[
                (20., 0.),
                (50., 0.),
                (50., 40.),
                (70., 40.),
                (70., 70.),
                (0., 70.),
                (0., 40.),
                (20., 40.),
            ])),
            [60, 160, 220],
            Order(1),
        ),
        shape("cuboid", rect(60.0, 30.0), [80, 190, 90], Order(2)),
        shape("long-cuboid", rect(90.0, 30.0), [240, 200, 50], Order(2)),
        shape(
            "double-l",
            mm(&[
                (-35., 35.),
                (-35., 10.),
                (-10., 10.),
                (-10., -35.),
                (35., -35.),
                (35., -10.),
                (10., -10.),
                (10., 35.),
            ]),
            [170, 90, 200],
            Order(2),
        ),
        shape("cube", rect(40.0, 40.0), [230, 110, 160], Order(4)),
        shape(
            "cross",
            mm(&[
                (15., -15.),
                (35., -15.),
                (35., 15.),
                (15., 15.),
                (15., 35.),
                (-15., 35.),
                (-15., 15.),
                (-35., 15.),
                (-35., -15.),
                (-15., -15.),
                (-15., -35.),
                (15., -35.),
            ]),
            [90, 200, 200],
            Order(4),
        ),
        shape(
            "u",
            centred(mm(&[
                (0., 0.),
                (70., 0.),
                (70., 60.),
                (50., 60.),
                (50., 20.),
                (20., 20.),
                (20., 60.),
                (0., 60.),
            ])),
            [150, 120, 80],
            Order(1),
        ),
        shape("parallelogram", parallelogram, [120, 120, 230], Order(2)),
        ring,
        shape(
            "hexagon",
            polygon::regular(6, 0.035),
            [200, 200, 120],
            Order(6),
        ),
    ]
}

/// Every object of the library, in a fixed order.
pub fn library() -> &'static [Shape] {
    static LIBRARY: OnceLock<Vec<Shape>> = OnceLock::new();
    LIBRARY.get_or_init(build_library)
}

/// Names of every object, in library order.
pub fn names() -> Vec<&'static str> {
    library().iter().map(|s| s.name).collect()
}

/// Index of a shape in [`library`].
///
/// # Errors
/// [`Error::UnknownName`] listing the known shapes.
pub fn index_of(name: &str) -> Result<usize> {
    library()
        .iter()
        .position(|s| s.name == name)
        .ok_or_else(|| Error::UnknownName {
            kind: "shape",
            name: name.to_owned(),
            known: names().join(", "),
        })
}

/// The shape called `name`.
///
/// # Errors
/// [`Error::UnknownName`] listing the known shapes.
pub fn by_name(name: &str) -> Result<&'static Shape> {
    index_of(name).map(|i| &library()[i])
}

//! Scenes and the oracle: every valid pick (the scene's grasp segments) and every valid place pose of a
//! pick, over all matching slots and symmetries, and seeded sampling of both.
//!
//! A scene holds objects (shape + pose), targets (the slot shape + pose an object of that shape goes
//! into; several targets may share a shape) and obstacles (fixture walls, the kit board). An object whose
//! footprint lies inside a matching target's slot is *placed*: it occupies that target, and it is no
//! longer a pick. For a pick `T_pick` of object `i` the grasp offset is `G = T_i^-1 * T_pick`, and the
//! valid place poses are `T_target * R(2*pi*j/k) * G` over the free matching targets and `j < k`.

use std::f64::consts::TAU;

use crate::error::{Error, Result, ensure_finite};
use crate::fixtures::{self, FixtureParams};
use crate::grasp::{self, GripperParams, ObjectGrasps, Obstacle};
use crate::polygon::{self, norm};
use crate::poseset::PoseSet;
use crate::se2::Pose2;
use crate::shapes::{self, Footprint, Shape, Symmetry};

/// An object of a scene: an index into [`shapes::library`] and its pose (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneObject {
    pub shape: usize,
    pub pose: Pose2,
}

/// A target: the pose of a slot for objects of one shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub shape: usize,
    pub pose: Pose2,
}

/// A scene with its derived geometry: each object's grasps clipped by its neighbours, and which
/// objects already sit in which targets.
#[derive(Clone, Debug)]
pub struct Scene {
    objects: Vec<SceneObject>,
    targets: Vec<Target>,
    obstacles: Vec<Obstacle>,
    gripper: GripperParams,
    fixture: FixtureParams,
    /// Per object: its grasps as world-frame pose sets, after clipping by neighbours and obstacles.
    grasp_sets: Vec<Vec<PoseSet>>,
    /// Per object: the target it occupies.
    placed: Vec<Option<usize>>,
}

fn shape_of(index: usize) -> &'static Shape {
    &shapes::library()[index]
}

/// Whether a footprint (world frame) of `shape` at `pose` lies inside the slot of `target`.
pub fn inside_slot(shape: &Shape, pose: &Pose2, target: &Target, clearance: f64) -> bool {
    if shape.round.is_some() {
        let d = [pose.x - target.pose.x, pose.y - target.pose.y];
        return norm(d) <= clearance + 1e-9;
    }
    let object = shape.footprint.transformed(pose);
    let slot = fixtures::slot(shape, clearance).transformed(&target.pose);
    let vertices_inside = object.outer.iter().all(|&p| slot.contains(p));
    let crossing = object.edges().any(|(a, b)| {
        slot.edges()
            .any(|(p, q)| polygon::segments_cross(a, b, p, q))
    });
    vertices_inside && !crossing
}

impl Scene {
    /// A scene of `objects` and `targets` with extra `obstacles` (world frame).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for no objects or an out-of-range shape index, [`Error::NonFinite`]
    /// for NaN poses, and the gripper's own validation errors.
    pub fn try_new(
        objects: Vec<SceneObject>,
        targets: Vec<Target>,
        obstacles: Vec<Obstacle>,
        gripper: GripperParams,
        fixture: FixtureParams,
    ) -> Result<Scene> {
        if objects.is_empty() {
            return Err(Error::invalid(
                "objects",
                "a scene needs at least one object",
            ));
        }
        gripper.validate()?;
        let n_shapes = shapes::library().len();
        for (what, shape, pose) in objects
            .iter()
            .map(|o| ("objects", o.shape, o.pose))
            .chain(targets.iter().map(|t| ("targets", t.shape, t.pose)))
        {
            if shape >= n_shapes {
                return Err(Error::invalid(
                    what,
                    format!("shape index {shape} >= {n_shapes}"),
                ));
            }
            ensure_finite(what, &pose.to_array())?;
        }
        let mut placed = vec![None; objects.len()];
        let mut taken = vec![false; targets.len()];
        for (i, o) in objects.iter().enumerate() {
            let shape = shape_of(o.shape);
            let slot = targets.iter().enumerate().position(|(s, t)| {
                !taken[s] && t.shape == o.shape && inside_slot(shape, &o.pose, t, fixture.clearance)
            });
            if let Some(s) = slot {
                taken[s] = true;
                placed[i] = Some(s);
            }
        }
        let mut scene = Scene {
            objects,
            targets,
            obstacles,
            gripper,
            fixture,
            grasp_sets: vec![],
            placed,
        };
        scene.grasp_sets = (0..scene.objects.len())
            .map(|i| scene.compute_grasp_sets(i))
            .collect::<Result<_>>()?;
        Ok(scene)
    }

    /// A block-insertion style scene: each target gets fixture walls.
    ///
    /// # Errors
    /// As [`Scene::try_new`].
    pub fn with_fixtures(
        objects: Vec<SceneObject>,
        targets: Vec<Target>,
        gripper: GripperParams,
        fixture: FixtureParams,
    ) -> Result<Scene> {
        let walls = targets
            .iter()
            .flat_map(|t| fixtures::fixture_walls(shape_of(t.shape), &t.pose, &fixture))
            .collect();
        Scene::try_new(objects, targets, walls, gripper, fixture)
    }

    fn compute_grasp_sets(&self, i: usize) -> Result<Vec<PoseSet>> {
        let o = &self.objects[i];
        let shape = shape_of(o.shape);
        let own: ObjectGrasps = grasp::object_grasps(shape, &self.gripper)?;
        let to_local = o.pose.inverse();
        let mut obstacles: Vec<Obstacle> = self
            .objects
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, n)| {
                let s = shape_of(n.shape);
                Obstacle {
                    footprint: s.footprint.transformed(&to_local.compose(&n.pose)),
                    height: s.height,
                }
            })
            .collect();
        obstacles.extend(self.obstacles.iter().map(|ob| Obstacle {
            footprint: ob.footprint.transformed(&to_local),
            height: ob.height,
        }));
        let clipped = own.clipped(&obstacles, shape.height, &self.gripper);
        Ok(clipped
            .pose_sets()
            .iter()
            .map(|s| s.transformed(&o.pose))
            .collect())
    }

    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    pub fn targets(&self) -> &[Target] {
        &self.targets
    }

    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    pub fn gripper(&self) -> &GripperParams {
        &self.gripper
    }

    pub fn fixture(&self) -> &FixtureParams {
        &self.fixture
    }

    /// The target object `i` sits in, if any.
    pub fn placed(&self, i: usize) -> Option<usize> {
        self.placed[i]
    }

    /// Objects that are not yet in a target: the valid picks.
    pub fn pending(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.objects.len()).filter(|&i| self.placed[i].is_none())
    }

    /// Grasps of object `i` as world-frame pose sets (clipped by its neighbours).
    pub fn grasp_sets(&self, i: usize) -> &[PoseSet] {
        &self.grasp_sets[i]
    }

    /// Every valid pick: the grasp sets of the objects not yet placed, with their object index.
    pub fn valid_picks(&self) -> impl Iterator<Item = (usize, &PoseSet)> + '_ {
        self.pending()
            .flat_map(move |i| self.grasp_sets[i].iter().map(move |s| (i, s)))
    }

    fn check_object(&self, i: usize) -> Result<()> {
        if i < self.objects.len() {
            Ok(())
        } else {
            Err(Error::invalid(
                "object_index",
                format!(
                    "the scene has {} objects, got index {i}",
                    self.objects.len()
                ),
            ))
        }
    }

    /// Targets object `i` may go into: of its shape and not occupied by another object.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an out-of-range object index.
    pub fn free_targets(&self, i: usize) -> Result<Vec<usize>> {
        self.check_object(i)?;
        let shape = self.objects[i].shape;
        Ok((0..self.targets.len())
            .filter(|&s| {
                self.targets[s].shape == shape
                    && self
                        .placed
                        .iter()
                        .enumerate()
                        .all(|(j, p)| j == i || *p != Some(s))
            })
            .collect())
    }

    /// The valid place poses of object `i` picked at `pick` (world frame), as pose sets: one pose per
    /// free target and symmetric turn, or an arc of poses for continuous symmetry.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an out-of-range index or when the object has no free target;
    /// [`Error::NonFinite`] for a NaN pick.
    pub fn place_sets(&self, i: usize, pick: &Pose2) -> Result<Vec<PoseSet>> {
        ensure_finite("pick", &pick.to_array())?;
        let free = self.free_targets(i)?;
        let object = &self.objects[i];
        let shape = shape_of(object.shape);
        if free.is_empty() {
            return Err(Error::invalid(
                "object_index",
                format!(
                    "object {i} ({}) has no free target in the scene",
                    shape.name
                ),
            ));
        }
        let g = object.pose.relative(pick);
        let mut sets = Vec::new();
        for s in free {
            let t = self.targets[s].pose;
            match shape.symmetry {
                Symmetry::Order(k) => {
                    for j in 0..k {
                        let p = t
                            .compose(&Pose2::rotation(TAU * f64::from(j) / f64::from(k)))
                            .compose(&g);
                        sets.push(PoseSet::Segment {
                            a: [p.x, p.y],
                            b: [p.x, p.y],
                            theta: p.theta,
                        });
                    }
                }
                Symmetry::Continuous => {
                    let r = g.x.hypot(g.y);
                    let offset = if r > 0.0 {
                        g.theta - g.y.atan2(g.x)
                    } else {
                        g.theta
                    };
                    sets.push(PoseSet::Arc {
                        centre: [t.x, t.y],
                        radius: r,
                        offset,
                        arcs: vec![(0.0, TAU)],
                    });
                }
            }
        }
        Ok(sets)
    }

    /// The footprint of object `i` in the world frame.
    pub fn object_footprint(&self, i: usize) -> Footprint {
        let o = &self.objects[i];
        shape_of(o.shape).footprint.transformed(&o.pose)
    }
}

/// A small deterministic generator (SplitMix64): the same seed gives the same samples everywhere.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_f64() * n as f64) as usize).min(n - 1)
    }
}

/// Draws a set with probability proportional to its length (uniformly by count when all are points),
/// then a pose uniformly along it. Returns the set's index and the pose.
fn sample_from(sets: &[&PoseSet], rng: &mut SplitMix64) -> (usize, Pose2) {
    let lengths: Vec<f64> = sets.iter().map(|s| s.length()).collect();
    let total: f64 = lengths.iter().sum();
    let index = if total > 0.0 {
        let mut left = rng.next_f64() * total;
        let mut chosen = lengths.len() - 1;
        for (k, l) in lengths.iter().enumerate() {
            if left < *l {
                chosen = k;
                break;
            }
            left -= l;
        }
        chosen
    } else {
        rng.below(sets.len())
    };
    (index, sets[index].pose_at(rng.next_f64()))
}

/// The scripted expert: samples a pick uniformly over the total length of the valid picks of objects
/// that have a free target, and a place uniformly among that pick's valid place poses.
#[derive(Clone, Debug)]
pub struct Oracle {
    rng: SplitMix64,
}

impl Oracle {
    pub fn new(seed: u64) -> Self {
        Oracle {
            rng: SplitMix64::new(seed),
        }
    }

    /// A pick: the object index and the gripper pose.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when no object that still needs placing can be grasped.
    pub fn sample_pick(&mut self, scene: &Scene) -> Result<(usize, Pose2)> {
        let candidates: Vec<(usize, &PoseSet)> = scene
            .valid_picks()
            .filter(|(i, _)| scene.free_targets(*i).is_ok_and(|f| !f.is_empty()))
            .collect();
        if candidates.is_empty() {
            return Err(Error::invalid(
                "scene",
                "no object left to place can be grasped (all placed, no free target, or no grasp)",
            ));
        }
        let sets: Vec<&PoseSet> = candidates.iter().map(|(_, s)| *s).collect();
        let (k, pose) = sample_from(&sets, &mut self.rng);
        Ok((candidates[k].0, pose))
    }

    /// A place pose for object `i` picked at `pick`.
    ///
    /// # Errors
    /// As [`Scene::place_sets`].
    pub fn sample_place(&mut self, scene: &Scene, i: usize, pick: &Pose2) -> Result<Pose2> {
        let sets = scene.place_sets(i, pick)?;
        let refs: Vec<&PoseSet> = sets.iter().collect();
        Ok(sample_from(&refs, &mut self.rng).1)
    }

    /// A pick and a place: `(object index, pick, place)`.
    ///
    /// # Errors
    /// As [`Oracle::sample_pick`] and [`Oracle::sample_place`].
    pub fn sample(&mut self, scene: &Scene) -> Result<(usize, Pose2, Pose2)> {
        let (i, pick) = self.sample_pick(scene)?;
        let place = self.sample_place(scene, i, &pick)?;
        Ok((i, pick, place))
    }
}

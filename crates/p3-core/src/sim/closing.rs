//! Closing the jaws on an object, simulated with rapier2d seen from above.
//!
//! The scene is set up in the gripper frame (closing axis = x): the object is a dynamic body with table
//! friction, each jaw a dynamic box on a prismatic joint, driven towards the centre by a velocity motor
//! whose force is capped at the grip force. The force cap is what keeps the jaws from crushing the
//! block; the first jaw to touch pushes and turns the object against the table's friction until it
//! lies flush between both pads, which is how a pick error turns into an in-hand offset.
//!
//! Table friction is Coulomb friction with an elliptic limit on force and torque (see
//! [`TableFriction`]), applied to the object's velocities after each step: a pushed block stops as soon
//! as the pushing stops.

use rapier2d::prelude::*;

use crate::error::{Error, Result};
use crate::grasp::GripperParams;
use crate::polygon::{self, Point};
use crate::se2::Pose2;
use crate::shapes::Shape;

/// Physical parameters of the simulator (SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimParams {
    pub dt: f64,
    /// Coulomb friction between objects and the table.
    pub table_friction: f64,
    /// Friction between the pads and the objects.
    pub pad_friction: f64,
    pub object_mass: f64,
    /// Contact force at which a closing jaw stops.
    pub grip_force: f64,
    pub closing_speed: f64,
    pub gravity: f64,
}

impl SimParams {
    /// Every parameter with its name.
    pub fn named(&self) -> [(&'static str, f64); 7] {
        [
            ("dt", self.dt),
            ("table_friction", self.table_friction),
            ("pad_friction", self.pad_friction),
            ("object_mass", self.object_mass),
            ("grip_force", self.grip_force),
            ("closing_speed", self.closing_speed),
            ("gravity", self.gravity),
        ]
    }

    /// Checks that every parameter is finite and positive.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first parameter that is not.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in self.named() {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(name, format!("must be > 0, got {v}")));
            }
        }
        Ok(())
    }
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            dt: 1.0 / 1000.0,
            table_friction: 0.5,
            pad_friction: 0.3,
            object_mass: 0.1,
            grip_force: 10.0,
            closing_speed: 0.02,
            gravity: 9.81,
        }
    }
}

/// What happened when the jaws closed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosingResult {
    /// Both jaws stopped on the object: it is held.
    pub held: bool,
    /// The object's pose in the gripper frame after closing.
    pub object_in_gripper: Pose2,
    /// Final distance between the pads (metres).
    pub gap: f64,
    /// How far each jaw stood from the centre before closing (metres).
    pub half_opening: f64,
    /// Simulation steps taken.
    pub steps: usize,
}

/// Steps the object keeps settling between the stopped jaws.
const SETTLE_STEPS: usize = 100;

fn vec2(p: Point) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32)
}

/// Convex pieces of a shape's footprint in its own frame (ring sectors for the ring).
fn convex_pieces(shape: &Shape) -> Vec<Vec<Point>> {
    match (&shape.round, shape.footprint.holes.is_empty()) {
        (Some(round), false) => {
            let n = crate::shapes::CIRCLE_SIDES;
            let ri = round.inner_radius.unwrap_or(0.0);
            (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    let b = std::f64::consts::TAU * (i + 1) as f64 / n as f64;
                    let at = |r: f64, t: f64| [r * t.cos(), r * t.sin()];
                    vec![
                        at(ri, a),
                        at(round.outer_radius, a),
                        at(round.outer_radius, b),
                        at(ri, b),
                    ]
                })
                .collect()
        }
        _ => polygon::convex_pieces(&shape.footprint.outer),
    }
}

/// The object's collider: a compound of its convex pieces, with the mass spread over its area.
pub fn object_collider(shape: &Shape, params: &SimParams) -> Result<ColliderBuilder> {
    let parts: Vec<(Pose, SharedShape)> = convex_pieces(shape)
        .iter()
        .filter_map(|piece| {
            let pts: Vec<Vector> = piece.iter().map(|&p| vec2(p)).collect();
            SharedShape::convex_polyline(pts).map(|s| (Pose::IDENTITY, s))
        })
        .collect();
    if parts.is_empty() {
        return Err(Error::invalid(
            "shape",
            format!("{} has no convex pieces", shape.name),
        ));
    }
    Ok(ColliderBuilder::compound(parts)
        .density((params.object_mass / shape.footprint.area()) as f32)
        .friction(params.pad_friction as f32)
        .restitution(0.0))
}

/// Coulomb friction of an object sliding and spinning on the table, with an elliptic limit: a block
/// that spins resists sliding less, as a real one does. Applied to the velocities after each step.
#[derive(Clone, Copy, Debug)]
pub struct TableFriction {
    mass: f64,
    inertia: f64,
    /// Largest friction impulse per step against sliding, and against spinning.
    max_impulse: f64,
    max_angular_impulse: f64,
}

impl TableFriction {
    pub fn new(shape: &Shape, mass: f64, inertia: f64, params: &SimParams) -> Self {
        let normal = params.table_friction * mass * params.gravity * params.dt;
        TableFriction {
            mass,
            inertia,
            max_impulse: normal,
            max_angular_impulse: normal * friction_radius(shape),
        }
    }

    /// The velocities after one step of friction: stopped if friction can stop the object within the
    /// step, else slowed by the largest impulse on the elliptic limit in the direction of motion.
    pub fn apply(&self, v: [f64; 2], w: f64) -> ([f64; 2], f64) {
        let (jl, ja) = (self.mass * v[0].hypot(v[1]), self.inertia * w.abs());
        let load = (jl / self.max_impulse).hypot(ja / self.max_angular_impulse);
        if load <= 1.0 {
            return ([0.0, 0.0], 0.0);
        }
        let keep = 1.0 - 1.0 / load;
        ([v[0] * keep, v[1] * keep], w * keep)
    }
}

/// Mean distance of a footprint's area from its frame origin: the lever arm of table friction
/// against spinning (for uniform pressure). Integrated on a 64 x 64 grid.
pub fn friction_radius(shape: &Shape) -> f64 {
    let f = &shape.footprint;
    let r = f.circumradius();
    let n = 64;
    let (mut sum, mut count) = (0.0, 0usize);
    for i in 0..n {
        for j in 0..n {
            let p = [
                -r + 2.0 * r * (i as f64 + 0.5) / n as f64,
                -r + 2.0 * r * (j as f64 + 0.5) / n as f64,
            ];
            if f.contains(p) {
                sum += polygon::norm(p);
                count += 1;
            }
        }
    }
    if count == 0 {
        r / 2.0
    } else {
        sum / count as f64
    }
}

/// Natural frequency of the contacts (Hz).
const CONTACT_FREQUENCY: f32 = 600.0;
/// Mass of each jaw (kg): light, so that the grip force, not the jaw's momentum, decides the squeeze.
const JAW_MASS: f64 = 0.05;
/// Gain of the jaw motors' velocity control (N per m/s): high, so the jaws keep their speed until the
/// force limit.
const MOTOR_GAIN: f64 = 200.0;

/// Closes the jaws, open to `half_opening` on either side of the gripper centre, on `shape` lying at
/// `object_in_gripper` (its pose in the gripper frame).
///
/// Each jaw is a dynamic box on a prismatic joint along the closing axis, driven towards the centre by
/// a velocity motor whose force is capped at the grip force: the jaws move at the closing speed until
/// they meet resistance, then squeeze with at most the grip force.
///
/// # Errors
/// [`Error::InvalidParameter`] for a non-positive opening or when the simulation goes non-finite.
pub fn close_jaws(
    shape: &Shape,
    object_in_gripper: Pose2,
    half_opening: f64,
    gripper: &GripperParams,
    params: &SimParams,
) -> Result<ClosingResult> {
    if !(half_opening > 0.0 && half_opening.is_finite()) {
        return Err(Error::invalid(
            "half_opening",
            format!("must be a positive distance, got {half_opening}"),
        ));
    }
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    world.integration_parameters.dt = params.dt as f32;
    // Contact tolerances scaled to centimetre-sized blocks, not the default metre-sized bodies.
    world.integration_parameters.length_unit = 0.01;
    world.integration_parameters.num_solver_iterations = 8;
    // Stiff contacts: rapier's defaults are tuned for heavier bodies, and would let the grip force
    // press the light pads millimetres into a 100 g block.
    world.integration_parameters.contact_softness = SpringCoefficients {
        natural_frequency: CONTACT_FREQUENCY,
        damping_ratio: 1.0,
    };

    let o = object_in_gripper;
    let (object, object_collider) = world.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(o.x as f32, o.y as f32))
            .rotation(o.theta as f32)
            .can_sleep(false),
        object_collider(shape, params)?,
    );
    let palm = world.insert_body(RigidBodyBuilder::fixed());
    let half_t = gripper.jaw_thickness / 2.0;
    let half_w = gripper.pad_width / 2.0;
    let jaw_density = JAW_MASS / (gripper.jaw_thickness * gripper.pad_width);
    let mut jaws = Vec::with_capacity(2);
    for side in [-1.0f64, 1.0] {
        let start = side * (half_opening + half_t);
        let (body, collider) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(start as f32, 0.0))
                .can_sleep(false),
            ColliderBuilder::cuboid(half_t as f32, half_w as f32)
                .density(jaw_density as f32)
                .friction(params.pad_friction as f32)
                .restitution(0.0),
        );
        let (lo, hi) = if side < 0.0 {
            (start, -half_t)
        } else {
            (half_t, start)
        };
        let joint = PrismaticJointBuilder::new(Vector::X)
            .limits([lo as f32, hi as f32])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity((-side * params.closing_speed) as f32, MOTOR_GAIN as f32)
            .motor_max_force(params.grip_force as f32);
        world.insert_impulse_joint(palm, body, joint);
        jaws.push((body, collider));
    }

    let mass = f64::from(world.bodies[object].mass());
    let inertia = f64::from(
        world.bodies[object]
            .mass_properties()
            .local_mprops
            .principal_inertia(),
    );
    let friction = TableFriction::new(shape, mass, inertia, params);
    let max_steps = ((half_opening / (params.closing_speed * params.dt)).ceil() as usize) * 2
        + SETTLE_STEPS * 4;
    // Settled: the jaws and the object have come to rest.
    let rest_speed = (0.02 * params.closing_speed) as f32;

    let mut settled = 0;
    let mut steps = 0;
    while steps < max_steps && settled < SETTLE_STEPS {
        world.step();
        steps += 1;
        if !world.quarantine().is_empty() {
            return Err(Error::invalid(
                "simulation",
                "the object's state became non-finite while the jaws closed",
            ));
        }
        let rb = &mut world.bodies[object];
        let (v, w) = friction.apply(
            [f64::from(rb.linvel().x), f64::from(rb.linvel().y)],
            f64::from(rb.angvel()),
        );
        rb.set_linvel(Vector::new(v[0] as f32, v[1] as f32), true);
        rb.set_angvel(w as f32, true);
        let still = jaws
            .iter()
            .all(|&(b, _)| world.bodies[b].linvel().length() < rest_speed)
            && world.bodies[object].linvel().length() < rest_speed;
        settled = if still { settled + 1 } else { 0 };
    }
    let touching = |c: ColliderHandle| {
        world
            .narrow_phase
            .contact_pair(c, object_collider)
            .is_some_and(|p| p.has_any_active_contact())
    };
    let jaw_x = |b: RigidBodyHandle| f64::from(world.bodies[b].translation().x);
    let gap = jaw_x(jaws[1].0) - jaw_x(jaws[0].0) - gripper.jaw_thickness;
    let held = jaws.iter().all(|&(_, c)| touching(c)) && gap > 1e-4;
    let rb = &world.bodies[object];
    let t = rb.translation();
    let pose = Pose2::new(
        f64::from(t.x),
        f64::from(t.y),
        f64::from(rb.rotation().angle()),
    );
    Ok(ClosingResult {
        held,
        object_in_gripper: pose,
        gap,
        half_opening,
        steps,
    })
}

//! # wqm-sim: the shared Rapier simulation of the wheeled-quadrupedal manipulator
//!
//! The world is built from the [`wqm_models::Model`] itself (no second URDF reader): one Rapier
//! rigid body per model body with the model's merged inertia, one reduced-coordinate multibody
//! joint per model joint, colliders from the model's primitive collision shapes. Each physics step
//!
//! ```text
//! tau = clip(tau_cmd, -effort, effort)          (22 joint torques, model joint order)
//! M(q) vdot + h(q, v) = tau - d qdot - friction + J_c' f_contact + J_push' w_push
//! ```
//!
//! is integrated by Rapier's multibody solver (semi-implicit Euler, fixed `dt`), with the joint
//! damping `d` and dry friction taken from the URDF `<dynamics>` tags and nothing else moving the
//! joints. State is read back in the model's conventions (Pinocchio free flyer), together with the
//! IMU quantities, wheel contacts, the EE pose and the seed's failure conditions.
#![warn(missing_docs)]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod convert;
mod pd;
pub mod terrain;

use nalgebra::{DVector, Matrix3, UnitQuaternion, Vector3};
use rapier3d_f64::prelude::*;
use serde::{Deserialize, Serialize};
use wqm_models::{base_placement, Model, Robot, SE3};

use convert::{na3, pose_of, se3_of, vec3};
pub use pd::{standing_feedforward, JointPd, PoseHold, WHEEL_BRAKE_KP};
pub use terrain::Terrain;

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A vector of the wrong length.
    #[error("{what} has length {got}, expected {expected} ({layout})")]
    Dimension {
        /// Which input.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
        /// The expected layout.
        layout: String,
    },
    /// A non-finite input (the step is refused, the state is unchanged).
    #[error("{what}[{index}] is not finite")]
    NotFinite {
        /// Which input.
        what: &'static str,
        /// First bad index.
        index: usize,
    },
    /// Settings outside their valid range.
    #[error("invalid simulator setting: {0}")]
    Settings(String),
    /// The model cannot be simulated as given.
    #[error("model: {0}")]
    Model(#[from] wqm_models::ModelError),
}

/// Shape of the wheel colliders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WheelShape {
    /// A ball of the wheel radius: one contact point under the wheel centre, smooth rolling in
    /// every direction (the default; see the rolling tests for the comparison).
    Ball,
    /// A cylinder of the wheel radius and the URDF tyre width.
    Cylinder,
}

/// Simulator settings (TOML-ready, unknown keys refused).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimSettings {
    /// Physics step, s (default 0.002: 500 Hz, four steps per 125 Hz control tick, ten per 50 Hz
    /// policy step).
    pub dt_s: f64,
    /// Rapier solver iterations per step, which Rapier runs as substeps of `dt_s` (default 2).
    /// Each costs about 0.12 ms for this 28-dof multibody whether or not there are contacts;
    /// 1 rolls 11 % slower than omega r, 2 within 2.5 %, 4 within 0.6 % (see the rolling test).
    pub solver_iterations: usize,
    /// Wheel collider shape (default ball).
    pub wheel_shape: WheelShape,
    /// Wheel tyre friction coefficient (default 0.6, the maker's wheel-ground value).
    pub wheel_friction: f64,
    /// Friction of every other robot collider (default 0.2).
    pub body_friction: f64,
    /// Ground friction factor; contact friction is the product of the two colliders' values
    /// (default 1.0, so wheel-ground friction is 0.6).
    pub ground_friction: f64,
    /// Width of cylinder wheels, m (default 0.04).
    pub wheel_width_m: f64,
    /// Apply the URDF joint damping and dry friction (default true; off only to compare the
    /// rigid-body dynamics alone against the model).
    pub joint_dynamics: bool,
    /// Fix the trunk in the world where [`Sim::set_state`] puts it (default false; for fixed-base
    /// tasks such as arm-only training and tests). Its velocity then reads zero.
    pub fixed_base: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            dt_s: 0.002,
            solver_iterations: 2,
            wheel_shape: WheelShape::Ball,
            wheel_friction: 0.6,
            body_friction: 0.2,
            ground_friction: 1.0,
            wheel_width_m: 0.04,
            joint_dynamics: true,
            fixed_base: false,
        }
    }
}

impl SimSettings {
    fn validate(&self) -> Result<(), SimError> {
        let bad = |m: &str| Err(SimError::Settings(m.to_string()));
        if !(self.dt_s > 0.0 && self.dt_s <= 0.02) {
            return bad("dt_s must be in (0, 0.02] s");
        }
        if self.solver_iterations == 0 || self.solver_iterations > 100 {
            return bad("solver_iterations must be in 1..=100");
        }
        if [self.wheel_friction, self.body_friction, self.ground_friction].iter().any(|f| !(*f >= 0.0 && f.is_finite())) {
            return bad("friction coefficients must be finite and non-negative");
        }
        if self.wheel_width_m.is_nan() || self.wheel_width_m <= 0.0 {
            return bad("wheel_width_m must be positive");
        }
        Ok(())
    }
}

/// An external wrench on the trunk for a time window (a push).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Push {
    /// Start time, s.
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Force in the world frame at the trunk's centre of mass, N.
    pub force_n: [f64; 3],
    /// Torque in the world frame, N m.
    #[serde(default)]
    pub torque_nm: [f64; 3],
}

/// Which of the seed's failure conditions holds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// Projected gravity z above -0.1: the trunk is tipped over.
    Tipped,
    /// Base height below 0.2 m above the ground under it.
    BaseTooLow,
    /// A trunk collider touches the ground.
    BaseCollision,
    /// An EE-body collider touches the ground.
    EeCollision,
}

/// Everything a controller or a metric reads from the simulator after a step.
#[derive(Clone, Debug)]
pub struct Readout {
    /// Simulation time, s.
    pub t_s: f64,
    /// Configuration, Pinocchio free-flyer layout (nq).
    pub q: DVector<f64>,
    /// Velocity, Pinocchio free-flyer layout (nv).
    pub v: DVector<f64>,
    /// Gravity direction in the base frame (unit; `[0, 0, -1]` when level).
    pub projected_gravity: Vector3<f64>,
    /// Base angular velocity in the base frame (the IMU gyro), rad/s.
    pub base_angular_velocity: Vector3<f64>,
    /// Per wheel (wheel group order): in contact with the ground.
    pub wheel_contact: Vec<bool>,
    /// Per wheel: normal contact force from the ground on the wheel, world frame, N (the
    /// friction part is not included: Rapier reports it in per-point tangent bases only).
    pub wheel_normal_force_n: Vec<Vector3<f64>>,
    /// Placement of the EE frame in the world.
    pub world_from_ee: SE3,
    /// Joint torques applied in the last step (after clipping), model joint order, N m.
    pub tau_nm: Vec<f64>,
    /// A trunk collider touches the ground.
    pub base_collision: bool,
    /// An EE-body collider touches the ground.
    pub ee_collision: bool,
    /// The first of the seed's failure conditions that holds, if any.
    pub failure: Option<Failure>,
}

/// Per model joint: where its coordinate lives in the Rapier multibody.
#[derive(Clone, Copy, Debug)]
struct JointSlot {
    link: usize,
    assembly: usize,
    /// Index in the joint's 6-vector of coordinates (3 = angular x for revolute, 0 = linear x).
    coord: usize,
}

/// The simulation of one robot on one terrain.
pub struct Sim {
    world: PhysicsWorld,
    model: Model,
    settings: SimSettings,
    terrain: Terrain,
    bodies: Vec<RigidBodyHandle>,
    /// Rapier's root body sits at the trunk's centre of mass (see [`Sim::new`]): its offset.
    base_com: Vector3<f64>,
    multibody: MultibodyIndex,
    slots: Vec<JointSlot>,
    wheel_joints: Vec<usize>,
    wheel_colliders: Vec<ColliderHandle>,
    base_colliders: Vec<ColliderHandle>,
    ee_colliders: Vec<ColliderHandle>,
    robot_collider_count: usize,
    ground: ColliderHandle,
    ee_frame: usize,
    tau: Vec<f64>,
    pushes: Vec<Push>,
    payload_kg: f64,
    trunk_mass_offset_kg: f64,
    time_s: f64,
    /// Colliders of the URDF that are meshes and therefore not simulated.
    pub ignored_meshes: Vec<String>,
}

fn groups_robot() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And)
}

fn groups_ground() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And)
}

/// Rotation taking the x axis onto the unit vector `axis`.
fn align_x(axis: &Vector3<f64>) -> Matrix3<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI))
        .to_rotation_matrix()
        .into_inner()
}

impl Sim {
    /// Builds the world for `robot` on `terrain`, standing in its `stand` pose (or the neutral
    /// configuration when it has none).
    ///
    /// Rapier integrates a free multibody root by moving its frame with the velocity of its centre
    /// of mass, which is exact only when the two coincide: the Rapier root body is therefore placed
    /// at the trunk's centre of mass, and every readout converts back to the model's base frame.
    pub fn new(robot: &Robot, settings: SimSettings, terrain: Terrain) -> Result<Self, SimError> {
        settings.validate()?;
        let model = robot.model.clone();
        let mut world = PhysicsWorld::new();
        world.gravity = vec3(&model.gravity);
        world.integration_parameters.dt = settings.dt_s;
        world.integration_parameters.num_solver_iterations = settings.solver_iterations;

        let base_com = model.bodies()[0].inertia.lever;
        // Offset of a body's Rapier frame from its model frame.
        let offset = |b: usize| if b == 0 { base_com } else { Vector3::zeros() };
        let shift = |b: usize, m: &SE3| SE3::new(m.rotation, m.translation - offset(b));

        let mut bodies = Vec::new();
        for (i, b) in model.bodies().iter().enumerate() {
            let y = &b.inertia;
            let mprops = MassProperties::with_inertia_matrix(vec3(&(y.lever - offset(i))), y.mass, convert::mat3(&y.inertia_com));
            let builder = if i == 0 && settings.fixed_base { RigidBodyBuilder::fixed() } else { RigidBodyBuilder::dynamic() };
            let rb = builder
                .additional_mass_properties(mprops)
                .linear_damping(0.0)
                .angular_damping(0.0)
                .can_sleep(false)
                .build();
            bodies.push(world.bodies.insert(rb));
        }

        for joint in model.joints() {
            let b = joint.body;
            let parent = model.bodies()[b].parent.unwrap_or(0);
            let align = align_x(&joint.axis);
            let frame1 = shift(parent, &model.bodies()[b].placement).compose(&SE3::new(align, Vector3::zeros()));
            let frame2 = SE3::new(align, Vector3::zeros());
            let mask = match joint.kind {
                wqm_models::JointKind::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
                _ => JointAxesMask::LOCKED_REVOLUTE_AXES,
            };
            let data = GenericJointBuilder::new(mask)
                .local_frame1(pose_of(&frame1))
                .local_frame2(pose_of(&frame2))
                .contacts_enabled(false)
                .build();
            world.multibody_joints.insert(bodies[parent], bodies[b], data, true);
        }

        // Colliders: primitives of the URDF, wheels replaced by the chosen wheel shape.
        let wheel_joints = robot.ids.wheel.clone();
        let wheel_bodies: Vec<usize> = wheel_joints.iter().map(|&j| model.joints()[j].body).collect();
        let ee_frame = robot.ids.ee_frame;
        let ee_body = model.frames()[ee_frame].body;
        let (mut base_colliders, mut ee_colliders, mut ignored_meshes) = (vec![], vec![], vec![]);
        let mut robot_collider_count = 0;
        for c in model.collisions() {
            if wheel_bodies.contains(&c.body) {
                continue;
            }
            let local = shift(c.body, &c.placement);
            let builder = match &c.geometry {
                wqm_models::Geometry::Box { size } => ColliderBuilder::cuboid(size[0] / 2.0, size[1] / 2.0, size[2] / 2.0),
                wqm_models::Geometry::Cylinder { radius, length } => ColliderBuilder::cylinder(length / 2.0, *radius),
                wqm_models::Geometry::Capsule { radius, length } => ColliderBuilder::capsule_z(length / 2.0, *radius),
                wqm_models::Geometry::Sphere { radius } => ColliderBuilder::ball(*radius),
                wqm_models::Geometry::Mesh { filename } => {
                    ignored_meshes.push(format!("{} ({filename})", c.link));
                    continue;
                }
            };
            // Rapier cylinders run along their y axis, URDF cylinders along z.
            let local = match c.geometry {
                wqm_models::Geometry::Cylinder { .. } => {
                    local.compose(&SE3::new(*nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2).matrix(), Vector3::zeros()))
                }
                _ => local,
            };
            let collider = builder
                .position(pose_of(&local))
                .density(0.0)
                .friction(settings.body_friction)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(groups_robot())
                .build();
            let h = world.colliders.insert_with_parent(collider, bodies[c.body], &mut world.bodies);
            if c.body == 0 {
                base_colliders.push(h);
            }
            if c.body == ee_body {
                ee_colliders.push(h);
            }
            robot_collider_count += 1;
        }
        let radius = robot.spec.wheel_radius_m;
        let mut wheel_colliders = Vec::new();
        for &j in &wheel_joints {
            let joint = &model.joints()[j];
            let builder = match settings.wheel_shape {
                WheelShape::Ball => ColliderBuilder::ball(radius),
                WheelShape::Cylinder => {
                    let to_axis = UnitQuaternion::rotation_between(&Vector3::y(), &joint.axis)
                        .unwrap_or_else(UnitQuaternion::identity)
                        .to_rotation_matrix()
                        .into_inner();
                    ColliderBuilder::cylinder(settings.wheel_width_m / 2.0, radius)
                        .position(pose_of(&SE3::new(to_axis, Vector3::zeros())))
                }
            };
            let collider = builder
                .density(0.0)
                .friction(settings.wheel_friction)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(groups_robot())
                .build();
            let h = world.colliders.insert_with_parent(collider, bodies[joint.body], &mut world.bodies);
            wheel_colliders.push(h);
            robot_collider_count += 1;
        }
        let ground = world.colliders.insert(Self::ground_collider(&terrain, &settings));

        // Damping and dry friction from the URDF, nothing else (Rapier's default is 0.1 per dof).
        let link = *world
            .multibody_joints
            .rigid_body_link(bodies[0])
            .ok_or_else(|| SimError::Settings("the robot has no joints to build a multibody from".into()))?;
        let multibody = link.multibody;
        let links: Vec<usize> =
            model.joints().iter().map(|j| world_link(&world.multibody_joints, bodies[j.body])).collect::<Result<_, _>>()?;
        let mb = world
            .multibody_joints
            .get_multibody_mut(multibody)
            .ok_or_else(|| SimError::Settings("multibody missing".into()))?;
        // Rapier settles the root's degrees of freedom (six, or none for a fixed base) lazily,
        // in its forward kinematics: do it before reading the links' offsets.
        mb.forward_kinematics(&world.bodies, true);
        mb.damping_mut().fill(0.0);
        mb.armature_mut().fill(0.0);
        mb.frictions_mut().fill(0.0);
        let mut slots = Vec::new();
        for (joint, &l) in model.joints().iter().zip(&links) {
            let link = mb.link(l).ok_or_else(|| SimError::Settings("link missing".into()))?;
            slots.push(JointSlot {
                link: l,
                assembly: link.assembly_id(),
                coord: if joint.kind == wqm_models::JointKind::Prismatic { 0 } else { 3 },
            });
        }
        if settings.joint_dynamics {
            for (joint, slot) in model.joints().iter().zip(&slots) {
                mb.damping_mut()[slot.assembly] = joint.damping;
                mb.frictions_mut()[slot.assembly] = joint.friction;
            }
        }
        let mut sim = Self {
            world,
            model,
            settings,
            terrain,
            bodies,
            base_com,
            multibody,
            slots,
            wheel_joints,
            wheel_colliders,
            base_colliders,
            ee_colliders,
            robot_collider_count,
            ground,
            ee_frame,
            tau: vec![0.0; robot.model.joints().len()],
            pushes: Vec::new(),
            payload_kg: 0.0,
            trunk_mass_offset_kg: 0.0,
            time_s: 0.0,
            ignored_meshes,
        };
        let q0 = robot.pose_q("stand").unwrap_or_else(|_| robot.model.neutral());
        sim.set_state(&q0, &DVector::zeros(sim.model.nv()))?;
        Ok(sim)
    }

    fn ground_collider(terrain: &Terrain, settings: &SimSettings) -> Collider {
        let builder = match terrain.grid() {
            None => ColliderBuilder::cuboid(500.0, 500.0, 0.5).translation(Vector::new(0.0, 0.0, -0.5)),
            Some((n, size, h)) => {
                // Parry's height fields are y-up with rows along local z and columns along local
                // x; a +90 degree rotation about x maps local y to world z and local z to world -y.
                let mut heights = rapier3d_f64::parry::utils::Array2::zeros(n, n);
                for r in 0..n {
                    for c in 0..n {
                        heights[(r, c)] = h[c * n + (n - 1 - r)];
                    }
                }
                let rot = SE3::new(
                    *nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2).matrix(),
                    Vector3::zeros(),
                );
                ColliderBuilder::heightfield(heights, Vector::new(size, 1.0, size)).position(pose_of(&rot))
            }
        };
        builder
            .friction(settings.ground_friction)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .collision_groups(groups_ground())
            .build()
    }

    /// The model simulated.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The settings in use.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// Simulation time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    fn multibody(&self) -> &Multibody {
        // The index is resolved at construction and the multibody is never split.
        match self.world.multibody_joints.get_multibody(self.multibody) {
            Some(mb) => mb,
            None => unreachable!("the robot multibody exists for the lifetime of the simulator"),
        }
    }

    /// Places the robot at `(q, v)` (model conventions) and clears the applied torques.
    pub fn set_state(&mut self, q: &DVector<f64>, v: &DVector<f64>) -> Result<(), SimError> {
        self.model.check_configuration(q.as_slice())?;
        self.model.check_velocity(v.as_slice(), "v")?;
        let base = base_placement(q);
        let root = SE3::new(base.rotation, base.act_point(&self.base_com));
        let root_handle = self.bodies[0];
        if let Some(rb) = self.world.bodies.get_mut(root_handle) {
            rb.set_position(pose_of(&root), true);
        }
        let ndofs = self.multibody().ndofs();
        let mut disp = vec![0.0; ndofs];
        {
            let mb = self.multibody();
            for (j, slot) in self.model.joints().iter().zip(&self.slots) {
                if let Some(link) = mb.link(slot.link) {
                    disp[slot.assembly] = q[j.idx_q] - link.joint().coords()[slot.coord];
                }
            }
        }
        // Root velocity in Rapier: world-frame velocity of the root body's frame (the trunk COM)
        // and world angular velocity.
        let w = base.rotation * Vector3::new(v[3], v[4], v[5]);
        let v_origin = base.rotation * Vector3::new(v[0], v[1], v[2]);
        let v_com = v_origin + w.cross(&(base.rotation * self.base_com));
        let slots = self.slots.clone();
        let (bodies_set, mbs) = (&mut self.world.bodies, &mut self.world.multibody_joints);
        let mb = match mbs.get_multibody_mut(self.multibody) {
            Some(mb) => mb,
            None => unreachable!("the robot multibody exists for the lifetime of the simulator"),
        };
        mb.forward_kinematics(bodies_set, true);
        mb.apply_displacements(&disp);
        mb.forward_kinematics(bodies_set, false);
        mb.update_rigid_bodies(bodies_set, true);
        {
            let mut gv = mb.generalized_velocity_mut();
            if !self.settings.fixed_base {
                for k in 0..3 {
                    gv[k] = v_com[k];
                    gv[k + 3] = w[k];
                }
            }
            for (j, slot) in self.model.joints().iter().zip(&slots) {
                gv[slot.assembly] = v[j.idx_v];
            }
        }
        self.tau.fill(0.0);
        Ok(())
    }

    /// Current configuration and velocity in the model's conventions, into `q` (nq) and `v` (nv).
    pub fn state_into(&self, q: &mut DVector<f64>, v: &mut DVector<f64>) {
        let mb = self.multibody();
        let root = match self.world.bodies.get(self.bodies[0]) {
            Some(rb) => se3_of(rb.position()),
            None => unreachable!("the root body exists for the lifetime of the simulator"),
        };
        let r = root.rotation;
        let origin = root.translation - r * self.base_com;
        let quat = wqm_models::spatial::quaternion_from_matrix(&r);
        q[0] = origin.x;
        q[1] = origin.y;
        q[2] = origin.z;
        q[3] = quat.i;
        q[4] = quat.j;
        q[5] = quat.k;
        q[6] = quat.w;
        let gv = mb.generalized_velocity();
        let (v_com, w) = if self.settings.fixed_base {
            (Vector3::zeros(), Vector3::zeros())
        } else {
            (Vector3::new(gv[0], gv[1], gv[2]), Vector3::new(gv[3], gv[4], gv[5]))
        };
        let v_origin = v_com - w.cross(&(r * self.base_com));
        let (lin, ang) = (r.transpose() * v_origin, r.transpose() * w);
        for k in 0..3 {
            v[k] = lin[k];
            v[k + 3] = ang[k];
        }
        for (j, slot) in self.model.joints().iter().zip(&self.slots) {
            if let Some(link) = mb.link(slot.link) {
                q[j.idx_q] = link.joint().coords()[slot.coord];
            }
            v[j.idx_v] = gv[slot.assembly];
        }
    }

    /// Current configuration and velocity (allocating).
    pub fn state(&self) -> (DVector<f64>, DVector<f64>) {
        let mut q = self.model.neutral();
        let mut v = DVector::zeros(self.model.nv());
        self.state_into(&mut q, &mut v);
        (q, v)
    }

    /// Adds a push to the schedule.
    pub fn add_push(&mut self, push: Push) {
        self.pushes.push(push);
    }

    /// Attaches (or, with 0, removes) a payload point mass at the EE frame origin, kg.
    pub fn set_payload(&mut self, mass_kg: f64) -> Result<(), SimError> {
        if !(mass_kg >= 0.0 && mass_kg.is_finite()) {
            return Err(SimError::Settings(format!("payload mass {mass_kg} kg must be finite and non-negative")));
        }
        let frame = &self.model.frames()[self.ee_frame];
        let b = frame.body;
        let y = self.model.bodies()[b].inertia.add(&wqm_models::Inertia {
            mass: mass_kg,
            lever: frame.placement.translation,
            inertia_com: Matrix3::zeros(),
        });
        let offset = if b == 0 { self.base_com } else { Vector3::zeros() };
        let mprops = MassProperties::with_inertia_matrix(vec3(&(y.lever - offset)), y.mass, convert::mat3(&y.inertia_com));
        if let Some(rb) = self.world.bodies.get_mut(self.bodies[b]) {
            rb.set_additional_mass_properties(mprops, true);
        }
        self.payload_kg = mass_kg;
        Ok(())
    }

    /// Adds `delta_kg` (negative: removes) to the trunk's mass at its centre of mass, its
    /// rotational inertia unchanged (legged_gym's added base mass, for domain randomisation). The
    /// trunk must keep at least a tenth of its model mass.
    pub fn set_trunk_mass_offset(&mut self, delta_kg: f64) -> Result<(), SimError> {
        let base = self.model.bodies()[0].inertia;
        if !(delta_kg.is_finite() && base.mass + delta_kg >= 0.1 * base.mass) {
            return Err(SimError::Settings(format!(
                "trunk mass offset {delta_kg} kg must be finite and leave at least {:.3} kg of the trunk's {:.3} kg",
                0.1 * base.mass,
                base.mass
            )));
        }
        let mprops = MassProperties::with_inertia_matrix(vec3(&(base.lever - self.base_com)), base.mass + delta_kg, convert::mat3(&base.inertia_com));
        if let Some(rb) = self.world.bodies.get_mut(self.bodies[0]) {
            rb.set_additional_mass_properties(mprops, true);
        }
        self.trunk_mass_offset_kg = delta_kg;
        Ok(())
    }

    /// The payload attached at the EE, kg.
    pub fn payload_kg(&self) -> f64 {
        self.payload_kg
    }

    /// Changes the ground friction factor (a friction change disturbance).
    pub fn set_ground_friction(&mut self, factor: f64) -> Result<(), SimError> {
        if !(factor >= 0.0 && factor.is_finite()) {
            return Err(SimError::Settings(format!("ground friction {factor} must be finite and non-negative")));
        }
        if let Some(c) = self.world.colliders.get_mut(self.ground) {
            c.set_friction(factor);
        }
        self.settings.ground_friction = factor;
        Ok(())
    }

    /// One physics step with joint torques `tau` (model joint order, N m). Torques are clipped to
    /// the URDF effort limits; a wrong length or a non-finite entry refuses the step.
    pub fn step(&mut self, tau: &[f64]) -> Result<(), SimError> {
        let n = self.model.joints().len();
        if tau.len() != n {
            return Err(SimError::Dimension { what: "tau", expected: n, got: tau.len(), layout: self.model.joint_names().join(", ") });
        }
        if let Some(index) = tau.iter().position(|x| !x.is_finite()) {
            return Err(SimError::NotFinite { what: "tau", index });
        }
        for (k, j) in self.model.joints().iter().enumerate() {
            self.tau[k] = tau[k].clamp(-j.limits.effort, j.limits.effort);
        }
        for &h in &self.bodies {
            if let Some(rb) = self.world.bodies.get_mut(h) {
                rb.reset_forces(false);
                rb.reset_torques(false);
            }
        }
        // Joint torques as equal and opposite wrenches on the two bodies of each joint: exactly
        // the generalized force tau on that joint and nothing on any other dof.
        for (k, j) in self.model.joints().iter().enumerate() {
            let child = self.bodies[j.body];
            let parent = self.bodies[self.model.bodies()[j.body].parent.unwrap_or(0)];
            let Some(child_pose) = self.world.bodies.get(child).map(|rb| se3_of(rb.position())) else { continue };
            let axis = child_pose.rotation * j.axis;
            let t = self.tau[k];
            match j.kind {
                wqm_models::JointKind::Prismatic => {
                    // A force pair along the axis acting at the joint origin.
                    let f = axis * t;
                    let point = child_pose.translation;
                    for (h, sign) in [(child, 1.0), (parent, -1.0)] {
                        if let Some(rb) = self.world.bodies.get_mut(h) {
                            let com = na3(rb.center_of_mass());
                            rb.add_force(vec3(&(f * sign)), false);
                            rb.add_torque(vec3(&((point - com).cross(&(f * sign)))), false);
                        }
                    }
                }
                _ => {
                    if let Some(rb) = self.world.bodies.get_mut(child) {
                        rb.add_torque(vec3(&(axis * t)), false);
                    }
                    if let Some(rb) = self.world.bodies.get_mut(parent) {
                        rb.add_torque(vec3(&(-axis * t)), false);
                    }
                }
            }
        }
        let now = self.time_s;
        for p in &self.pushes {
            if now >= p.start_s && now < p.start_s + p.duration_s {
                if let Some(rb) = self.world.bodies.get_mut(self.bodies[0]) {
                    rb.add_force(Vector::new(p.force_n[0], p.force_n[1], p.force_n[2]), false);
                    rb.add_torque(Vector::new(p.torque_nm[0], p.torque_nm[1], p.torque_nm[2]), false);
                }
            }
        }
        self.world.step();
        self.time_s += self.settings.dt_s;
        Ok(())
    }

    fn touching_ground(&self, colliders: &[ColliderHandle]) -> bool {
        colliders.iter().any(|&c| {
            self.world.narrow_phase.contact_pair(c, self.ground).is_some_and(|p| p.has_any_active_contact())
        })
    }

    /// Height of the ground surface under world `(x, y)`, m, by a vertical ray cast against the
    /// ground collider as Rapier sees it (valid once the world has been stepped). `None` outside
    /// the terrain patch.
    pub fn ground_height_at(&self, x: f64, y: f64) -> Option<f64> {
        let top = 20.0;
        // Parry's height-field ray cast misses exactly vertical rays over part of the patch
        // (parry3d 0.31); a direction tilted by 1e-9 rad hits, 2e-8 m off in x and y.
        let ray = Ray::new(Vector::new(x, y, top), Vector::new(1e-9, 1e-9, -1.0));
        let filter = QueryFilter::default().groups(groups_robot());
        self.world.cast_ray(&ray, 2.0 * top, true, filter).map(|(_, toi)| top - toi)
    }

    /// Normal ground contact force on each wheel (world frame, N) and whether it is in contact.
    pub fn wheel_contacts(&self) -> (Vec<bool>, Vec<Vector3<f64>>) {
        let dt = self.settings.dt_s;
        self.wheel_colliders
            .iter()
            .map(|&c| match self.world.narrow_phase.contact_pair(c, self.ground) {
                Some(p) if p.has_any_active_contact() => {
                    // The impulse acts on collider1 of the pair; the force on the wheel is the
                    // one pushing it away from the ground.
                    let imp = na3(p.total_impulse()) / dt;
                    let on_wheel = if p.collider1 == c { -imp } else { imp };
                    let f = if on_wheel.z < 0.0 { -on_wheel } else { on_wheel };
                    (true, f)
                }
                _ => (false, Vector3::zeros()),
            })
            .unzip()
    }

    /// The full readout after the last step.
    pub fn readout(&self) -> Readout {
        let (q, v) = self.state();
        let base = base_placement(&q);
        let g_dir = self.model.gravity.normalize();
        let projected_gravity = base.rotation.transpose() * g_dir;
        let (wheel_contact, wheel_normal_force_n) = self.wheel_contacts();
        let ee = &self.model.frames()[self.ee_frame];
        let world_from_ee = match self.world.bodies.get(self.bodies[ee.body]) {
            Some(rb) => {
                let b = se3_of(rb.position());
                let offset = if ee.body == 0 { self.base_com } else { Vector3::zeros() };
                let body = SE3::new(b.rotation, b.translation - b.rotation * offset);
                body.compose(&ee.placement)
            }
            None => SE3::identity(),
        };
        let base_collision = self.touching_ground(&self.base_colliders);
        let ee_collision = self.touching_ground(&self.ee_colliders);
        let ground = self.ground_height_at(q[0], q[1]).unwrap_or_else(|| self.terrain.height(q[0], q[1]));
        let height = q[2] - ground;
        let failure = if projected_gravity.z > -0.1 {
            Some(Failure::Tipped)
        } else if height < 0.2 {
            Some(Failure::BaseTooLow)
        } else if base_collision {
            Some(Failure::BaseCollision)
        } else if ee_collision {
            Some(Failure::EeCollision)
        } else {
            None
        };
        Readout {
            t_s: self.time_s,
            base_angular_velocity: Vector3::new(v[3], v[4], v[5]),
            q,
            v,
            projected_gravity,
            wheel_contact,
            wheel_normal_force_n,
            world_from_ee,
            tau_nm: self.tau.clone(),
            base_collision,
            ee_collision,
            failure,
        }
    }

    /// Number of robot colliders simulated (URDF primitives plus the wheel shapes).
    pub fn robot_collider_count(&self) -> usize {
        self.robot_collider_count
    }

    /// Joint ids of the wheels (wheel group order).
    pub fn wheel_joints(&self) -> &[usize] {
        &self.wheel_joints
    }

    /// Total mass simulated (model plus payload), kg.
    pub fn total_mass(&self) -> f64 {
        self.model.total_mass() + self.payload_kg + self.trunk_mass_offset_kg
    }
}

fn world_link(mbs: &MultibodyJointSet, body: RigidBodyHandle) -> Result<usize, SimError> {
    mbs.rigid_body_link(body).map(|l| l.id).ok_or_else(|| SimError::Settings("body is not part of the multibody".into()))
}

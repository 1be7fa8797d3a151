//! # wqm-models: the robot description and floating-base rigid-body algorithms
//!
//! For a tree of rigid bodies attached to the world by a free flyer, with configuration
//! `q = [x y z qx qy qz qw, joint positions]` and velocity `v = [v_base (base frame),
//! w_base (base frame), joint rates]` (Pinocchio's convention), this crate computes
//!
//! ```text
//! M(q) vdot + h(q, v) = tau,    h(q, v) = C(q, v) v + g(q)
//! x_frame_ddot = J(q) vdot + Jdot(q, v) v
//! ```
//!
//! with `M` by CRBA, `h`, `g` and inverse dynamics by RNEA, frame placements by forward
//! kinematics, frame Jacobians `J` and the classical bias `Jdot v`, the centre of mass and its
//! Jacobian, and integration of `q` by `v` on the manifold. An immutable [`Model`] is built once
//! from a URDF; a mutable [`Data`] holds every buffer, so that no algorithm allocates.
//!
//! The default robot, a wheeled-quadrupedal manipulator (22 actuated joints: 12 leg, 4 wheel,
//! 6 arm), is embedded: [`Robot::wqm`]. [`ArmIk`] solves arm inverse kinematics with the `k` crate.
//!
//! ```
//! use wqm_models::{compute_all_terms, Data, Robot};
//! let robot = Robot::wqm().unwrap();
//! let model = &robot.model;
//! let mut data = Data::new(model);
//! let q = robot.pose_q("stand").unwrap();
//! let v = nalgebra::DVector::zeros(model.nv());
//! compute_all_terms(model, &mut data, &q, &v).unwrap();
//! // At rest the nonlinear effects are gravity alone: the base carries the robot's weight.
//! assert!((data.nle[2] - model.total_mass() * 9.81).abs() < 1e-9);
//! ```
#![warn(missing_docs)]
// Library code handles errors; tests may unwrap.
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod algorithms;
mod control;
mod data;
mod error;
mod ik;
mod model;
pub mod policies;
mod robot;
pub mod spatial;

pub use algorithms::{
    base_placement, base_rotation, center_of_mass, compute_all_terms, compute_joint_jacobians, crba, difference,
    forward_kinematics, forward_kinematics_velocity, frame_classical_acceleration, frame_jacobian, frame_velocity,
    generalized_gravity, integrate, jacobian_center_of_mass, kinetic_energy, nonlinear_effects, rnea,
    update_frame_placements, ReferenceFrame,
};
pub use control::{ControlStatus, Controller, EeCommand, EpsRefSchedule, Measurement, PhaseVariable};
pub use data::Data;
pub use error::{ModelError, Result};
pub use ik::{from_k, to_k, ArmIk, IkSettings};
pub use model::{
    Body, Collision, Frame, FrameKind, Geometry, Joint, JointKind, JointLimits, Model, STANDARD_GRAVITY,
};
pub use robot::{Groups, PdGains, Pose, Robot, RobotIndices, RobotSpec, Wheels, WQM_TOML, WQM_URDF};
pub use spatial::{Force, Inertia, Motion, SE3};

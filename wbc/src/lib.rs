//! # wqm-wbc: weighted and hierarchical QP whole-body controllers
//!
//! For the measured `(q, v)` and wheel contacts, and a 6D EE target fixed in the world with the
//! seed's `eps_ref`, each control tick solves (Clarabel, interior point)
//!
//! ```text
//! minimize   sum_k w_k || A_k x - b_k ||^2 + w_s ||w||^2     x = [vdot, f_wheels], w = limit slacks
//! s.t.       M vdot + h = S' tau + J_c' f                    (base rows; tau follows from the joint rows)
//!            J_c vdot + Jdot_c v = -k v_c                    rolling without slip, wheels in contact
//!                                                            (sliding while skid steering: Coulomb
//!                                                            friction f_t = -mu f_z u/|u|, normal row kept)
//!            ||(f_x, f_y)|| <= mu f_z,  f_min <= f_z <= f_max
//!            |tau| <= tau_max,  joint position/velocity limits as acceleration bounds (+ w)
//! ```
//!
//! as one weighted QP ([`Mode::Weighted`]) or as a strict hierarchy of such QPs
//! ([`Mode::Hierarchical`]), and returns 22 joint torques with a [`WbcStatus`]. Tasks
//! ([`TaskKind`]) write their own rows; [`Layout`] names the decision vector; the Clarabel
//! problems keep one sparsity pattern for their lifetime and only their values change. Each QP
//! is first solved with its inequalities left out ([`direct`], a dense null-space method); that
//! solution is kept when it meets every inequality, where it is the QP's optimum, and Clarabel
//! runs only otherwise (`solver.direct_first`).
//!
//! A tick is four stages: measure ([`kinematics`]), references ([`plan`]: the seed's phase
//! `D(eps_ref)` and the loco-mani stance planner), formulate and solve ([`formulation`]),
//! extract the torques. Any failure (bad input, a failed or inaccurate solve, a torque out of
//! its limit) gives the defined fallback (the last good torques decayed, plus joint damping,
//! clipped) and says why in the status; a tick never panics.
//!
//! This crate depends on `wqm-models` only, never on the simulator.
#![warn(missing_docs)]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod controller;
pub mod direct;
mod error;
pub mod formulation;
pub mod kinematics;
mod layout;
pub mod plan;
pub mod qp;
mod settings;
pub mod skid;
pub mod tasks;

pub use controller::{Mode, SolverOutcome, WbcController, WbcStatus};
pub use error::WbcError;
pub use layout::Layout;
pub use settings::{
    ConeKind, ContactSettings, DriveSettings, EeSettings, FallbackSettings, HierarchyTurns, HqpSettings, JointTaskSettings, LimitSettings,
    PhaseSettings, SkidSettings, SolverSettings, StanceHeading, TorqueSettings, TrunkReference, TrunkSettings, WbcSettings, WheelPlacementSettings, TASK_NAMES,
};
pub use tasks::TaskKind;

//! # wqm-wbc: weighted and hierarchical QP whole-body controllers
//!
//! Will own (see the wbc/ issue): for measured `(q, v)` and wheel contacts, and a 6D EE target,
//!
//! ```text
//! minimize  sum_k w_k || A_k x - b_k ||^2     over x = [vdot, wheel contact forces]
//! s.t.      M vdot + h = S' tau + J_c' f,  rolling without slip,  f in friction cones,
//!           tau, joint position and velocity limits
//! ```
//!
//! solved with Clarabel as one weighted QP (WQP) or as a strict hierarchy (HQP), returning 22
//! joint torques and a status. It depends on `wqm-models` only, never on the simulator.
//!
//! Nothing is implemented yet: this crate only fixes the place of the controllers in the workspace.
#![warn(missing_docs)]

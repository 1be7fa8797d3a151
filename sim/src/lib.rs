//! # wqm-sim: the shared Rapier simulation of the wheeled-quadrupedal manipulator
//!
//! Will own (see the sim/ issue): a `rapier3d-f64` multibody world built from the
//! [`wqm_models::Model`] itself (same inertias, joint order and frames), driven only by the 22
//! joint torques, clipped to the URDF effort limits; flat and height-field ground with wheel
//! contacts; pushes, payloads and friction changes; state readout in the model's conventions
//! (q, v in Pinocchio's free-flyer layout, IMU, wheel contacts, EE pose); the seed's failure
//! conditions; a fixed, deterministic physics step.
//!
//! Nothing is implemented yet: this crate only fixes the place of the simulator in the workspace.
#![warn(missing_docs)]

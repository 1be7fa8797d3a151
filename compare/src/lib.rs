//! # wqm-compare: scenarios, metrics and the `wqm` command-line tool
//!
//! The only crate that knows every other one. Today it holds the `wqm model` commands
//! ([`model_cmd`]): what the robot description contains and what the rigid-body algorithms
//! compute at a given state, as a table or JSON, for users checking their robot against
//! Pinocchio or feeding notebooks.
//!
//! Will own (see the compare/ issue): the scenario library, running any set of controllers (HQP,
//! WQP, ONNX policies) through identical scenarios in the shared simulator, the seed's metrics,
//! and the `steps.csv` / `trials.csv` / manifest outputs of `wqm compare`.
#![warn(missing_docs)]
// Library code handles errors; tests may unwrap.
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

pub mod compare_cmd;
pub mod metrics;
pub mod model_cmd;
pub mod output;
pub mod plots;
#[cfg(feature = "viz")]
pub mod replay;
pub mod policy_cmd;
pub mod runner;
pub mod scenario;
pub mod sim_cmd;

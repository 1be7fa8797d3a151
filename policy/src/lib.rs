//! # wqm-policy: learned whole-body policies from ONNX files
//!
//! A policy step is
//!
//! ```text
//! o_t = [clip(scale_k * term_k(state))]_k          observation terms of the deploy contract
//! a_t = actor(o_t, c_t, z_t),  z_t = encoder(history of o)   (one graph or two files)
//! tau = Kp (a_t s + q_default - q) - Kd qdot   (non-wheel joints, legged_gym's convention)
//! tau_w = Kd_w (a_w s_w - qdot_w)              (wheels, velocity control)
//! ```
//!
//! [`Network`] loads an ONNX export (rsl_rl, Isaac Lab, legged_gym style; opset 11 to 18; one or
//! two inputs; fixed or dynamic batch) with tract, optimises it once and runs it at batch 1.
//! Depends on `wqm-models` only, never on the simulator.
//!
//! [`Contract`] is the deploy file (TOML, `deny_unknown_fields`) resolved against the robot:
//! joints mapped by name, every dimension checked against the network at load;
//! [`Contract::seed_default`] is the seed's. [`PolicyController`] runs a policy behind the
//! [`wqm_models::Controller`] interface the WBC shares.
#![warn(missing_docs)]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod contract;
mod controller;
mod fast_elu;
mod io;
mod network;
pub mod rfm;

use std::path::{Path, PathBuf};

pub use contract::{ActionScale, Contract, DeployConfig, ObsKind, ObsTerm, TensorNames};
pub use controller::{PolicyController, PolicyOptions, HOLD_POLICY_STEPS};
pub use io::{within_horizon, PolicyIo};
pub use network::{Network, TensorInfo, TESTED_OPERATORS};

/// Errors of the policy runner.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The bytes are not an ONNX model.
    #[error("not an ONNX model: {0}")]
    NotOnnx(String),
    /// tract cannot run the graph.
    #[error("tract cannot run this graph ({message}); operators in the graph: {}; tested: {}", operators.join(", "), TESTED_OPERATORS.join(", "))]
    Unsupported {
        /// tract's message.
        message: String,
        /// The graph's operator types.
        operators: Vec<String>,
    },
    /// A tensor whose shape does not fit.
    #[error("tensor '{tensor}': {message}")]
    Shape {
        /// The tensor.
        tensor: String,
        /// What is wrong.
        message: String,
    },
    /// A tensor name the network does not have.
    #[error("unknown tensor '{name}'; valid: {}", valid.join(", "))]
    UnknownTensor {
        /// The requested name.
        name: String,
        /// The network's tensors.
        valid: Vec<String>,
    },
    /// The deploy contract is malformed or does not fit the robot or the network.
    #[error("deploy contract: {0}")]
    Contract(String),
    /// Inference failed at run time.
    #[error("inference failed: {0}")]
    Runtime(String),
    /// An error about a specific file.
    #[error("{path}: {source}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// The error.
        source: Box<PolicyError>,
    },
}

impl PolicyError {
    /// The same error, naming the file it is about.
    pub fn in_file(self, path: &Path) -> Self {
        PolicyError::InFile { path: path.to_path_buf(), source: Box::new(self) }
    }
}

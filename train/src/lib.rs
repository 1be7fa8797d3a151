//! # wqm-train: PPO with the Reward Fusion Module (in progress)
//!
//! The training side of the seed, kept out of the robot-side crates. Today it holds the parts
//! of PPO that do not need automatic differentiation, each checked against hand-computed cases:
//! generalised advantage estimation ([`gae`]), the empirical observation normaliser of rsl_rl
//! that the exported ONNX graph bakes in ([`Normalizer`]), the clipped surrogate and value
//! losses as values ([`surrogate_loss`], [`value_loss`]), the approximate KL of two diagonal
//! Gaussians ([`gaussian_kl`]) and the KL-adaptive learning rate ([`AdaptiveLr`]). The
//! vectorised environments, the networks and `wqm train` are the next steps (see the trainer
//! issue); the reward itself is `wqm_policy::rfm`.
#![warn(missing_docs)]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

pub mod ppo;

pub use ppo::{bootstrap_timeouts, gae, gaussian_kl, normalize_advantages, surrogate_loss, value_loss, AdaptiveLr, Normalizer, PpoSettings};

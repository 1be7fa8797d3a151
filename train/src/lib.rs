//! # wqm-train: PPO with the Reward Fusion Module in the shared simulator
//!
//! The training side of the seed, kept out of the robot-side crates:
//!
//! - [`env`]: environments over the Rapier simulator, stepped in parallel, observing and acting
//!   through the runner's own contract code ([`wqm_policy::PolicyIo`]), rewarded by the RFM
//!   ([`wqm_policy::rfm`]), with the seed's failure conditions, domain randomisation and a
//!   terrain curriculum;
//! - [`imitate`]: the warm start by imitation of the whole-body QP controller (behaviour
//!   cloning, then DAgger), its labels the exact inverse of the policy's PD;
//! - [`residual`]: the residual action head (the network learns the correction to holding
//!   every joint where it is);
//! - [`ppo`]: PPO's arithmetic (GAE, normaliser, losses as values, KL, learning-rate schedule),
//!   each checked against hand-computed cases.
#![warn(missing_docs)]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

pub mod cmd;
pub mod env;
pub mod imitate;
pub mod learner;
pub mod onnx;
pub mod ppo;
pub mod residual;
pub mod trainer;

pub use env::{Env, EnvSettings, StepOutcome, Task, VecEnv, PRIVILEGED_DIM};
pub use trainer::{actor_contract, export_actor, read_checkpoint, student_contract, Checkpoint, Export, LogRow, TrainSettings, Trainer, LATENT_TENSOR, LOG_COLUMNS};
pub use ppo::{bootstrap_timeouts, gae, gaussian_kl, normalize_advantages, surrogate_loss, value_loss, AdaptiveLr, Normalizer, PpoSettings};

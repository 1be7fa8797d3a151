//! # wqm-policy: learned whole-body policies from ONNX files
//!
//! Will own (see the policy/ issue): loading rsl_rl / Isaac Lab / legged_gym exports with
//! tract-onnx, the observation/action contract of a deploy file checked against the model's
//! joints by name, and the seed's default contract (o_t in R^81, command c_t in R^12, latent
//! z in R^32 from 10 frames of history; 18 position and 4 wheel-velocity targets). Training
//! (the Reward Fusion Module and PPO) comes behind a feature. Depends on `wqm-models` only.
//!
//! Nothing is implemented yet: this crate only fixes the place of the policy runner in the workspace.
#![warn(missing_docs)]

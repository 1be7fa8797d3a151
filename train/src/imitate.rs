//! Warm start by imitation of a whole-body QP controller: behaviour cloning, then DAgger on the
//! policy's own states (Ross et al. 2011), before PPO fine-tuning with the RFM.
//!
//! The expert is `wqm-wbc` (WQP by default), run on the environment's measured state and
//! command, exactly as it runs on the robot. It outputs torques; the policy outputs joint
//! targets for a PD held over one policy period `T`. The label is the action whose PD gives the
//! expert's torque on average over the period, if the joint keeps its velocity:
//!
//! ```text
//! legs, arm:  q* = q + qdot T / 2 + (tau + Kd qdot) / Kp      a = (q* - q_default) / s
//! wheels:     qdot* = qdot + tau / Kd                         a = qdot* / s_w
//! ```
//!
//! (the inverse of `tau = Kp (q* - q) - Kd qdot` and `tau_w = Kd (qdot* - qdot)`). With
//! `arm_labels = "ik"` the arm's labels are joint targets from a step of differential IK toward
//! the target instead ([`ArmIkLabels`]); with `wheel_labels = "stance"` or `"reference"` the
//! measured speed in the wheels' labels is replaced by a commanded rolling speed, toward a stance
//! read from the target or along the expert's trunk reference ([`WheelStanceLabels`]). Each round,
//! every environment runs episodes acted by the expert (through the same PD, with probability
//! `beta`, drawn per episode) or by the current policy's mean action; every visited state gets the
//! expert's label; the aggregated data set trains the actor's mean (with a residual head, the
//! network is fitted to the label less the hold action, [`crate::residual`]). The loss is the error in
//! what matters, the torque: action k's error times `Kp_k s_k` (wheels `Kd_k s_k`) over the
//! joint's torque limit, squared and averaged (the PD torque error at the policy step as a
//! fraction of the limit), so that no joint group dominates by its units; `loss = "action"`
//! weighs every action equally instead (the plain behaviour-cloning loss).
//! Episodes acted by the policy measure it (success, failure) on its own states.
//! Two settings keep the aggregated data on states worth learning: `max_tilt_rad` ends an
//! episode (as a failure) once the trunk tilts past a recoverable angle, long before the seed's
//! failure conditions do, and `solved_labels_only` drops states where the expert fell back.

use std::time::Instant;

use anyhow::{bail, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use wqm_models::{Controller, Robot};
use wqm_policy::Contract;
use wqm_wbc::{Mode, WbcController, WbcSettings};

use crate::env::Env;
use crate::residual::add_hold;
use crate::trainer::Trainer;

/// Which whole-body controller is the expert.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExpertKind {
    /// The weighted QP (default: the faster one).
    #[default]
    Wqp,
    /// The hierarchical QP.
    Hqp,
}

/// What the imitation loss measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImitationLoss {
    /// The PD torque error over each joint's torque limit (default): action k's error times
    /// `Kp_k s_k` (wheels `Kd_k s_k`) over `tau_max,k`. Joints with small torques (the wrist)
    /// and the wheels' velocity commands weigh little.
    #[default]
    Torque,
    /// The action error itself (every action weighs 1: joint targets in units of their action
    /// scale, wheel speeds in units of theirs), the plain behaviour-cloning loss. Kinematic
    /// precision of the wrist and the wheels' speed count as much as the legs' targets.
    Action,
}

/// How the arm's six labels are formed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmLabels {
    /// The inverse of the PD at the expert's torque, as for the legs (default).
    #[default]
    Torque,
    /// Joint targets from a step of differential inverse kinematics toward the target, plus
    /// gravity compensation, blended with the torque labels by the phase (see [`ArmIkLabels`]).
    Ik,
}

/// How the four wheels' labels are formed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WheelLabels {
    /// The inverse of the wheels' velocity PD at the expert's torque (default): the measured
    /// speed plus the torque over `Kd`.
    #[default]
    Torque,
    /// The measured speed replaced by the rolling speed that drives the trunk along its heading
    /// to the stance the target asks for (the expert's torque over `Kd` kept), blended with the
    /// torque labels by the phase (see [`WheelStanceLabels`]).
    Stance,
    /// The measured speed replaced by the rolling speed that moves the trunk at the speed and
    /// yaw rate the expert's own trunk reference asks for (its PD's steady rates, `kp/kd` times
    /// the clipped errors; the torque over `Kd` kept), at every phase (see
    /// [`WheelStanceLabels::blend_reference`]).
    Reference,
}

/// The imitation phase (`[imitation]`; `rounds = 0`, the default, skips it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImitationSettings {
    /// DAgger rounds (default 0: no imitation phase).
    pub rounds: usize,
    /// Policy steps per environment per round (default 50).
    pub steps_per_env: usize,
    /// Probability that an episode is acted by the expert, at the first round (default 1.0:
    /// round 1 is behaviour cloning of the expert's own trajectories).
    pub beta_start: f64,
    /// ... and from `beta_rounds` rounds on (default 0.0: pure DAgger).
    pub beta_end: f64,
    /// Rounds over which beta goes linearly from `beta_start` to `beta_end` (default 10).
    pub beta_rounds: usize,
    /// Adam steps on the aggregated data per round (default 200).
    pub updates_per_round: usize,
    /// Minibatch size (default 512).
    pub minibatch: usize,
    /// Learning rate (default 1e-3).
    pub learning_rate: f64,
    /// Learning rate of the last round (default none: `learning_rate` throughout). Once the
    /// expert's share has reached `beta_end` (round `beta_rounds` on), the rate falls
    /// geometrically from `learning_rate` to this at the last round. On the bundled recipe
    /// (`models/policies/README.md`) a fall to 1e-4 left the training loss where it was and
    /// lowered the loss on fresh states by a quarter.
    pub learning_rate_final: Option<f64>,
    /// Adam steps on the whole aggregate after the last round, the rate falling linearly from
    /// the last round's to zero (default 0). The policy does not act after them, so their
    /// states are not labelled: they only fit the data better.
    pub final_updates: usize,
    /// Samples kept (the oldest dropped beyond; default 500 000).
    pub max_samples: usize,
    /// The expert (`wqp` or `hqp`).
    pub expert: ExpertKind,
    /// Label with the velocity term `qdot T / 2` (default true; false: the instantaneous
    /// inverse of the PD).
    pub lookahead: bool,
    /// Action standard deviation PPO starts from after the imitation phase (default 0.2).
    pub std_after: f64,
    /// Trunk tilt (rad) beyond which an imitation episode is ended as a failure (default pi:
    /// only the seed's failure conditions end it). States past a recoverable tilt teach the
    /// policy nothing it can use and crowd the aggregated data.
    pub max_tilt_rad: f64,
    /// Keep only the states the expert solved (default false: a fallback's torques are a label
    /// too).
    pub solved_labels_only: bool,
    /// Standard deviation of Gaussian noise added to every acted action, expert's or policy's,
    /// in action units (default 0: none). The labels stay the expert's on the state reached, so
    /// the data set holds the way back from states next to the acted trajectory (DART, Laskey
    /// et al. 2017).
    pub action_noise: f64,
    /// What the loss measures (`torque`, the default, or `action`).
    pub loss: ImitationLoss,
    /// Factor on the squared error of the arm's six actions in the loss (default 1). The
    /// torque that turns the light arm toward its target is small next to a leg's (a wrist's
    /// few tenths of a N m against tens on a knee), so at the fit's floor the part of the arm's
    /// labels that corrects an EE error is under the fit's error; this buys the arm precision
    /// at the legs' expense (measured on the bundled recipe in `models/policies/README.md`: a
    /// factor of 10 lowered the EE errors and raised the falls).
    pub arm_loss_factor: f64,
    /// Factor on the squared error of the four wheels' actions in the loss (default 1). The
    /// torque weights give a wheel's speed command about a sixth of a leg's weight (`Kd s_w`
    /// over its torque limit), so the fit leaves the wheels' speeds least precise; in a
    /// skid-steered turn, where the wheels slide against each other, that error is a yaw moment
    /// and a sideways force on the legs.
    pub wheel_loss_factor: f64,
    /// Copies of each state in which the expert skid-steers (`WbcStatus::skidding`) added to
    /// the data set (default 1: every state once). The policies cloned so far fall in the
    /// sliding turns; more copies weigh those states more in every minibatch. The fresh-state
    /// loss counts each state once.
    pub skid_sample_copies: usize,
    /// How the arm's labels are formed (`torque`, the default, or `ik`). With torque labels an
    /// EE error moves the light arm's targets by a few hundredths of a radian, the order of the
    /// fit's error, so the policy settles off the target; with `ik` it moves them by the joint
    /// motion that removes the (clipped) error, so a target error of the fit gives an EE error
    /// of the same order instead of a torque error.
    pub arm_labels: ArmLabels,
    /// With `arm_labels = "ik"`: the fraction of the clipped EE error one label corrects
    /// (default 1). It is the loop gain at the target: a target error `delta` of the fit leaves
    /// an EE error of about `J delta / arm_ik_gain` at rest.
    pub arm_ik_gain: f64,
    /// With `arm_labels = "ik"`: the fraction of the clipped EE rotation error one label
    /// corrects, where it differs from the position's `arm_ik_gain` (default: unset, the same
    /// gain). The static orientation error a fitted target error leaves scales as its inverse.
    pub arm_ik_gain_rot: Option<f64>,
    /// With `arm_labels = "ik"`: the clips of the EE position and rotation errors before the
    /// step, m and rad (default: the expert's `ee.max_error_m` and `ee.max_error_rad`). The
    /// largest step one label asks for is `arm_ik_gain` times these (`arm_ik_gain_rot` times
    /// the rotation's where it is set).
    pub arm_ik_max_error: Option<[f64; 2]>,
    /// How the wheels' labels are formed (`torque`, the default, `stance` or `reference`). A
    /// torque label is the measured speed plus the expert's torque over `Kd`, so a fitted speed
    /// error is integrated: the label at the next state repeats it on top of the speed it
    /// caused, and the trunk drifts. The kinematic labels put a commanded speed (from where the
    /// target is, or from the expert's trunk reference) in the measured speed's place, so a
    /// fitted error stays a bounded speed error.
    pub wheel_labels: WheelLabels,
    /// While the expert skid-steers (`WbcStatus::skidding`), each sliding wheel's label takes
    /// the expert's own speed reference of that wheel (`wqm_wbc::skid::Skid::wheel_speed_ref`,
    /// its wheel-spin task) in the measured speed's place, the torque over `Kd` kept:
    /// `(w_ref + tau/Kd)/s` (default false: the torque labels, `(qdot + tau/Kd)/s`). Applies with
    /// every `wheel_labels`, which leave a sliding wheel's label alone.
    pub wheel_skid_labels: bool,
    /// With `wheel_labels = "stance"`: the gain from the trunk's distance to its stance along the
    /// heading to its speed, 1/s (default 1).
    pub wheel_stance_gain: f64,
    /// With `wheel_labels = "stance"` or `"reference"`: the largest trunk speed a label asks
    /// for, m/s (default 0.5).
    pub wheel_stance_max_speed_mps: f64,
    /// With `wheel_labels = "stance"`: the gain from the trunk's yaw error (to the heading the
    /// target's orientation asks for, as the WBC's planner reads it) to its yaw rate, 1/s
    /// (default 0: the labels do not turn the trunk, the turn stays the expert's). With a
    /// positive gain the wheels spin against each other (skid steering) and the speed along the
    /// heading fades out as the yaw error grows to `wheel_stance_turn_first_rad`.
    pub wheel_stance_yaw_gain: f64,
    /// With a positive `wheel_stance_yaw_gain`, or `wheel_labels = "reference"`: the largest yaw
    /// rate a label asks for, rad/s (default 0.5).
    pub wheel_stance_max_yaw_rate_rad_s: f64,
    /// With a positive `wheel_stance_yaw_gain`: the yaw error from which the trunk only turns,
    /// rad (default 0.5, the WBC's `drive.max_yaw_error_rad`).
    pub wheel_stance_turn_first_rad: f64,
    /// With `wheel_labels = "reference"`: while the expert's phase variable D is above this
    /// value (its locomotion phase, the target far), the wheels keep the torque labels
    /// (default none: the reference labels at every D). Through the policy's PD the reference
    /// labels fail most episodes toward far targets, the torque labels far fewer; near the
    /// target the reference labels stop the trunk rolling on.
    pub wheel_torque_above_d: Option<f64>,
    /// With `wheel_labels = "reference"`: while the target is farther than this from the base
    /// horizontally, m, the wheels keep the torque labels (default none), as with
    /// `wheel_torque_above_d` but on the distance itself, which does not run ahead of the robot
    /// as `eps_ref` (and so D) can.
    pub wheel_torque_beyond_m: Option<f64>,
    /// The expert's settings (`[imitation.expert_wbc]`, the WBC's TOML; default the WBC's
    /// defaults). `drive.reference = "feedback"` makes the expert a function of what the policy
    /// observes (see `wqm_wbc::TrunkReference`).
    pub expert_wbc: WbcSettings,
}

impl Default for ImitationSettings {
    fn default() -> Self {
        Self {
            rounds: 0,
            steps_per_env: 50,
            beta_start: 1.0,
            beta_end: 0.0,
            beta_rounds: 10,
            updates_per_round: 200,
            minibatch: 512,
            learning_rate: 1e-3,
            learning_rate_final: None,
            final_updates: 0,
            max_samples: 500_000,
            expert: ExpertKind::Wqp,
            lookahead: true,
            std_after: 0.2,
            max_tilt_rad: std::f64::consts::PI,
            solved_labels_only: false,
            action_noise: 0.0,
            loss: ImitationLoss::Torque,
            arm_loss_factor: 1.0,
            wheel_loss_factor: 1.0,
            skid_sample_copies: 1,
            arm_labels: ArmLabels::Torque,
            arm_ik_gain: 1.0,
            arm_ik_gain_rot: None,
            arm_ik_max_error: None,
            wheel_labels: WheelLabels::Torque,
            wheel_skid_labels: false,
            wheel_stance_gain: 1.0,
            wheel_stance_max_speed_mps: 0.5,
            wheel_stance_yaw_gain: 0.0,
            wheel_stance_max_yaw_rate_rad_s: 0.5,
            wheel_stance_turn_first_rad: 0.5,
            wheel_torque_above_d: None,
            wheel_torque_beyond_m: None,
            expert_wbc: WbcSettings::default(),
        }
    }
}

impl ImitationSettings {
    /// Checks the ranges, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        let unit = |name: &str, x: f64| if (0.0..=1.0).contains(&x) { Ok(()) } else { Err(format!("imitation.{name} = {x}: expected a probability in [0, 1]")) };
        unit("beta_start", self.beta_start)?;
        unit("beta_end", self.beta_end)?;
        if self.rounds > 0 && (self.steps_per_env == 0 || self.minibatch == 0 || self.max_samples < self.minibatch) {
            return Err(format!(
                "imitation: steps_per_env ({}) and minibatch ({}) must be at least 1 and max_samples ({}) at least the minibatch",
                self.steps_per_env, self.minibatch, self.max_samples
            ));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(format!("imitation.learning_rate = {}: expected a positive number", self.learning_rate));
        }
        if let Some(lr) = self.learning_rate_final {
            if !(lr > 0.0 && lr <= self.learning_rate) {
                return Err(format!("imitation.learning_rate_final = {lr}: expected a positive rate at most learning_rate ({})", self.learning_rate));
            }
        }
        if !(self.arm_loss_factor > 0.0 && self.arm_loss_factor.is_finite()) {
            return Err(format!("imitation.arm_loss_factor = {}: expected a positive factor", self.arm_loss_factor));
        }
        if self.skid_sample_copies == 0 {
            return Err("imitation.skid_sample_copies = 0: expected 1 or more copies of a sliding state".into());
        }
        if !(self.wheel_loss_factor > 0.0 && self.wheel_loss_factor.is_finite()) {
            return Err(format!("imitation.wheel_loss_factor = {}: expected a positive factor", self.wheel_loss_factor));
        }
        if !(self.arm_ik_gain > 0.0 && self.arm_ik_gain <= 2.0) {
            return Err(format!("imitation.arm_ik_gain = {}: expected a fraction of the EE error in (0, 2]", self.arm_ik_gain));
        }
        if let Some(k) = self.arm_ik_gain_rot {
            if !(k > 0.0 && k <= 2.0) {
                return Err(format!("imitation.arm_ik_gain_rot = {k}: expected a fraction of the EE rotation error in (0, 2]"));
            }
        }
        if let Some([m, r]) = self.arm_ik_max_error {
            if !(m > 0.0 && r > 0.0 && m.is_finite() && r.is_finite()) {
                return Err(format!("imitation.arm_ik_max_error = [{m}, {r}]: expected positive clips [m, rad]"));
            }
        }
        if !(self.wheel_stance_gain > 0.0 && self.wheel_stance_gain.is_finite()) {
            return Err(format!("imitation.wheel_stance_gain = {}: expected a positive gain, 1/s", self.wheel_stance_gain));
        }
        if !(self.wheel_stance_max_speed_mps > 0.0 && self.wheel_stance_max_speed_mps.is_finite()) {
            return Err(format!("imitation.wheel_stance_max_speed_mps = {}: expected a positive speed, m/s", self.wheel_stance_max_speed_mps));
        }
        if !(self.wheel_stance_yaw_gain >= 0.0 && self.wheel_stance_yaw_gain.is_finite()) {
            return Err(format!("imitation.wheel_stance_yaw_gain = {}: expected a gain of 0 or more, 1/s", self.wheel_stance_yaw_gain));
        }
        if !(self.wheel_stance_max_yaw_rate_rad_s > 0.0 && self.wheel_stance_max_yaw_rate_rad_s.is_finite()) {
            return Err(format!("imitation.wheel_stance_max_yaw_rate_rad_s = {}: expected a positive yaw rate, rad/s", self.wheel_stance_max_yaw_rate_rad_s));
        }
        if !(self.wheel_stance_turn_first_rad > 0.0 && self.wheel_stance_turn_first_rad.is_finite()) {
            return Err(format!("imitation.wheel_stance_turn_first_rad = {}: expected a positive angle, rad", self.wheel_stance_turn_first_rad));
        }
        if (self.wheel_torque_above_d.is_some() || self.wheel_torque_beyond_m.is_some()) && self.wheel_labels != WheelLabels::Reference {
            return Err(format!(
                "imitation.wheel_torque_above_d / wheel_torque_beyond_m: set with wheel_labels = \"{}\"; expected wheel_labels = \"reference\" (the switches choose between the reference and the torque labels)",
                format!("{:?}", self.wheel_labels).to_lowercase()
            ));
        }
        if let Some(d) = self.wheel_torque_above_d {
            if !(0.0..=1.0).contains(&d) {
                return Err(format!("imitation.wheel_torque_above_d = {d}: expected a phase variable in [0, 1]"));
            }
        }
        if let Some(r) = self.wheel_torque_beyond_m {
            if !(r >= 0.0 && r.is_finite()) {
                return Err(format!("imitation.wheel_torque_beyond_m = {r}: expected a distance of 0 or more, m"));
            }
        }
        if !(self.action_noise >= 0.0 && self.action_noise.is_finite()) {
            return Err(format!("imitation.action_noise = {}: expected a standard deviation of 0 or more (action units)", self.action_noise));
        }
        if !(self.std_after > 0.0 && self.std_after.is_finite()) {
            return Err(format!("imitation.std_after = {}: expected a positive standard deviation", self.std_after));
        }
        self.expert_wbc.validate().map_err(|e| format!("imitation.expert_wbc: {e}"))?;
        if !(self.max_tilt_rad > 0.0 && self.max_tilt_rad <= std::f64::consts::PI) {
            return Err(format!("imitation.max_tilt_rad = {}: expected an angle in (0, pi] rad", self.max_tilt_rad));
        }
        Ok(())
    }

    /// The learning rate of round `r` (0-based): `learning_rate` until the expert's share has
    /// settled, then geometric to `learning_rate_final` at the last round.
    pub fn learning_rate_at(&self, r: usize) -> f64 {
        let Some(last) = self.learning_rate_final else { return self.learning_rate };
        let (start, end) = (self.beta_rounds, self.rounds.saturating_sub(1));
        if r <= start {
            return self.learning_rate;
        }
        if r >= end {
            return last;
        }
        let f = (r - start) as f64 / (end - start) as f64;
        self.learning_rate * (last / self.learning_rate).powf(f)
    }

    /// The expert's share of episodes at round `r` (0-based).
    pub fn beta(&self, r: usize) -> f64 {
        if self.beta_rounds == 0 || r >= self.beta_rounds {
            return if self.beta_rounds == 0 && r == 0 { self.beta_start } else { self.beta_end };
        }
        self.beta_start + (self.beta_end - self.beta_start) * r as f64 / self.beta_rounds as f64
    }
}

/// The sum of squared weighted errors between predicted and label actions (`weights` per
/// action entry, repeated over the samples).
fn weighted_sq_error(predicted: &[f32], labels: &[f32], weights: &[f32]) -> f64 {
    let ad = weights.len().max(1);
    predicted.iter().zip(labels).enumerate().map(|(i, (a, b))| ((a - b) * weights[i % ad]) as f64).map(|e| e * e).sum()
}

/// One row of the imitation log.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ImitationRow {
    /// Round (1-based).
    pub round: usize,
    /// Environment steps so far (all rounds).
    pub env_steps: u64,
    /// Expert share of episodes this round.
    pub beta: f64,
    /// Samples in the data set after this round.
    pub samples: usize,
    /// Loss of the actor on this round's new samples, before training on them (how well the
    /// policy predicted the expert on states it had not seen): mean squared PD torque error
    /// over the torque limit.
    pub fresh_loss: f64,
    /// Mean training loss over this round's Adam steps (the loss optimised: with
    /// `arm_loss_factor` on the arm's errors).
    pub train_loss: f64,
    /// Episodes acted by the policy that ended this round.
    pub policy_episodes: usize,
    /// Their success rate (at the target at the end: 5 cm, 0.1 rad by default).
    pub policy_success: f64,
    /// Their failure rate (the seed's failure conditions).
    pub policy_failure: f64,
    /// Episodes acted by the expert that ended this round.
    pub expert_episodes: usize,
    /// Their success rate.
    pub expert_success: f64,
    /// Their failure rate.
    pub expert_failure: f64,
    /// Rollout wall time, s.
    pub rollout_s: f64,
    /// Update wall time, s.
    pub update_s: f64,
}

/// Columns of `imitation_log.csv`.
pub const IMITATION_COLUMNS: &[&str] = &[
    "round",
    "env_steps",
    "beta",
    "samples",
    "fresh_loss",
    "train_loss",
    "policy_episodes",
    "policy_success",
    "policy_failure",
    "expert_episodes",
    "expert_success",
    "expert_failure",
    "rollout_s",
    "update_s",
];

impl ImitationRow {
    /// The CSV line (NaN as an empty cell; wall times 0 without `timing`).
    pub fn to_csv(&self, timing: bool) -> String {
        let f = |x: f64| if x.is_finite() { format!("{x}") } else { String::new() };
        let t = |x: f64| if timing { f(x) } else { "0".to_string() };
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.round,
            self.env_steps,
            f(self.beta),
            self.samples,
            f(self.fresh_loss),
            f(self.train_loss),
            self.policy_episodes,
            f(self.policy_success),
            f(self.policy_failure),
            self.expert_episodes,
            f(self.expert_success),
            f(self.expert_failure),
            t(self.rollout_s),
            t(self.update_s)
        )
    }
}

/// The log as CSV with its header.
pub fn imitation_csv(rows: &[ImitationRow], timing: bool) -> String {
    let mut s = IMITATION_COLUMNS.join(",");
    s.push('\n');
    for r in rows {
        s.push_str(&r.to_csv(timing));
        s.push('\n');
    }
    s
}

/// Per wheel of `robot` (its wheel order): the model joint and its action index in `contract`.
fn wheel_actions(robot: &Robot, contract: &Contract) -> Result<Vec<(usize, usize)>> {
    robot
        .ids
        .wheel
        .iter()
        .map(|&j| {
            let k = contract.joint_map.iter().position(|&c| c == j);
            k.map(|k| (j, k)).ok_or_else(|| anyhow::anyhow!("wheel joint {} is not in the policy's contract", robot.model.joints()[j].name))
        })
        .collect()
}

/// The expert of one environment.
pub struct Expert {
    wbc: WbcController,
    tau: Vec<f64>,
    lookahead: bool,
    arm_ik: Option<ArmIkLabels>,
    wheel_stance: Option<WheelStanceLabels>,
    /// The wheels' labels follow the expert's trunk reference (`wheel_labels = "reference"`).
    wheel_reference: bool,
    /// Above this D the reference labels give way to the torque labels (`wheel_torque_above_d`).
    wheel_torque_above_d: Option<f64>,
    /// Beyond this horizontal distance of the target, m, the same (`wheel_torque_beyond_m`).
    wheel_torque_beyond_m: Option<f64>,
    /// With `wheel_skid_labels`: per wheel (the robot's wheel order), the contract's action
    /// index and the joint's velocity index.
    skid_wheels: Option<Vec<(usize, usize)>>,
}

/// The arm's labels from a step of differential inverse kinematics (`arm_labels = "ik"`).
///
/// With `e` the EE error (world-aligned, the position's and the rotation vector's norms clipped
/// to `arm_ik_max_error`, by default the expert's `ee.max_error_m` and `ee.max_error_rad`), `J_a` the EE Jacobian's arm columns
/// (world-aligned, the trunk held) and `g` the arm's gravity torques at the measured state:
///
/// ```text
/// e' = (e_p, (k_r / k) e_r)                        (k_r = arm_ik_gain_rot, default k)
/// dq = J_a^T (J_a J_a^T + lambda^2 I)^-1 e'         (damped least squares, lambda = 0.05)
/// q* = q + k dq + g / Kp                            (k = arm_ik_gain)
/// a  = (1 - D) (q* - q_default) / s + D a_torque
/// ```
///
/// The PD held at `q*` moves the arm by the joint motion that removes the clipped error and
/// holds it against gravity where it arrives. `D = D(eps_ref)` is the expert's phase: far from
/// the target (locomotion) the labels are the expert's torque labels, with its arm stow task;
/// close to it, the kinematic ones. The label is a function of what the policy observes (the
/// arm's joints, the EE and the target in the base frame, gravity in the base frame, `eps_ref`).
pub struct ArmIkLabels {
    data: wqm_models::Data,
    jac: nalgebra::Matrix6xX<f64>,
    gain: f64,
    /// `k_r / k`: the rotation error's weight in the step relative to the position's (1: one gain).
    rot_ratio: Option<f64>,
    max_error_m: f64,
    max_error_rad: f64,
    ee_frame: usize,
    /// Per arm joint (arm group order): the velocity index and the contract's action index.
    joints: Vec<(usize, usize)>,
}

/// Damping of the least-squares step (m or rad): keeps `dq` bounded near singular postures.
const IK_DAMPING: f64 = 0.05;

impl ArmIkLabels {
    /// The labeller for `robot`'s arm under `contract`, with the EE error clips `max_error` (m,
    /// rad), or those of `wbc` where `None`.
    pub fn new(robot: &Robot, contract: &Contract, wbc: &WbcSettings, gain: f64, max_error: Option<[f64; 2]>) -> Result<Self> {
        let [max_error_m, max_error_rad] = max_error.unwrap_or([wbc.ee.max_error_m, wbc.ee.max_error_rad]);
        let model = &robot.model;
        let joints = robot
            .ids
            .arm
            .iter()
            .map(|&j| {
                let k = contract.joint_map.iter().position(|&c| c == j);
                k.map(|k| (model.joints()[j].idx_v, k)).ok_or_else(|| anyhow::anyhow!("arm joint {} is not in the policy's contract", model.joints()[j].name))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            data: wqm_models::Data::new(model),
            jac: nalgebra::Matrix6xX::zeros(model.nv()),
            gain,
            rot_ratio: None,
            max_error_m,
            max_error_rad,
            ee_frame: robot.ids.ee_frame,
            joints,
        })
    }

    /// The same labeller with its own gain `k_r` for the rotation error (`arm_ik_gain_rot`, in
    /// (0, 2] as `ImitationSettings::validate` checks): a label corrects `k_r` of the clipped
    /// rotation error and `arm_ik_gain` of the position's.
    pub fn with_rotation_gain(mut self, gain_rot: f64) -> Self {
        self.rot_ratio = Some(gain_rot / self.gain);
        self
    }

    /// Blends the arm's kinematic labels into `out` (torque labels of every action) with weight
    /// `1 - d`. Returns false (leaving `out` alone) where the model cannot be evaluated.
    pub fn blend(&mut self, robot: &Robot, contract: &Contract, q: &nalgebra::DVector<f64>, target: &wqm_models::SE3, d: f64, out: &mut [f32]) -> bool {
        use wqm_models as alg;
        let model = &robot.model;
        if alg::forward_kinematics(model, &mut self.data, q).is_err() {
            return false;
        }
        alg::update_frame_placements(model, &mut self.data);
        alg::compute_joint_jacobians(model, &mut self.data);
        if alg::frame_jacobian(model, &self.data, self.ee_frame, alg::ReferenceFrame::LocalWorldAligned, &mut self.jac).is_err() {
            return false;
        }
        let ee = self.data.o_m_f[self.ee_frame];
        // The expert's EE task clips its errors the same way.
        let clip = wqm_wbc::plan::Planner::clip;
        let e_p = clip(target.translation - ee.translation, self.max_error_m);
        let mut e_r = clip(wqm_models::spatial::log3(&(target.rotation * ee.rotation.transpose())), self.max_error_rad);
        if let Some(r) = self.rot_ratio {
            e_r *= r;
        }
        let e = nalgebra::Vector6::new(e_p.x, e_p.y, e_p.z, e_r.x, e_r.y, e_r.z);
        let n = self.joints.len();
        let mut ja = nalgebra::DMatrix::<f64>::zeros(6, n);
        for (c, &(iv, _)) in self.joints.iter().enumerate() {
            ja.set_column(c, &self.jac.column(iv));
        }
        let a = &ja * ja.transpose() + nalgebra::DMatrix::<f64>::identity(6, 6) * (IK_DAMPING * IK_DAMPING);
        let Some(y) = a.lu().solve(&nalgebra::DVector::from_column_slice(e.as_slice())) else { return false };
        let dq = ja.transpose() * y;
        let Ok(g) = alg::generalized_gravity(model, &mut self.data, q) else { return false };
        let cfg = &contract.config;
        let w = (1.0 - d).clamp(0.0, 1.0);
        for (c, &(iv, k)) in self.joints.iter().enumerate() {
            let joint = contract.joint_map[k];
            let qj = q[model.joints()[joint].idx_q];
            let target_q = qj + self.gain * dq[c] + g[iv] / cfg.kp[k].max(1e-9);
            let a_ik = (target_q - cfg.default_joint_pos[k]) / contract.scale[k];
            let blended = w * a_ik + (1.0 - w) * f64::from(out[k]);
            if blended.is_finite() {
                out[k] = blended.clamp(-cfg.action_clip, cfg.action_clip) as f32;
            }
        }
        true
    }
}

/// The wheels' labels from the stance the target asks for (`wheel_labels = "stance"`).
///
/// With `h` the trunk's heading (its x axis on the ground), `p_t - p_b` the target less the
/// base origin, `d` the stand pose's EE distance in front of the base origin, `a` a wheel's
/// axis in the world and `r_c` the rim point under its axle less its centre (the WBC's rolling
/// contact):
///
/// ```text
/// v  = clip(k (h . (p_t - p_b) - d), v_max)          (k = wheel_stance_gain, v_max = wheel_stance_max_speed_mps)
/// w* = -v / (h . (a x r_c))                           (no slip at r_c along h with the centre at v along h)
/// a  = a_torque + (1 - D) (w* - qdot) / s_w           (a_torque = (qdot + tau / Kd) / s_w)
/// ```
///
/// that is, the measured speed in the torque label is replaced by `w*` and the expert's torque
/// kept: the PD gives the expert's torque at `qdot = w*` and pulls a speed off `w*` back to it
/// (the wheels' torques balance the trunk, so they cannot be dropped). While the expert
/// skid-steers (`WbcStatus::skidding`) its wheels slide, their speeds are not rolling speeds,
/// and the torque labels stay.
///
/// With a positive `wheel_stance_yaw_gain` `k_psi` the trunk also turns toward the heading
/// `psi*` the target's orientation asks for (the yaw of `R_target R_ee,stand^T`, as the WBC's
/// planner reads it): `psi_dot = clip(k_psi wrap(psi* - psi), psi_dot_max)`, `v` is scaled by
/// `clip(1 - |psi* - psi| / turn_first, 0, 1)`, and each wheel adds the spin that rolls its centre
/// `p_c` at `psi_dot z x (p_c - p_b)` along its rolling direction `c = a x r_c`:
/// `-psi_dot (z x (p_c - p_b)) . c / |c|^2` (the sideways part slips: skid steering).
///
/// The stance is where the target lies in front of the trunk as the stand pose's EE does, so the
/// arm works near its stand posture (the seed's nominal deviation); the trunk drives toward it
/// along its heading only, as the wheels roll (the turn stays the expert's). The speed is a
/// function of what the policy observes (the target and gravity in the base frame, the legs'
/// joints for the wheel axes), not of the measured wheel speed, so a fitted error gives a
/// bounded speed error instead of one that the next label repeats. The wheel's rolling speed
/// neglects its shank's own rotation about the axle.
pub struct WheelStanceLabels {
    data: wqm_models::Data,
    gain: f64,
    max_speed_mps: f64,
    yaw_gain: f64,
    max_yaw_rate: f64,
    turn_first_rad: f64,
    /// The stand pose's EE orientation in the base frame.
    ee_nominal: nalgebra::Matrix3<f64>,
    /// The stand pose's EE distance in front of the base origin (along the base's x), m.
    standoff_m: f64,
    radius_m: f64,
    base_frame: usize,
    /// Per wheel: the joint's body, its axis in that body, the contract's action index, the
    /// joint's velocity index.
    wheels: Vec<(usize, nalgebra::Vector3<f64>, usize, usize)>,
}

impl WheelStanceLabels {
    /// The labeller for `robot`'s wheels under `contract`.
    pub fn new(robot: &Robot, contract: &Contract, gain: f64, max_speed_mps: f64) -> Result<Self> {
        let model = &robot.model;
        let wheels = wheel_actions(robot, contract)?
            .into_iter()
            .map(|(j, k)| {
                let joint = &model.joints()[j];
                (joint.body, joint.axis, k, joint.idx_v)
            })
            .collect();
        let mut data = wqm_models::Data::new(model);
        let stand = robot.pose_q("stand")?;
        wqm_models::forward_kinematics(model, &mut data, &stand)?;
        wqm_models::update_frame_placements(model, &mut data);
        let base = data.o_m_f[robot.ids.base_frame];
        let ee = data.o_m_f[robot.ids.ee_frame];
        let standoff_m = base.inverse().act_point(&ee.translation).x;
        let ee_nominal = base.rotation.transpose() * ee.rotation;
        Ok(Self {
            data,
            gain,
            max_speed_mps,
            yaw_gain: 0.0,
            max_yaw_rate: 0.5,
            turn_first_rad: 0.5,
            ee_nominal,
            standoff_m,
            radius_m: robot.spec.wheel_radius_m,
            base_frame: robot.ids.base_frame,
            wheels,
        })
    }

    /// The same labeller turning the trunk toward the target's heading at `yaw_gain` (1/s), at
    /// most `max_yaw_rate` (rad/s), driving only once the yaw error is under `turn_first_rad`.
    pub fn with_turn(mut self, yaw_gain: f64, max_yaw_rate: f64, turn_first_rad: f64) -> Self {
        self.yaw_gain = yaw_gain;
        self.max_yaw_rate = max_yaw_rate;
        self.turn_first_rad = turn_first_rad;
        self
    }

    /// The stand pose's EE distance in front of the base origin, m (the stance's standoff).
    pub fn standoff_m(&self) -> f64 {
        self.standoff_m
    }

    /// The trunk speed along its heading (m/s) and yaw rate (rad/s) the labels ask for at `q`,
    /// the heading and the base origin.
    fn speed(&mut self, robot: &Robot, q: &nalgebra::DVector<f64>, target: &wqm_models::SE3) -> Option<(f64, f64, nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)> {
        let (h, base) = self.heading(robot, q)?;
        let along = h.dot(&(target.translation - base.translation));
        let mut v = (self.gain * (along - self.standoff_m)).clamp(-self.max_speed_mps, self.max_speed_mps);
        let mut yaw_rate = 0.0;
        if self.yaw_gain > 0.0 {
            let wanted = wqm_wbc::plan::yaw_of(&(target.rotation * self.ee_nominal.transpose()));
            let error = wqm_wbc::plan::wrap_angle(wanted - h.y.atan2(h.x));
            yaw_rate = (self.yaw_gain * error).clamp(-self.max_yaw_rate, self.max_yaw_rate);
            v *= (1.0 - error.abs() / self.turn_first_rad).clamp(0.0, 1.0);
        }
        (v.is_finite() && yaw_rate.is_finite()).then_some((v, yaw_rate, h, base.translation))
    }

    /// Blends the wheels' stance labels into `out` (torque labels of every action, from the
    /// measurement `m`) with weight `1 - d`. Returns false (leaving `out` alone) where the model
    /// cannot be evaluated or the trunk's heading is undefined (pointing straight up or down).
    pub fn blend(&mut self, robot: &Robot, contract: &Contract, m: &wqm_models::Measurement<'_>, target: &wqm_models::SE3, d: f64, out: &mut [f32]) -> bool {
        let Some((v, yaw_rate, h, origin)) = self.speed(robot, m.q, target) else { return false };
        self.apply(contract, m.v, (v, yaw_rate), (&h, &origin), (1.0 - d).clamp(0.0, 1.0), out);
        true
    }

    /// Sets the wheels' labels in `out` (torque labels at the measurement `m`) to the rolling
    /// speeds, plus the expert's torque over `Kd`, that move the trunk as the expert's
    /// trunk reference `reference` (`WbcStatus::trunk_reference`) asks: the steady speed and
    /// yaw rate of its PD, `(kp/kd)` times the errors along the heading and in yaw, plus the
    /// reference's own rates, clipped to the labeller's largest speed and yaw rate.
    /// `drive` holds the gains. Returns false (leaving `out` alone) where the model cannot be
    /// evaluated or the heading is undefined.
    pub fn blend_reference(&mut self, robot: &Robot, contract: &Contract, m: &wqm_models::Measurement<'_>, reference: &[f64; 6], drive: &wqm_wbc::DriveSettings, out: &mut [f32]) -> bool {
        let Some((h, base)) = self.heading(robot, m.q) else { return false };
        let origin = base.translation;
        let error = nalgebra::Vector3::new(reference[0] - origin.x, reference[1] - origin.y, 0.0);
        let rate = nalgebra::Vector3::new(reference[3], reference[4], 0.0);
        let v = (drive.kp_xy / drive.kd_xy.max(1e-9) * h.dot(&error) + h.dot(&rate)).clamp(-self.max_speed_mps, self.max_speed_mps);
        let yaw_error = wqm_wbc::plan::wrap_angle(reference[2] - h.y.atan2(h.x));
        let yaw_rate = (drive.kp_yaw / drive.kd_yaw.max(1e-9) * yaw_error + reference[5]).clamp(-self.max_yaw_rate, self.max_yaw_rate);
        if !(v.is_finite() && yaw_rate.is_finite()) {
            return false;
        }
        self.apply(contract, m.v, (v, yaw_rate), (&h, &origin), 1.0, out);
        true
    }

    /// The kinematics at `q`: the trunk's heading on the ground and the base placement.
    fn heading(&mut self, robot: &Robot, q: &nalgebra::DVector<f64>) -> Option<(nalgebra::Vector3<f64>, wqm_models::SE3)> {
        let model = &robot.model;
        wqm_models::forward_kinematics(model, &mut self.data, q).ok()?;
        wqm_models::update_frame_placements(model, &mut self.data);
        let base = self.data.o_m_f[self.base_frame];
        let x = base.rotation.column(0);
        let h = nalgebra::Vector3::new(x[0], x[1], 0.0);
        let norm = h.norm();
        (norm > 1e-6).then(|| (h / norm, base))
    }

    /// Moves the wheels' torque labels in `out` (`(qdot + tau/Kd)/s`) by `w` toward
    /// `(w* + tau/Kd)/s`: the measured speed `qdot` (from `qdot_all`, the measured velocities)
    /// replaced by the kinematic speed `w*` that moves the trunk at `v` along `h` and turns it at
    /// `yaw_rate` about `origin` (the kinematics of the last `heading` call). The expert's torque
    /// is kept: at `qdot = w*` the PD gives it, and a speed off `w*` is pulled back to it.
    fn apply(&self, contract: &Contract, qdot_all: &nalgebra::DVector<f64>, (v, yaw_rate): (f64, f64), (h, origin): (&nalgebra::Vector3<f64>, &nalgebra::Vector3<f64>), w: f64, out: &mut [f32]) {
        let clip = contract.config.action_clip;
        for &(body, axis, k, iv) in &self.wheels {
            let wheel = self.data.o_m_i[body];
            let a = wheel.rotation * axis;
            // The rim point under the axle (the WBC's rolling contact): no slip there along the
            // heading, `h . (v_centre + w a x r_c) = 0` with `h . v_centre = v`.
            let r_c = wqm_wbc::kinematics::rim_offset(&a, self.radius_m);
            // The centre's velocity per unit of spin is -c (c = a x r_c, |c| = r).
            let c = a.cross(&r_c);
            let per_spin = h.dot(&c);
            // An axle along the heading (or upright) does not roll the trunk forward: keep the
            // torque label.
            if per_spin.abs() <= 0.1 * self.radius_m {
                continue;
            }
            // The turn's share: the spin that rolls the centre at the yaw's velocity along -c.
            let turn = nalgebra::Vector3::z().cross(&(wheel.translation - origin)) * yaw_rate;
            let spin = -v / per_spin - turn.dot(&c) / c.norm_squared();
            let measured = qdot_all[iv];
            let blended = f64::from(out[k]) + w * (spin - measured) / contract.scale[k];
            if blended.is_finite() {
                out[k] = blended.clamp(-clip, clip) as f32;
            }
        }
    }
}

impl std::fmt::Debug for Expert {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Expert").field("name", &self.wbc.name()).finish()
    }
}

impl Expert {
    /// An expert of `kind` with `settings` (the solver's wall-time limit lifted to 1 s so labels
    /// do not depend on the machine's load, as in comparisons).
    pub fn new(robot: &Robot, kind: ExpertKind, mut settings: WbcSettings, lookahead: bool) -> Result<Self> {
        settings.solver.time_limit_s = settings.solver.time_limit_s.max(1.0);
        let mode = match kind {
            ExpertKind::Wqp => Mode::Weighted,
            ExpertKind::Hqp => Mode::Hierarchical,
        };
        let wbc = WbcController::new(robot, mode, settings)?;
        Ok(Self { tau: vec![0.0; robot.model.joints().len()], wbc, lookahead, arm_ik: None, wheel_stance: None, wheel_reference: false, wheel_torque_above_d: None, wheel_torque_beyond_m: None, skid_wheels: None })
    }

    /// The same expert with the arm's labels from [`ArmIkLabels`] (`arm_labels = "ik"`).
    pub fn with_arm_ik(self, robot: &Robot, contract: &Contract, gain: f64, max_error: Option<[f64; 2]>) -> Result<Self> {
        self.with_arm_ik_gains(robot, contract, gain, None, max_error)
    }

    /// [`Expert::with_arm_ik`] with the rotation error's own gain `gain_rot` where given
    /// (`arm_ik_gain_rot`).
    pub fn with_arm_ik_gains(mut self, robot: &Robot, contract: &Contract, gain: f64, gain_rot: Option<f64>, max_error: Option<[f64; 2]>) -> Result<Self> {
        let ik = ArmIkLabels::new(robot, contract, self.wbc.settings(), gain, max_error)?;
        self.arm_ik = Some(match gain_rot {
            Some(k) => ik.with_rotation_gain(k),
            None => ik,
        });
        Ok(self)
    }

    /// The same expert with the wheels' labels from [`WheelStanceLabels`] (`wheel_labels = "stance"`).
    pub fn with_wheel_stance(mut self, robot: &Robot, contract: &Contract, gain: f64, max_speed_mps: f64) -> Result<Self> {
        self.wheel_stance = Some(WheelStanceLabels::new(robot, contract, gain, max_speed_mps)?);
        Ok(self)
    }

    /// The same expert with the wheels' labels from its own trunk reference
    /// ([`WheelStanceLabels::blend_reference`], `wheel_labels = "reference"`), at most
    /// `max_speed_mps` and `max_yaw_rate` (rad/s).
    pub fn with_wheel_reference(mut self, robot: &Robot, contract: &Contract, max_speed_mps: f64, max_yaw_rate: f64) -> Result<Self> {
        self.wheel_stance = Some(WheelStanceLabels::new(robot, contract, 1.0, max_speed_mps)?.with_turn(0.0, max_yaw_rate, 1.0));
        self.wheel_reference = true;
        Ok(self)
    }

    /// The same expert with the arm's and the wheels' labels as `settings` ask.
    pub fn with_labels(self, robot: &Robot, contract: &Contract, settings: &ImitationSettings) -> Result<Self> {
        let expert = match settings.arm_labels {
            ArmLabels::Torque => self,
            ArmLabels::Ik => self.with_arm_ik_gains(robot, contract, settings.arm_ik_gain, settings.arm_ik_gain_rot, settings.arm_ik_max_error)?,
        };
        let expert = if settings.wheel_skid_labels { expert.with_skid_wheel_labels(robot, contract)? } else { expert };
        match settings.wheel_labels {
            WheelLabels::Torque => Ok(expert),
            WheelLabels::Stance => {
                let labels = WheelStanceLabels::new(robot, contract, settings.wheel_stance_gain, settings.wheel_stance_max_speed_mps)?;
                let turn = (settings.wheel_stance_yaw_gain, settings.wheel_stance_max_yaw_rate_rad_s, settings.wheel_stance_turn_first_rad);
                Ok(Self { wheel_stance: Some(labels.with_turn(turn.0, turn.1, turn.2)), ..expert })
            }
            WheelLabels::Reference => Ok(expert
                .with_wheel_reference(robot, contract, settings.wheel_stance_max_speed_mps, settings.wheel_stance_max_yaw_rate_rad_s)?
                .with_wheel_torque_above_d(settings.wheel_torque_above_d)
                .with_wheel_torque_beyond_m(settings.wheel_torque_beyond_m)),
        }
    }

    /// The same expert with the torque labels for the wheels while its D is above `d` (with the
    /// reference labels, `wheel_torque_above_d`; none: the reference labels at every D).
    pub fn with_wheel_torque_above_d(mut self, d: Option<f64>) -> Self {
        self.wheel_torque_above_d = d;
        self
    }

    /// The same expert with the torque labels for the wheels while the target is farther than
    /// `r` m from the base horizontally (with the reference labels, `wheel_torque_beyond_m`).
    pub fn with_wheel_torque_beyond_m(mut self, r: Option<f64>) -> Self {
        self.wheel_torque_beyond_m = r;
        self
    }

    /// The same expert with the sliding wheels' labels from its skid-steering speed references
    /// while it skid-steers (`wheel_skid_labels = true`, see [`ImitationSettings::wheel_skid_labels`]).
    pub fn with_skid_wheel_labels(mut self, robot: &Robot, contract: &Contract) -> Result<Self> {
        let wheels = wheel_actions(robot, contract)?.into_iter().map(|(j, k)| (k, robot.model.joints()[j].idx_v)).collect();
        self.skid_wheels = Some(wheels);
        Ok(self)
    }

    /// The expert's skid-steering state of the last [`Expert::label`] call.
    pub fn skid(&self) -> &wqm_wbc::skid::Skid {
        self.wbc.skid()
    }

    /// The expert's status of the last [`Expert::label`] call.
    pub fn status(&self) -> &wqm_wbc::WbcStatus {
        self.wbc.status()
    }

    /// The expert's torques of the last [`Expert::label`] call (model joint order).
    pub fn torques(&self) -> &[f64] {
        &self.tau
    }

    /// Starts an episode at the environment's current state.
    pub fn reset(&mut self, env: &Env) {
        let wbc = &mut self.wbc;
        env.with_measurement(|m, _| wbc.reset(m));
    }

    /// The expert's torques at the environment's current state, turned into the action (policy
    /// joint order, into `out`) whose PD gives them (see the module documentation). Returns
    /// whether the expert solved (a fallback still gives a label: its fallback torques).
    pub fn label(&mut self, env: &Env, contract: &Contract, period_s: f64, out: &mut [f32]) -> bool {
        let Self { wbc, tau, lookahead, arm_ik, wheel_stance, wheel_reference, wheel_torque_above_d, wheel_torque_beyond_m, skid_wheels } = self;
        env.with_measurement(|m, command| {
            let status = wbc.control(m, command, tau);
            let model = &env.robot().model;
            let cfg = &contract.config;
            let clip = cfg.action_clip;
            for (k, &j) in contract.joint_map.iter().enumerate() {
                let joint = &model.joints()[j];
                let (q, qd) = (m.q[joint.idx_q], m.v[joint.idx_v]);
                let t = tau[j];
                let a = if contract.is_wheel[k] {
                    let kd = cfg.kd[k].max(1e-9);
                    (qd + t / kd) / contract.scale[k]
                } else {
                    let kp = cfg.kp[k].max(1e-9);
                    let ahead = if *lookahead { qd * period_s / 2.0 } else { 0.0 };
                    (q + ahead + (t + cfg.kd[k] * qd) / kp - cfg.default_joint_pos[k]) / contract.scale[k]
                };
                out[k] = if a.is_finite() { a.clamp(-clip, clip) as f32 } else { 0.0 };
            }
            let d = wbc.status().phase_d;
            let target = &command.world_from_target;
            // The target's horizontal distance from the base (the free flyer's position).
            let far = (target.translation.x - m.q[0]).hypot(target.translation.y - m.q[1]);
            let arm = arm_ik.as_mut().is_none_or(|ik| ik.blend(env.robot(), contract, m.q, target, d, out));
            // While the expert skid-steers, its wheels slide: their speeds are not the trunk's
            // rolling speeds, so the kinematic labels do not apply; with the skid labels a
            // sliding wheel's measured speed is replaced by the expert's speed reference.
            let wheels = match wheel_stance.as_mut() {
                _ if wbc.status().skidding => {
                    let skid = wbc.skid();
                    for (i, &(k, iv)) in skid_wheels.iter().flatten().enumerate() {
                        if skid.slides.get(i).copied().unwrap_or(false) {
                            let blended = f64::from(out[k]) + (skid.wheel_speed_ref[i] - m.v[iv]) / contract.scale[k];
                            if blended.is_finite() {
                                out[k] = blended.clamp(-clip, clip) as f32;
                            }
                        }
                    }
                    true
                }
                Some(_) if *wheel_reference && (wheel_torque_above_d.is_some_and(|x| d > x) || wheel_torque_beyond_m.is_some_and(|r| far > r)) => true,
                Some(ws) if *wheel_reference => ws.blend_reference(env.robot(), contract, m, &wbc.status().trunk_reference, &wbc.settings().drive, out),
                Some(ws) => ws.blend(env.robot(), contract, m, target, d, out),
                None => true,
            };
            arm && wheels && matches!(status, wqm_models::ControlStatus::Ok)
        })
    }
}

/// Per action (policy order): the weights of the imitation loss of kind `loss`.
pub fn loss_weights(contract: &Contract, loss: ImitationLoss) -> Vec<f32> {
    match loss {
        ImitationLoss::Torque => torque_weights(contract),
        ImitationLoss::Action => vec![1.0; contract.joint_map.len()],
    }
}

/// Per action (policy order): the PD torque per unit of action over the joint's torque limit,
/// `Kp s / tau_max` (wheels `Kd s / tau_max`).
pub fn torque_weights(contract: &Contract) -> Vec<f32> {
    let cfg = &contract.config;
    (0..contract.joint_map.len())
        .map(|k| {
            let gain = if contract.is_wheel[k] { cfg.kd[k] } else { cfg.kp[k] };
            (gain * contract.scale[k] / contract.torque_limits[k].max(1e-9)) as f32
        })
        .collect()
}

/// One environment's step of a round: the expert's label, whether it solved, whether it
/// skid-steered, the episode that ended (if one did).
type Labelled = (Vec<f32>, bool, bool, Option<crate::env::EpisodeInfo>);

/// The aggregated data set: raw observations and the network's targets (the labels, less the
/// hold action with a residual head).
#[derive(Clone, Debug, Default)]
struct DataSet {
    obs: Vec<f32>,
    labels: Vec<f32>,
}

impl DataSet {
    fn len(&self, od: usize) -> usize {
        self.obs.len() / od.max(1)
    }

    /// Appends, then drops the oldest beyond `max` samples.
    fn push(&mut self, obs: &[f32], labels: &[f32], od: usize, ad: usize, max: usize) {
        self.obs.extend_from_slice(obs);
        self.labels.extend_from_slice(labels);
        let n = self.len(od);
        if n > max {
            let drop = n - max;
            self.obs.drain(..drop * od);
            self.labels.drain(..drop * ad);
        }
    }
}

/// The imitation phase of a run: experts beside the trainer's environments, the data set and
/// the log.
pub struct Imitation {
    /// Settings.
    pub settings: ImitationSettings,
    experts: Vec<Expert>,
    /// Per environment: the current episode is acted by the expert.
    expert_acts: Vec<bool>,
    data: DataSet,
    /// Rounds done.
    pub round: usize,
    /// The log.
    pub log: Vec<ImitationRow>,
    rng: ChaCha8Rng,
    /// The acted actions' noise (its own stream: without noise the other draws are unchanged).
    noise_rng: ChaCha8Rng,
    /// Per action: the loss's weight (`loss_weights`, the arm's times `sqrt(arm_loss_factor)`,
    /// the wheels' times `sqrt(wheel_loss_factor)`).
    weights: Vec<f32>,
}

impl std::fmt::Debug for Imitation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Imitation").field("round", &self.round).field("experts", &self.experts.len()).finish()
    }
}

impl Imitation {
    /// Experts for each of the trainer's environments (WBC settings: the defaults).
    pub fn new(robot: &Robot, trainer: &mut Trainer, settings: ImitationSettings) -> Result<Self> {
        settings.validate().map_err(anyhow::Error::msg)?;
        if trainer.learner.dims.latent > 0 {
            bail!("imitation trains a plain actor on the observation: set network.latent_dim = 0 (the expert's full-state view takes the teacher's place)");
        }
        let experts = (0..trainer.envs().len())
            .map(|_| Expert::new(robot, settings.expert, settings.expert_wbc.clone(), settings.lookahead)?.with_labels(robot, trainer.contract(), &settings))
            .collect::<Result<Vec<_>>>()?;
        let rng = crate::trainer::stream(trainer.settings.seed, 2_000_000);
        let noise_rng = crate::trainer::stream(trainer.settings.seed, 2_000_001);
        let contract = trainer.contract();
        let arm_factor = settings.arm_loss_factor.sqrt() as f32;
        let wheel_factor = settings.wheel_loss_factor.sqrt() as f32;
        let weights = loss_weights(contract, settings.loss)
            .into_iter()
            .zip(&contract.joint_map)
            .map(|(w, j)| {
                if robot.ids.arm.contains(j) {
                    w * arm_factor
                } else if robot.ids.wheel.contains(j) {
                    w * wheel_factor
                } else {
                    w
                }
            })
            .collect();
        let mut im = Self { expert_acts: vec![true; experts.len()], experts, data: DataSet::default(), round: 0, log: Vec::new(), settings, rng, noise_rng, weights };
        trainer.envs_mut().reset_all().map_err(anyhow::Error::msg)?;
        let beta = im.settings.beta(0);
        for (i, e) in trainer.envs().envs().iter().enumerate() {
            im.experts[i].reset(e);
            im.expert_acts[i] = im.rng.random::<f64>() < beta;
        }
        Ok(im)
    }

    /// One DAgger round: rollouts (expert or policy per episode, every state labelled by the
    /// expert), aggregation, `updates_per_round` Adam steps on the actor's mean.
    pub fn round(&mut self, trainer: &mut Trainer) -> Result<ImitationRow> {
        let s = self.settings.clone();
        let beta = s.beta(self.round);
        let contract = trainer.contract().clone();
        let n = trainer.envs().len();
        let od = trainer.envs().obs_dim;
        let ad = trainer.envs().act_dim;
        let period = trainer.envs().envs().first().map_or(0.02, |e| e.decimation() as f64 * e.settings().sim.dt_s);
        let t0 = Instant::now();
        let (mut new_obs, mut new_labels) = (Vec::with_capacity(n * s.steps_per_env * od), Vec::with_capacity(n * s.steps_per_env * ad));
        let (mut policy_eps, mut expert_eps) = (Vec::new(), Vec::new());
        // The new states in which the expert skid-steered (indices into `new_obs`).
        let mut skid_states = Vec::new();
        for _ in 0..s.steps_per_env {
            let obs_raw: Vec<f32> = trainer.envs().envs().iter().flat_map(|e| e.observation().iter().copied()).collect();
            let normed = trainer.normalize_obs(&obs_raw, true);
            let mut mu = trainer.learner.actor_mean(&normed, &[], &[], n);
            let hold = trainer.hold_actions(&obs_raw, n);
            add_hold(&mut mu, &hold);
            let noise: Vec<f32> = if s.action_noise > 0.0 { (0..n * ad).map(|_| (s.action_noise * crate::trainer::normal(&mut self.noise_rng)) as f32).collect() } else { Vec::new() };
            let expert_acts = &self.expert_acts;
            let results: Vec<Result<Labelled>> = trainer
                .envs_mut()
                .envs_mut()
                .par_iter_mut()
                .zip(self.experts.par_iter_mut())
                .enumerate()
                .map(|(i, (env, expert))| {
                    let mut label = vec![0.0f32; ad];
                    let solved = expert.label(env, &contract, period, &mut label);
                    let skidding = expert.status().skidding;
                    let mut action = if expert_acts[i] { label.clone() } else { mu[i * ad..(i + 1) * ad].to_vec() };
                    if let Some(z) = noise.get(i * ad..(i + 1) * ad) {
                        action.iter_mut().zip(z).for_each(|(a, z)| *a += z);
                    }
                    let mut out = env.step(&action).map_err(anyhow::Error::msg)?;
                    if out.episode.is_none() && env.trunk_tilt_rad() > s.max_tilt_rad {
                        out.episode = Some(env.abort_episode().map_err(anyhow::Error::msg)?);
                    }
                    if out.episode.is_some() {
                        expert.reset(env);
                    }
                    Ok((label, solved, skidding, out.episode))
                })
                .collect();
            for (i, r) in results.into_iter().enumerate() {
                let (label, solved, skidding, episode) = r?;
                if solved || !s.solved_labels_only {
                    new_obs.extend_from_slice(&obs_raw[i * od..(i + 1) * od]);
                    // With a residual head the network's target is the label less the hold.
                    let held = hold.get(i * ad..(i + 1) * ad).unwrap_or(&[]);
                    new_labels.extend(label.iter().enumerate().map(|(k, &l)| l - held.get(k).copied().unwrap_or(0.0)));
                    if skidding {
                        skid_states.push(new_obs.len() / od - 1);
                    }
                }
                if let Some(e) = episode {
                    if self.expert_acts[i] { expert_eps.push(e) } else { policy_eps.push(e) }
                    self.expert_acts[i] = self.rng.random::<f64>() < beta;
                }
            }
        }
        let rollout_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        if new_obs.is_empty() {
            bail!("imitation round {}: the expert solved none of the {} states (solved_labels_only)", self.round + 1, n * s.steps_per_env);
        }
        // How well the policy predicted the expert on the new states, before learning them.
        let fresh = trainer.normalize_obs(&new_obs, false);
        let fresh_mu = trainer.learner.actor_mean(&fresh, &[], &[], new_obs.len() / od);
        let weights = self.weights.clone();
        // The fresh-state loss without `arm_loss_factor` and `wheel_loss_factor`, comparable
        // between runs.
        let fresh_loss = weighted_sq_error(&fresh_mu, &new_labels, &loss_weights(&contract, s.loss))
            / new_labels.len().max(1) as f64;
        // Extra copies of the sliding states (`skid_sample_copies`), after the states themselves.
        for _ in 1..s.skid_sample_copies {
            for &j in &skid_states {
                new_obs.extend_from_within(j * od..(j + 1) * od);
                new_labels.extend_from_within(j * ad..(j + 1) * ad);
            }
        }
        self.data.push(&new_obs, &new_labels, od, ad, s.max_samples);
        let m = self.data.len(od);
        let mut train_loss = 0.0;
        let b = s.minibatch.min(m);
        for _ in 0..s.updates_per_round {
            let (obs, labels) = self.minibatch(b, od, ad);
            let x = trainer.normalize_obs(&obs, false);
            train_loss += trainer.learner.imitate(&x, &labels, &weights, b, s.learning_rate_at(self.round));
        }
        train_loss /= s.updates_per_round.max(1) as f64;
        let update_s = t1.elapsed().as_secs_f64();
        self.round += 1;
        trainer.env_steps += (n * s.steps_per_env) as u64;
        let rate = |eps: &[crate::env::EpisodeInfo], f: fn(&crate::env::EpisodeInfo) -> bool| {
            if eps.is_empty() {
                f64::NAN
            } else {
                eps.iter().filter(|e| f(e)).count() as f64 / eps.len() as f64
            }
        };
        let row = ImitationRow {
            round: self.round,
            env_steps: trainer.env_steps,
            beta,
            samples: m,
            fresh_loss,
            train_loss,
            policy_episodes: policy_eps.len(),
            policy_success: rate(&policy_eps, |e| e.success),
            policy_failure: rate(&policy_eps, |e| e.failed),
            expert_episodes: expert_eps.len(),
            expert_success: rate(&expert_eps, |e| e.success),
            expert_failure: rate(&expert_eps, |e| e.failed),
            rollout_s,
            update_s,
        };
        self.log.push(row.clone());
        Ok(row)
    }

    /// Per action (policy order): the weight of its error in the loss.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// Samples aggregated so far (as of the last round).
    pub fn samples(&self) -> usize {
        self.log.last().map_or(0, |r| r.samples)
    }

    /// The final fit (`final_updates` Adam steps on the aggregate, the rate falling linearly to
    /// zero from the last round's). Returns the loss over the whole aggregate before and after
    /// (both 0 and no step with nothing aggregated).
    pub fn final_fit(&mut self, trainer: &mut Trainer) -> (f64, f64) {
        let s = self.settings.clone();
        let (od, ad) = (trainer.envs().obs_dim, trainer.envs().act_dim);
        let weights = self.weights.clone();
        let before = self.aggregate_loss(trainer, &weights);
        let m = self.data.len(od);
        if m == 0 {
            return (before, before);
        }
        let b = s.minibatch.min(m);
        let lr0 = s.learning_rate_at(s.rounds.saturating_sub(1));
        for k in 0..s.final_updates {
            let lr = lr0 * (1.0 - k as f64 / s.final_updates as f64);
            let (obs, labels) = self.minibatch(b, od, ad);
            let x = trainer.normalize_obs(&obs, false);
            trainer.learner.imitate(&x, &labels, &weights, b, lr);
        }
        (before, self.aggregate_loss(trainer, &weights))
    }

    /// `b` aggregated samples drawn with replacement: raw observations and labels.
    fn minibatch(&mut self, b: usize, od: usize, ad: usize) -> (Vec<f32>, Vec<f32>) {
        let m = self.data.len(od);
        let idx: Vec<usize> = (0..b).map(|_| self.rng.random_range(0..m)).collect();
        let obs = idx.iter().flat_map(|&i| self.data.obs[i * od..(i + 1) * od].iter().copied()).collect();
        let labels = idx.iter().flat_map(|&i| self.data.labels[i * ad..(i + 1) * ad].iter().copied()).collect();
        (obs, labels)
    }

    /// The loss over every aggregated sample, in chunks.
    fn aggregate_loss(&self, trainer: &mut Trainer, weights: &[f32]) -> f64 {
        let (od, ad) = (trainer.envs().obs_dim, trainer.envs().act_dim);
        let m = self.data.len(od);
        let mut sum = 0.0;
        for start in (0..m).step_by(4096) {
            let end = (start + 4096).min(m);
            let x = trainer.normalize_obs(&self.data.obs[start * od..end * od], false);
            let mu = trainer.learner.actor_mean(&x, &[], &[], end - start);
            sum += weighted_sq_error(&mu, &self.data.labels[start * ad..end * ad], weights);
        }
        sum / (m * ad).max(1) as f64
    }

    /// Ends the phase: PPO starts from the cloned actor with `std_after`, on fresh episodes.
    pub fn finish(&self, trainer: &mut Trainer) -> Result<()> {
        trainer.learner.set_std(self.settings.std_after);
        trainer.envs_mut().reset_all().map_err(anyhow::Error::msg)
    }
}

//! Training environments over the shared simulator: one [`Env`] is one robot in its own Rapier
//! world, [`VecEnv`] steps many of them in parallel (rayon), each from its own seed.
//!
//! A step takes one raw action per joint (policy joint order, the runner's contract), holds it
//! for the contract's decimation of physics steps through the same PD as the runner
//! ([`wqm_policy::PolicyIo`]), and returns the next observation, the reward and whether the
//! episode ended. Episodes end on the seed's failure conditions (terminal) or at the time limit
//! (time-out, bootstrapped by the trainer); the environment then resets itself at once, so the
//! observation returned after an end belongs to the next episode (legged_gym's convention).

use nalgebra::{DVector, Matrix3, Rotation3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use wqm_models::spatial::log3;
use wqm_models::{update_frame_placements, Data, EeCommand, EpsRefSchedule, Measurement, Robot, SE3};
use wqm_policy::rfm::{target_bearing, wheel_load_share, Rfm, RfmInput, RfmSettings, RfmTerms};
use wqm_policy::{Contract, PolicyIo};
use wqm_sim::{Sim, SimSettings, Terrain};

/// What the environment asks of the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// The seed's task: a 6D EE target fixed in the world, resampled around the robot each
    /// episode, rewarded by the RFM.
    Reach,
    /// A small check of the learning machinery: trunk fixed, hold the arm at a joint pose
    /// (stand pose plus [`EnvSettings::arm_pose_offset_rad`]); reward
    /// `exp(-||q_arm - q*||^2 / 0.5)` per step, so an episode's best return is its length in
    /// policy steps.
    ArmPose,
}

/// A closed range `[min, max]` to draw a value from, uniformly.
pub type Range = [f64; 2];

/// The terrain curriculum: rough height fields whose amplitude grows with an environment's
/// level, promoted after a successful episode and demoted after a failed one (legged_gym's
/// scheme).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Curriculum {
    /// Number of levels; level 0 is flat (default 4; 1 turns the curriculum off).
    pub levels: usize,
    /// Peak height deviation at the top level, m (default 0.04).
    pub max_amplitude_m: f64,
}

impl Default for Curriculum {
    fn default() -> Self {
        Self { levels: 4, max_amplitude_m: 0.04 }
    }
}

/// Environment settings (TOML, unknown keys refused). Ranges are `[min, max]`, drawn uniformly
/// per episode from the environment's own stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvSettings {
    /// The task (default `reach`).
    pub task: Task,
    /// Episode time limit, s (default 10).
    pub episode_s: f64,
    /// An episode of `reach` lasts until its reference has arrived and then this long, s, if
    /// that is longer than `episode_s`: `max(episode_s, eps_0 / eps_speed + settle_s)` (default
    /// none: every episode lasts `episode_s`). The training side of the scenarios' `settle_s`:
    /// a target behind the robot starts its reference far (a half turn and the distance), and
    /// without it an episode can end before the reference arrives; the targets ahead keep
    /// `episode_s`.
    pub settle_s: Option<f64>,
    /// Physics of the training worlds (default: the comparison's, 2 ms, 2 solver iterations).
    /// A coarser `dt_s` trains faster; the policy rate stays the contract's (decimation x 2 ms).
    pub sim: SimSettings,
    /// Horizontal distance of the target from the trunk, m (default 0.3 to 1.2).
    pub target_distance_m: Range,
    /// Share of `reach` episodes whose target is drawn at `far_target_distance_m` instead of
    /// `target_distance_m` (default 0: none, and no draw is spent on it, so the episodes of a
    /// recipe without it are unchanged). Far targets are the loco-mani cycle's: the policy
    /// drives to them, then reaches (with a `command_horizon_m` in its contract).
    pub far_target_fraction: f64,
    /// Horizontal distance of the far targets, m (default 2 to 5: the `loco_mani` scenario's).
    pub far_target_distance_m: Range,
    /// Target height above the ground, m (default 0.2 to 0.9).
    pub target_height_m: Range,
    /// Bearing of the target from the robot's heading, rad (default -pi to pi: all around).
    pub target_bearing_rad: Range,
    /// Largest rotation of the target's orientation away from the EE's stand orientation
    /// turned toward the target, rad (default 0.5).
    pub target_rotation_rad: f64,
    /// Reference speed `v` of `eps_ref = max(eps_0 - v t, 0)`, 1/s (default 0.5 to 1.5: the
    /// seed's `v_min < v < v_max`).
    pub eps_speed: Range,
    /// Ground friction factor (default 0.6 to 1.2).
    pub friction: Range,
    /// Payload at the EE, kg (default 0 to 1).
    pub payload_kg: Range,
    /// Mass added to the trunk at its centre of mass, kg (default -1 to 2).
    pub trunk_mass_kg: Range,
    /// Factor on every PD gain (default 0.9 to 1.1).
    pub gain_factor: Range,
    /// Factor on every motor's torque (default 0.9 to 1.1).
    pub motor_strength: Range,
    /// Physics steps before a new action reaches the PD, drawn as integers (default 0 to 2).
    pub latency_steps: [usize; 2],
    /// Terrain curriculum (reach only).
    pub curriculum: Curriculum,
    /// An episode of `reach` succeeds (and promotes its curriculum level) when it ends within
    /// this position error, m (default 0.05, the seed's threshold) ...
    pub success_position_m: f64,
    /// ... and this orientation error, rad (default 0.1).
    pub success_angle_rad: f64,
    /// Arm joint offsets from the stand pose of the `arm_pose` task, rad (arm group order).
    pub arm_pose_offset_rad: Vec<f64>,
    /// RFM settings of the `reach` reward.
    pub rfm: RfmSettings,
    /// Factor on every step's reward (default 1: the seed's terms as written; legged_gym
    /// multiplies every term by the policy period, 0.02 s, which keeps returns and value losses
    /// small at the same relative weights).
    pub reward_scale: f64,
    /// Clip every step's reward (after `reward_scale`) at zero (legged_gym's
    /// `only_positive_rewards`; default false). The RFM's cumulative penalty reaches its clip
    /// (20 per step) a few seconds into an episode that is not at the target, far above the
    /// alive bonus (2), and a failure ends the episode with nothing after it: unclipped, falling
    /// early is worth more than surviving away from the target, and PPO learns to fall.
    pub only_positive_rewards: bool,
    /// Added to the reward of a step that ends its episode by a failure, after the clip
    /// (legged_gym's `termination` term; default 0). Must be finite and not positive.
    pub termination_penalty: f64,
}

impl Default for EnvSettings {
    fn default() -> Self {
        Self {
            task: Task::Reach,
            episode_s: 10.0,
            settle_s: None,
            sim: SimSettings::default(),
            target_distance_m: [0.3, 1.2],
            far_target_fraction: 0.0,
            far_target_distance_m: [2.0, 5.0],
            target_height_m: [0.2, 0.9],
            target_bearing_rad: [-std::f64::consts::PI, std::f64::consts::PI],
            target_rotation_rad: 0.5,
            eps_speed: [0.5, 1.5],
            friction: [0.6, 1.2],
            payload_kg: [0.0, 1.0],
            trunk_mass_kg: [-1.0, 2.0],
            gain_factor: [0.9, 1.1],
            motor_strength: [0.9, 1.1],
            latency_steps: [0, 2],
            curriculum: Curriculum::default(),
            success_position_m: 0.05,
            success_angle_rad: 0.1,
            arm_pose_offset_rad: vec![0.4, -0.3, 0.3, 0.3, -0.3, 0.4],
            rfm: RfmSettings::default(),
            reward_scale: 1.0,
            only_positive_rewards: false,
            termination_penalty: 0.0,
        }
    }
}

impl EnvSettings {
    /// Settings without domain randomisation or curriculum: nominal friction, no payload, exact
    /// gains and motors, no latency, flat ground.
    pub fn nominal(task: Task) -> Self {
        Self {
            task,
            friction: [1.0, 1.0],
            payload_kg: [0.0, 0.0],
            trunk_mass_kg: [0.0, 0.0],
            gain_factor: [1.0, 1.0],
            motor_strength: [1.0, 1.0],
            latency_steps: [0, 0],
            curriculum: Curriculum { levels: 1, ..Curriculum::default() },
            ..Self::default()
        }
    }

    /// Checks ranges and dimensions; the message names the field and what was expected.
    pub fn validate(&self, robot: &Robot) -> Result<(), String> {
        let ranges = [
            ("target_distance_m", self.target_distance_m),
            ("far_target_distance_m", self.far_target_distance_m),
            ("target_height_m", self.target_height_m),
            ("target_bearing_rad", self.target_bearing_rad),
            ("eps_speed", self.eps_speed),
            ("friction", self.friction),
            ("payload_kg", self.payload_kg),
            ("trunk_mass_kg", self.trunk_mass_kg),
            ("gain_factor", self.gain_factor),
            ("motor_strength", self.motor_strength),
        ];
        for (name, [lo, hi]) in ranges {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(format!("{name} = [{lo}, {hi}]: expected finite [min, max] with min <= max"));
            }
        }
        if self.eps_speed[0] <= 0.0 || self.friction[0] <= 0.0 || self.gain_factor[0] <= 0.0 || self.motor_strength[0] <= 0.0 || self.payload_kg[0] < 0.0 {
            return Err("eps_speed, friction, gain_factor and motor_strength must be positive, payload_kg not negative".into());
        }
        if self.latency_steps[0] > self.latency_steps[1] {
            return Err(format!("latency_steps = {:?}: expected [min, max]", self.latency_steps));
        }
        if !(self.reward_scale > 0.0 && self.reward_scale.is_finite()) {
            return Err(format!("reward_scale = {}: expected a positive factor", self.reward_scale));
        }
        if !(self.termination_penalty <= 0.0 && self.termination_penalty.is_finite()) {
            return Err(format!("termination_penalty = {}: expected a finite value <= 0 (it is added on a failure)", self.termination_penalty));
        }
        if !(0.0..=1.0).contains(&self.far_target_fraction) {
            return Err(format!("far_target_fraction = {}: expected a share of the episodes in [0, 1]", self.far_target_fraction));
        }
        if !(self.target_rotation_rad >= 0.0 && self.target_rotation_rad.is_finite()) {
            return Err(format!("target_rotation_rad = {}: expected a finite angle >= 0", self.target_rotation_rad));
        }
        if !(self.episode_s > 0.0 && self.episode_s.is_finite()) {
            return Err(format!("episode_s = {}: expected a positive duration", self.episode_s));
        }
        if let Some(settle) = self.settle_s {
            if !(settle >= 0.0 && settle.is_finite()) {
                return Err(format!("settle_s = {settle}: expected a finite duration >= 0, s"));
            }
        }
        if self.curriculum.levels == 0 || !(self.curriculum.max_amplitude_m.is_finite() && self.curriculum.max_amplitude_m >= 0.0) {
            return Err("curriculum: levels must be at least 1 and max_amplitude_m not negative".into());
        }
        if self.arm_pose_offset_rad.len() != robot.ids.arm.len() {
            return Err(format!("arm_pose_offset_rad has {} entries, expected {} (one per arm joint)", self.arm_pose_offset_rad.len(), robot.ids.arm.len()));
        }
        self.rfm.validate()
    }
}

/// Dimension of the privileged state the critic (and the teacher's encoder) sees on top of the
/// observation: `e_cb / 20`, ground friction factor, payload (kg), the four wheels' normal
/// contact forces (/ 100 N), the EE twist in the base frame (6), curriculum level fraction,
/// added trunk mass (kg).
pub const PRIVILEGED_DIM: usize = 15;

/// How an episode ended, with its totals.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeInfo {
    /// Sum of rewards.
    pub ret: f64,
    /// Policy steps.
    pub length: usize,
    /// Ended by a failure condition (not the time limit).
    pub failed: bool,
    /// Which of the seed's failure conditions ended it (none at the time limit, and none when
    /// a non-finite reward or [`Env::abort_episode`] ended it).
    pub failure: Option<wqm_sim::Failure>,
    /// Within `success_position_m` and `success_angle_rad` of the target at the end (reach;
    /// the seed's 5 cm and 0.1 rad by default), or within 0.05 rad per arm joint (arm pose).
    pub success: bool,
    /// Sums over the episode of the RFM's terms (reach).
    pub terms: TermSums,
}

/// Per-episode sums of the reward's parts, before `reward_scale`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TermSums {
    /// `(1 - D) r_mani`.
    pub mani: f64,
    /// `D r_loco`.
    pub loco: f64,
    /// `r_basic`.
    pub basic: f64,
    /// `r_ep`.
    pub r_ep: f64,
    /// `r_eo`.
    pub r_eo: f64,
    /// `r_cb`.
    pub r_cb: f64,
}

impl TermSums {
    fn add(&mut self, t: &RfmTerms) {
        self.mani += (1.0 - t.d) * t.r_mani;
        self.loco += t.d * t.r_loco;
        self.basic += t.r_basic;
        self.r_ep += t.r_ep;
        self.r_eo += t.r_eo;
        self.r_cb += t.r_cb;
    }
}

/// The outcome of one policy step of one environment.
#[derive(Clone, Debug, Default)]
pub struct StepOutcome {
    /// Reward of the step.
    pub reward: f64,
    /// The episode ended by a failure condition.
    pub terminal: bool,
    /// The episode ended at the time limit.
    pub timeout: bool,
    /// The finished episode, when it ended.
    pub episode: Option<EpisodeInfo>,
}

/// Domain-randomised properties of one episode.
#[derive(Clone, Debug, PartialEq)]
struct Episode {
    friction: f64,
    payload_kg: f64,
    trunk_mass_kg: f64,
    gains: Vec<f64>,
    strength: f64,
    latency: usize,
}

/// One robot in its own world.
pub struct Env {
    robot: Robot,
    settings: EnvSettings,
    sim: Sim,
    io: PolicyIo,
    rfm: Rfm,
    rng: ChaCha8Rng,
    seed: u64,
    data: Data,
    decimation: usize,
    policy_period_s: f64,
    max_steps: usize,
    /// This episode's step limit: `max_steps`, or longer with `settle_s`.
    episode_steps: usize,
    level: usize,
    target: SE3,
    schedule: EpsRefSchedule,
    arm_target: Vec<f64>,
    arm_static: Vec<f64>,
    nominal_xy: Vec<Vector2<f64>>,
    tau_limit: Vec<f64>,
    episode: Episode,
    steps: usize,
    info: EpisodeInfo,
    q: DVector<f64>,
    v: DVector<f64>,
    tau: Vec<f64>,
    arm_q: Vec<f64>,
    privileged: [f32; PRIVILEGED_DIM],
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env").field("task", &self.settings.task).field("seed", &self.seed).field("level", &self.level).finish()
    }
}

/// Placements at `q`: world_from_ee, and the wheel centres' xy in the base frame into `wheel_xy`.
fn kinematics(robot: &Robot, data: &mut Data, q: &DVector<f64>, wheel_xy: &mut Vec<Vector2<f64>>) -> SE3 {
    if robot.wheel_xy_in_base(data, q, wheel_xy) {
        data.o_m_f[robot.ids.ee_frame]
    } else {
        SE3::identity()
    }
}

fn draw(rng: &mut ChaCha8Rng, [lo, hi]: Range) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

impl Env {
    /// An environment of `robot` under `contract`, seeded with `seed`, reset and ready.
    pub fn new(robot: &Robot, contract: Contract, settings: EnvSettings, seed: u64) -> Result<Self, String> {
        settings.validate(robot)?;
        let mut sim_settings = settings.sim.clone();
        sim_settings.fixed_base = settings.task == Task::ArmPose;
        let sim = Sim::new(robot, sim_settings, Terrain::Flat).map_err(|e| e.to_string())?;
        let policy_period = contract.config.decimation as f64 * 0.002;
        let decimation = ((policy_period / settings.sim.dt_s).round() as usize).max(1);
        let max_steps = ((settings.episode_s / policy_period).round() as usize).max(1);
        let stand = robot.pose_q("stand").map_err(|e| e.to_string())?;
        let joint_q = |q: &DVector<f64>, ids: &[usize]| -> Vec<f64> { ids.iter().map(|&j| q[robot.model.joints()[j].idx_q]).collect() };
        let arm_static = joint_q(&robot.pose_q("stow").unwrap_or_else(|_| stand.clone()), &robot.ids.arm);
        let arm_target = joint_q(&stand, &robot.ids.arm).iter().zip(&settings.arm_pose_offset_rad).map(|(a, b)| a + b).collect();
        let mut data = Data::new(&robot.model);
        let mut nominal_xy = Vec::new();
        kinematics(robot, &mut data, &stand, &mut nominal_xy);
        let n = robot.model.joints().len();
        let rfm = Rfm::new(settings.rfm.clone(), robot.spec.arm_span_m)?;
        let mut env = Self {
            io: PolicyIo::new(robot, contract),
            rfm,
            rng: ChaCha8Rng::seed_from_u64(seed),
            seed,
            data,
            decimation,
            policy_period_s: policy_period,
            max_steps,
            episode_steps: max_steps,
            level: 0,
            target: SE3::identity(),
            schedule: EpsRefSchedule { eps_0: 0.0, speed: 1.0 },
            arm_target,
            arm_static,
            nominal_xy,
            tau_limit: robot.model.joints().iter().map(|j| j.limits.effort).collect(),
            episode: Episode { friction: 1.0, payload_kg: 0.0, trunk_mass_kg: 0.0, gains: vec![1.0; n], strength: 1.0, latency: 0 },
            steps: 0,
            info: EpisodeInfo::default(),
            q: stand.clone(),
            v: DVector::zeros(robot.model.nv()),
            tau: vec![0.0; n],
            arm_q: vec![0.0; robot.ids.arm.len()],
            privileged: [0.0; PRIVILEGED_DIM],
            sim,
            robot: robot.clone(),
            settings,
        };
        env.reset()?;
        Ok(env)
    }

    /// The policy-side buffers (observation, history, last action).
    pub fn io(&self) -> &PolicyIo {
        &self.io
    }

    /// The current observation (the contract's, scaled and clipped).
    pub fn observation(&self) -> &[f32] {
        self.io.observation()
    }

    /// The privileged state of [`PRIVILEGED_DIM`] values.
    pub fn privileged(&self) -> &[f32] {
        &self.privileged
    }

    /// The terrain curriculum level.
    pub fn level(&self) -> usize {
        self.level
    }

    /// The ground of the current episode.
    pub fn terrain(&self) -> &Terrain {
        self.sim.terrain()
    }

    /// The EE's distance to the target now: position (m) and rotation angle (rad).
    pub fn ee_error(&self) -> (f64, f64) {
        pose_error(&self.target, &self.sim.readout().world_from_ee)
    }

    /// The current target in the world.
    pub fn target(&self) -> SE3 {
        self.target
    }

    /// The current episode's step limit, policy steps (`episode_s`, or longer with `settle_s`).
    pub fn episode_steps(&self) -> usize {
        self.episode_steps
    }

    /// Physics steps per policy step.
    pub fn decimation(&self) -> usize {
        self.decimation
    }

    /// The measured state and the command of the current step, as a controller on the robot
    /// would get them (the simulator's state, its wheel contacts and clock).
    pub fn with_measurement<R>(&self, f: impl FnOnce(&Measurement<'_>, &EeCommand) -> R) -> R {
        let (contact, _) = self.sim.wheel_contacts();
        let m = Measurement { t_s: self.sim.time_s(), q: &self.q, v: &self.v, wheel_contact: &contact };
        f(&m, &self.command())
    }

    /// The robot.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The settings.
    pub fn settings(&self) -> &EnvSettings {
        &self.settings
    }

    /// The current command: the target and `eps_ref` at this step.
    pub fn command(&self) -> EeCommand {
        let t = self.steps as f64 * self.decimation as f64 * self.settings.sim.dt_s;
        EeCommand { world_from_target: self.target, eps_ref: self.schedule.at(t) }
    }

    /// The trunk's tilt: the angle between its z axis and the world's (rad), at the current
    /// step.
    pub fn trunk_tilt_rad(&self) -> f64 {
        // q = [x, y, z, qx, qy, qz, qw, ...]: the z row of R has z component 1 - 2 (qx^2 + qy^2).
        let (qx, qy) = (self.q[3], self.q[4]);
        let n2 = (self.q[3].powi(2) + self.q[4].powi(2) + self.q[5].powi(2) + self.q[6].powi(2)).max(1e-12);
        (1.0 - 2.0 * (qx * qx + qy * qy) / n2).clamp(-1.0, 1.0).acos()
    }

    /// Ends the current episode as a failure (as a failure condition would, the curriculum
    /// included) and starts the next one; for callers with a stricter failure test than the
    /// seed's, such as the imitation phase's tilt limit.
    pub fn abort_episode(&mut self) -> Result<EpisodeInfo, String> {
        let mut info = std::mem::take(&mut self.info);
        info.failed = true;
        info.success = false;
        self.level = self.level.saturating_sub(1);
        self.reset()?;
        Ok(info)
    }

    /// Starts a new episode: terrain of the current level, robot in its stand pose, a new
    /// target and new randomised properties, all drawn from this environment's stream.
    pub fn reset(&mut self) -> Result<(), String> {
        let s = &self.settings;
        let reach = s.task == Task::Reach;
        // Terrain of the level (rebuilt only when the level or the draw asks for a new field).
        let levels = s.curriculum.levels;
        if reach && levels > 1 {
            let amplitude = s.curriculum.max_amplitude_m * self.level as f64 / (levels - 1) as f64;
            let terrain = if amplitude > 0.0 { Terrain::Rough { amplitude_m: amplitude, seed: self.rng.random(), size_m: 20.0, resolution_m: 0.1 } } else { Terrain::Flat };
            if &terrain != self.sim.terrain() {
                self.sim = Sim::new(&self.robot, self.sim.settings().clone(), terrain).map_err(|e| e.to_string())?;
            }
        }
        let stand = self.robot.pose_q("stand").map_err(|e| e.to_string())?;
        self.sim.set_state(&stand, &DVector::zeros(self.robot.model.nv())).map_err(|e| e.to_string())?;
        let n = self.robot.model.joints().len();
        let rng = &mut self.rng;
        self.episode = Episode {
            friction: draw(rng, s.friction),
            payload_kg: draw(rng, s.payload_kg),
            trunk_mass_kg: draw(rng, s.trunk_mass_kg),
            gains: (0..n).map(|_| draw(rng, s.gain_factor)).collect(),
            strength: draw(rng, s.motor_strength),
            latency: rng.random_range(s.latency_steps[0]..=s.latency_steps[1]).min(self.decimation - 1),
        };
        self.sim.set_ground_friction(self.episode.friction).map_err(|e| e.to_string())?;
        self.sim.set_payload(self.episode.payload_kg).map_err(|e| e.to_string())?;
        self.sim.set_trunk_mass_offset(self.episode.trunk_mass_kg).map_err(|e| e.to_string())?;
        let mut wheel_xy = Vec::new();
        let ee = kinematics(&self.robot, &mut self.data, &stand, &mut wheel_xy);
        self.target = match s.task {
            Task::Reach => {
                let bearing = draw(rng, s.target_bearing_rad);
                let far = s.far_target_fraction > 0.0 && rng.random::<f64>() < s.far_target_fraction;
                let dist = draw(rng, if far { s.far_target_distance_m } else { s.target_distance_m });
                let height = draw(rng, s.target_height_m);
                let base = self.data.o_m_f[self.robot.ids.base_frame];
                let p = Vector3::new(base.translation.x + dist * bearing.cos(), base.translation.y + dist * bearing.sin(), height);
                let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), bearing);
                let axis = Vector3::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0));
                let angle = rng.random_range(0.0..=s.target_rotation_rad);
                let tilt = if axis.norm() > 1e-6 { Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle) } else { Rotation3::identity() };
                SE3::new((tilt * yaw).into_inner() * ee.rotation, p)
            }
            Task::ArmPose => {
                let mut q = stand.clone();
                for (&j, &a) in self.robot.ids.arm.iter().zip(&self.arm_target) {
                    q[self.robot.model.joints()[j].idx_q] = a;
                }
                kinematics(&self.robot, &mut self.data, &q, &mut wheel_xy)
            }
        };
        let e = pose_error(&self.target, &ee);
        self.schedule = EpsRefSchedule { eps_0: self.settings.rfm.a1 * e.1 + self.settings.rfm.a2 * e.0, speed: draw(&mut self.rng, self.settings.eps_speed) };
        self.episode_steps = match (self.settings.task, self.settings.settle_s) {
            (Task::Reach, Some(settle)) => {
                let arrival_s = self.schedule.eps_0 / self.schedule.speed + settle;
                self.max_steps.max((arrival_s / self.policy_period_s).ceil() as usize)
            }
            _ => self.max_steps,
        };
        self.rfm.reset();
        self.io.reset();
        self.steps = 0;
        self.info = EpisodeInfo::default();
        self.observe();
        Ok(())
    }

    fn observe(&mut self) {
        self.sim.state_into(&mut self.q, &mut self.v);
        let (contact, forces) = self.sim.wheel_contacts();
        let command = self.command();
        let m = Measurement { t_s: self.sim.time_s(), q: &self.q, v: &self.v, wheel_contact: &contact };
        self.io.observe(&m, &command);
        // Privileged state: what the robot cannot measure.
        let p = &mut self.privileged;
        p[0] = (self.rfm.cumulative() / 20.0) as f32;
        p[1] = self.episode.friction as f32;
        p[2] = self.episode.payload_kg as f32;
        for k in 0..4 {
            p[3 + k] = forces.get(k).map_or(0.0, |f| (f.z / 100.0) as f32);
        }
        let twist = ee_twist_base(&self.robot, &mut self.data, &self.q, &self.v);
        for k in 0..6 {
            p[7 + k] = twist[k] as f32;
        }
        let levels = self.settings.curriculum.levels;
        p[13] = if levels > 1 { self.level as f32 / (levels - 1) as f32 } else { 0.0 };
        p[14] = self.episode.trunk_mass_kg as f32;
    }

    /// One policy step with the raw action `action` (policy joint order). A non-finite action
    /// is refused (the state is unchanged).
    pub fn step(&mut self, action: &[f32]) -> Result<StepOutcome, String> {
        if let Some(k) = action.iter().position(|a| !a.is_finite()) {
            return Err(format!("action[{k}] is not finite"));
        }
        let (mut qt, mut qdt) = (vec![0.0; self.tau.len()], vec![0.0; self.tau.len()]);
        let mut applied = false;
        for k in 0..self.decimation {
            if k == self.episode.latency {
                self.io.targets_for(action, &mut qt, &mut qdt)?;
                self.io.set_targets(&qt, &qdt);
                applied = true;
            }
            self.sim.state_into(&mut self.q, &mut self.v);
            let m = Measurement { t_s: self.sim.time_s(), q: &self.q, v: &self.v, wheel_contact: &[] };
            self.io.torques(&m, false, Some((&self.episode.gains, &self.episode.gains)), &mut self.tau);
            for t in self.tau.iter_mut() {
                *t *= self.episode.strength;
            }
            self.sim.step(&self.tau).map_err(|e| e.to_string())?;
        }
        if !applied {
            self.io.apply_action(action)?;
        }
        self.steps += 1;
        let r = self.sim.readout();
        // The seed's failure conditions, checked once per policy step (legged_gym's convention).
        let failure = if self.settings.task == Task::Reach { r.failure } else { None };
        let mut wheel_xy = Vec::new();
        kinematics(&self.robot, &mut self.data, &r.q, &mut wheel_xy);
        for (a, &j) in self.arm_q.iter_mut().zip(&self.robot.ids.arm) {
            *a = r.q[self.robot.model.joints()[j].idx_q];
        }
        let (d_p, d_theta) = pose_error(&self.target, &r.world_from_ee);
        let nj = self.tau.len();
        let reward = match self.settings.task {
            Task::Reach => {
                let qdot = r.v.rows(6, nj);
                let dev: f64 = wheel_xy.iter().zip(&self.nominal_xy).map(|(p, n)| (p - n).norm()).sum();
                let command = self.command();
                let terms = self.rfm.step(&RfmInput {
                    d_p,
                    d_theta_frobenius: std::f64::consts::SQRT_2 * d_theta,
                    eps_ref: command.eps_ref,
                    all_wheels_contact: r.wheel_contact.iter().all(|c| *c),
                    collision: r.base_collision || r.ee_collision,
                    alive: failure.is_none(),
                    arm_q: &self.arm_q,
                    arm_q_static: &self.arm_static,
                    action: Some(self.io.last_action()),
                    tau: &r.tau_nm,
                    qdot: qdot.as_slice(),
                    tau_limit: &self.tau_limit,
                    base_angular_velocity_sq: r.base_angular_velocity.norm_squared(),
                    base_linear_velocity_xy_sq: r.v[0].powi(2) + r.v[1].powi(2),
                    projected_gravity_xy_sq: r.projected_gravity.x.powi(2) + r.projected_gravity.y.powi(2),
                    nominal_dev_m: dev,
                    target_bearing_rad: {
                        let base = wqm_models::base_placement(&r.q);
                        target_bearing(&base.rotation, &base.translation, &self.target.translation)
                    },
                    wheel_load_share: wheel_load_share(r.wheel_normal_force_n.iter().map(|f| f.z)),
                });
                self.info.terms.add(&terms);
                terms.total
            }
            Task::ArmPose => {
                let e2: f64 = self.arm_q.iter().zip(&self.arm_target).map(|(q, t)| (q - t).powi(2)).sum();
                (-e2 / 0.5).exp()
            }
        };
        let reward = reward * self.settings.reward_scale;
        let terminal = failure.is_some() || !reward.is_finite();
        let reward = if !reward.is_finite() {
            0.0
        } else if self.settings.only_positive_rewards {
            reward.max(0.0)
        } else {
            reward
        };
        let reward = if failure.is_some() { reward + self.settings.termination_penalty } else { reward };
        self.info.ret += reward;
        self.info.length = self.steps;
        let timeout = !terminal && self.steps >= self.episode_steps;
        let mut out = StepOutcome { reward, terminal, timeout, episode: None };
        if terminal || timeout {
            let mut info = std::mem::take(&mut self.info);
            info.failed = terminal;
            info.failure = failure;
            info.success = !terminal
                && match self.settings.task {
                    Task::Reach => d_p < self.settings.success_position_m && d_theta < self.settings.success_angle_rad,
                    Task::ArmPose => self.arm_q.iter().zip(&self.arm_target).all(|(q, t)| (q - t).abs() < 0.05),
                };
            // Curriculum: up after a success, down after a failure.
            let top = self.settings.curriculum.levels - 1;
            if info.success {
                self.level = (self.level + 1).min(top);
            } else if info.failed {
                self.level = self.level.saturating_sub(1);
            }
            out.episode = Some(info);
            self.reset()?;
        } else {
            self.observe();
        }
        Ok(out)
    }
}

/// `(||p* - p||, geodesic angle of R* R')`.
fn pose_error(target: &SE3, ee: &SE3) -> (f64, f64) {
    ((target.translation - ee.translation).norm(), log3(&(target.rotation * ee.rotation.transpose())).norm())
}

/// The EE twist (linear, angular) in the base frame from `(q, v)`.
fn ee_twist_base(robot: &Robot, data: &mut Data, q: &DVector<f64>, v: &DVector<f64>) -> [f64; 6] {
    if wqm_models::forward_kinematics_velocity(&robot.model, data, q, v).is_err() {
        return [0.0; 6];
    }
    update_frame_placements(&robot.model, data);
    let frame = &robot.model.frames()[robot.ids.ee_frame];
    let body = frame.body;
    // Body velocity of the EE body in its own frame, moved to the EE frame's origin, then
    // rotated into the base frame.
    let vb = data.v[body];
    let placement = frame.placement;
    let w = vb.angular;
    let lin = vb.linear + w.cross(&placement.translation);
    let world_r: Matrix3<f64> = data.o_m_i[body].rotation;
    let base_r = data.o_m_f[robot.ids.base_frame].rotation;
    let to_base = base_r.transpose() * world_r;
    let (l, a) = (to_base * lin, to_base * w);
    [l.x, l.y, l.z, a.x, a.y, a.z]
}

/// Many environments stepped in parallel; buffers are environment-major (`env * dim + k`).
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<Env>,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Actions per environment.
    pub act_dim: usize,
}

impl VecEnv {
    /// `n` environments; environment `i` is seeded from `(seed, i)` on its own ChaCha8 stream.
    pub fn new(robot: &Robot, contract: &Contract, settings: &EnvSettings, n: usize, seed: u64) -> Result<Self, String> {
        let envs = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut r = ChaCha8Rng::seed_from_u64(seed);
                r.set_stream(i as u64);
                Env::new(robot, contract.clone(), settings.clone(), r.random())
            })
            .collect::<Result<Vec<_>, _>>()?;
        let obs_dim = contract.obs_dim;
        let act_dim = contract.joint_map.len();
        Ok(Self { envs, obs_dim, act_dim })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The environments, mutable (for stepping them one by one).
    pub fn envs_mut(&mut self) -> &mut [Env] {
        &mut self.envs
    }

    /// The environments.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// All observations into `obs` (`len * obs_dim`) and privileged states into `privileged`
    /// (`len * PRIVILEGED_DIM`).
    pub fn observations(&self, obs: &mut [f32], privileged: &mut [f32]) {
        for (i, e) in self.envs.iter().enumerate() {
            obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(e.observation());
            privileged[i * PRIVILEGED_DIM..(i + 1) * PRIVILEGED_DIM].copy_from_slice(e.privileged());
        }
    }

    /// Starts a new episode in every environment.
    pub fn reset_all(&mut self) -> Result<(), String> {
        self.envs.par_iter_mut().map(|e| e.reset()).collect()
    }

    /// Steps every environment with its action (`len * act_dim`), in parallel.
    pub fn step(&mut self, actions: &[f32]) -> Result<Vec<StepOutcome>, String> {
        let a = self.act_dim;
        self.envs.par_iter_mut().enumerate().map(|(i, e)| e.step(&actions[i * a..(i + 1) * a])).collect()
    }
}

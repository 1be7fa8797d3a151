//! The PPO training loop: rollouts over the vectorised environments, GAE with time-out
//! bootstrapping, normalised observations, the update, a CSV log per iteration, checkpoints,
//! resume and the ONNX export.
//!
//! A run is a pure function of its settings: environment `i` draws from `(seed, i)`, each
//! iteration's action noise and minibatch order from `(seed, 1_000_000 + iteration)`, the
//! networks' initial weights from `(seed, 999_999)`.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use wqm_models::Robot;
use wqm_policy::Contract;

use crate::env::{EnvSettings, EpisodeInfo, VecEnv, PRIVILEGED_DIM};
use crate::learner::{ActorCritic, Dims, Learner, Mlp, NetworkSettings, Rollout, UpdateStats};
use crate::onnx::{export_mlp, Layer, MlpExport};
use crate::residual::{add_hold, HoldMap};
use crate::ppo::{bootstrap_timeouts, gae, normalize_advantages, Normalizer, PpoSettings};

/// Everything a training run depends on (TOML, unknown keys refused).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSettings {
    /// Base seed (default 0).
    pub seed: u64,
    /// Parallel environments (default 64).
    pub envs: usize,
    /// Physics steps of 2 ms per policy step in the deploy contract (default 10: the seed's
    /// 50 Hz); the environments hold each action this long.
    pub decimation: usize,
    /// Factor on the robot's PD stiffness Kp of the legs and arm in the deploy contract
    /// (default 1).
    pub kp_scale: f64,
    /// Factor on the robot's PD damping Kd of the legs and arm (default 1; with targets held
    /// over several 2 ms physics steps the robot's damping on the light wrist links is past
    /// the explicit torque integration's stability limit, see `models/policies/README.md`).
    pub kd_scale: f64,
    /// Factor on the robot's PD damping Kd of the legs alone, in place of `kd_scale` there
    /// (default unset: `kd_scale` for legs and arm). The stability limit of `kd_scale` is the
    /// wrist's; the legs' links are heavy enough for the robot's damping and more, and at a
    /// tenth of it a leg is near undamped (`models/policies/README.md`).
    pub leg_kd_scale: Option<f64>,
    /// Observation terms appended to the seed's (default none; `["base_lin_vel"]` gives the
    /// policy the estimated base velocity the WBC uses).
    pub observation_extra: Vec<wqm_policy::ObsKind>,
    /// Observation terms taken out of the seed's (default none). `["last_action"]` keeps the
    /// policy's own previous action out of its input: under imitation the previous action is
    /// a near copy of the label (the expert's torques change little in 20 ms), which a
    /// regression can learn instead of the state's consequences (the "copycat" shortcut of
    /// behaviour cloning from histories, Wen et al. 2020; de Haan et al. 2019's causal
    /// confusion). On the bundled recipe it left the training loss where it was
    /// (`models/policies/README.md`).
    pub observation_remove: Vec<wqm_policy::ObsKind>,
    /// The deploy contract's command horizon, m (default none; `DeployConfig::command_horizon_m`):
    /// targets farther than this horizontally from the trunk are observed at this distance on
    /// the bearing to them, in training as in deployment.
    pub command_horizon_m: Option<f64>,
    /// Policy steps per environment per iteration (default 24, rsl_rl's `num_steps_per_env`).
    pub steps_per_env: usize,
    /// Iterations (default 500).
    pub iterations: usize,
    /// Write a checkpoint every this many iterations (default 50; the last one always).
    pub checkpoint_every: usize,
    /// Entropy coefficient at the last iteration; it decays linearly from
    /// `ppo.entropy_coef` (default 0.001; the seed decays it over training).
    pub entropy_coef_final: f64,
    /// With a latent (`network.latent_dim > 0`): the iteration from which the actor takes the
    /// estimator's z_hat instead of the privilege encoder's z (the seed's student phase,
    /// fine-tuned with PPO). Default: three quarters of `iterations`.
    pub student_from: Option<usize>,
    /// PPO iterations at the start in which only the critic learns (default 0). After an
    /// imitation warm start the critic knows nothing, so its advantages are noise that would
    /// walk the cloned actor away; a few iterations of value learning first keep the actor.
    pub critic_warmup: usize,
    /// Adam's learning rate during the critic warm-up (default 1e-3, rsl_rl's PPO rate).
    pub critic_warmup_lr: f64,
    /// Keep the actor's observation normaliser as it is through PPO (default false: its
    /// running statistics follow the rollouts, rsl_rl's rule). It is always kept during the
    /// critic warm-up, where the actor is frozen. After an imitation warm start the cloned
    /// actor was fitted on the statistics it starts with; moving them changes its actions
    /// without an update.
    pub freeze_obs_normalizer: bool,
    /// The action std a run resumed from a checkpoint that has done PPO iterations starts
    /// with, on every action (default none: the checkpoint's own std is kept). A checkpoint of
    /// an imitation phase, which has done no PPO, takes `imitation.std_after` instead. Used to
    /// follow a phase that explored at a larger std with one at a smaller std.
    pub resume_std: Option<f64>,
    /// The environments.
    pub env: EnvSettings,
    /// PPO.
    pub ppo: PpoSettings,
    /// Network sizes.
    pub network: NetworkSettings,
    /// Warm start by imitation of a whole-body QP controller before PPO (off by default).
    pub imitation: crate::imitate::ImitationSettings,
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            envs: 64,
            decimation: 10,
            kp_scale: 1.0,
            kd_scale: 1.0,
            leg_kd_scale: None,
            observation_extra: Vec::new(),
            observation_remove: Vec::new(),
            command_horizon_m: None,
            steps_per_env: 24,
            iterations: 500,
            checkpoint_every: 50,
            entropy_coef_final: 0.001,
            student_from: None,
            critic_warmup: 0,
            critic_warmup_lr: 1e-3,
            freeze_obs_normalizer: false,
            resume_std: None,
            env: EnvSettings::default(),
            ppo: PpoSettings::default(),
            network: NetworkSettings::default(),
            imitation: crate::imitate::ImitationSettings::default(),
        }
    }
}

/// The deploy contract of a plain trained actor: the seed's observation (81 terms plus the
/// command), no history, the robot's PD gains.
pub fn actor_contract(robot: &Robot) -> Result<Contract> {
    let mut c = Contract::seed_default(robot).map_err(|e| anyhow::anyhow!("{e}"))?.config;
    c.history_length = 0;
    c.history_terms = None;
    c.tensors.history = None;
    Contract::resolve(c, robot).map_err(|e| anyhow::anyhow!("{e}"))
}

/// The deploy contract of a student: the seed's, with its 10 frames of history for the
/// estimator (`history` -> `z`, a second ONNX file) and the actor taking `obs` and `z`.
pub fn student_contract(robot: &Robot) -> Result<Contract> {
    Contract::seed_default(robot).map_err(|e| anyhow::anyhow!("{e}"))
}

/// Name of the latent tensor between the estimator and the actor.
pub const LATENT_TENSOR: &str = "z";

/// One row of the training log.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LogRow {
    /// Iteration (1-based).
    pub iteration: usize,
    /// Environment (policy) steps so far.
    pub env_steps: u64,
    /// Mean reward per policy step of this iteration's rollout.
    #[serde(with = "nan_as_null")]
    pub mean_reward: f64,
    /// Mean return of the episodes that ended in this iteration (NaN when none).
    #[serde(with = "nan_as_null")]
    pub episode_return: f64,
    /// Mean length of those episodes, policy steps.
    #[serde(with = "nan_as_null")]
    pub episode_length: f64,
    /// Fraction of those episodes that ended at the target (reach: 5 cm, 0.1 rad).
    #[serde(with = "nan_as_null")]
    pub success_rate: f64,
    /// Fraction of those episodes that ended by a failure condition.
    #[serde(with = "nan_as_null")]
    pub failure_rate: f64,
    /// Per policy step over those episodes: `(1 - D) r_mani`.
    #[serde(with = "nan_as_null")]
    pub rfm_mani: f64,
    /// `D r_loco`.
    #[serde(with = "nan_as_null")]
    pub rfm_loco: f64,
    /// `r_basic`.
    #[serde(with = "nan_as_null")]
    pub rfm_basic: f64,
    /// `r_ep`.
    #[serde(with = "nan_as_null")]
    pub rfm_r_ep: f64,
    /// `r_eo`.
    #[serde(with = "nan_as_null")]
    pub rfm_r_eo: f64,
    /// `r_cb`.
    #[serde(with = "nan_as_null")]
    pub rfm_r_cb: f64,
    /// Episodes that ended.
    pub episodes: usize,
    /// Mean surrogate loss.
    #[serde(with = "nan_as_null")]
    pub surrogate_loss: f64,
    /// Mean value loss.
    #[serde(with = "nan_as_null")]
    pub value_loss: f64,
    /// Mean entropy.
    #[serde(with = "nan_as_null")]
    pub entropy: f64,
    /// Mean approximate KL.
    #[serde(with = "nan_as_null")]
    pub kl: f64,
    /// Learning rate after the update.
    #[serde(with = "nan_as_null")]
    pub learning_rate: f64,
    /// Mean action standard deviation.
    #[serde(with = "nan_as_null")]
    pub action_std: f64,
    /// Mean terrain curriculum level.
    #[serde(with = "nan_as_null")]
    pub terrain_level: f64,
    /// Mean estimator loss `||z_hat - sg[z]||^2` (0 without a latent).
    #[serde(with = "nan_as_null")]
    pub estimator_loss: f64,
    /// 1 in the student phase.
    pub student: u8,
    /// Wall time of the rollout, s.
    #[serde(with = "nan_as_null")]
    pub rollout_s: f64,
    /// Wall time of the update, s.
    #[serde(with = "nan_as_null")]
    pub update_s: f64,
    /// Environment steps per second of wall time in this iteration.
    #[serde(with = "nan_as_null")]
    pub env_steps_per_s: f64,
}

/// JSON has no NaN: non-finite values are written as `null` and read back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_some(x)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// The log's columns, in order.
pub const LOG_COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "mean_reward",
    "episode_return",
    "episode_length",
    "success_rate",
    "failure_rate",
    "rfm_mani",
    "rfm_loco",
    "rfm_basic",
    "rfm_r_ep",
    "rfm_r_eo",
    "rfm_r_cb",
    "episodes",
    "surrogate_loss",
    "value_loss",
    "entropy",
    "kl",
    "learning_rate",
    "action_std",
    "terrain_level",
    "estimator_loss",
    "student",
    "rollout_s",
    "update_s",
    "env_steps_per_s",
];

impl LogRow {
    /// The row as CSV (no newline), columns as [`LOG_COLUMNS`].
    pub fn to_csv(&self, timing: bool) -> String {
        let t = |x: f64| if timing { format!("{x:.4}") } else { "0".to_string() };
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.iteration,
            self.env_steps,
            self.mean_reward,
            self.episode_return,
            self.episode_length,
            self.success_rate,
            self.failure_rate,
            self.rfm_mani,
            self.rfm_loco,
            self.rfm_basic,
            self.rfm_r_ep,
            self.rfm_r_eo,
            self.rfm_r_cb,
            self.episodes,
            self.surrogate_loss,
            self.value_loss,
            self.entropy,
            self.kl,
            self.learning_rate,
            self.action_std,
            self.terrain_level,
            self.estimator_loss,
            self.student,
            t(self.rollout_s),
            t(self.update_s),
            t(self.env_steps_per_s)
        )
    }
}

/// What a checkpoint holds: enough to export, evaluate or continue.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The run's settings.
    pub settings: TrainSettings,
    /// Iterations done.
    pub iteration: usize,
    /// Environment steps done.
    pub env_steps: u64,
    /// Actor layers.
    pub actor: Vec<Layer>,
    /// Critic layers.
    pub critic: Vec<Layer>,
    /// Log standard deviation per action.
    pub log_std: Vec<f32>,
    /// Privilege encoder layers (with a latent).
    pub encoder: Option<Vec<Layer>>,
    /// Estimator layers (with a latent).
    pub estimator: Option<Vec<Layer>>,
    /// History normaliser (with a latent).
    pub history_normalizer: Option<Normalizer>,
    /// Observation normaliser.
    pub obs_normalizer: Normalizer,
    /// Critic-input normaliser.
    pub critic_normalizer: Normalizer,
    /// Learning rate.
    pub learning_rate: f64,
    /// The log so far.
    pub log: Vec<LogRow>,
}

/// Normalised network inputs of all environments.
struct Inputs {
    obs: Vec<f32>,
    critic: Vec<f32>,
    privileged: Vec<f32>,
    history: Vec<f32>,
    /// The residual head's hold actions (empty without one).
    hold: Vec<f32>,
}

/// The files of an exported policy.
#[derive(Clone, Debug)]
pub struct Export {
    /// The actor (`obs`, and `z` for a student, -> `actions`).
    pub actor: Vec<u8>,
    /// The student's estimator (`history` -> `z`), with a latent.
    pub estimator: Option<Vec<u8>>,
    /// The deploy TOML.
    pub deploy: String,
}

/// A training run in progress.
pub struct Trainer {
    /// Settings.
    pub settings: TrainSettings,
    contract: Contract,
    envs: VecEnv,
    /// The residual head's hold map (`network.residual`).
    hold: Option<HoldMap>,
    /// Networks and optimiser.
    pub learner: Learner,
    /// Observation normaliser (exported into the actor graph).
    pub obs_normalizer: Normalizer,
    /// Normaliser of the critic's input (observation and privileged state).
    pub critic_normalizer: Normalizer,
    /// Normaliser of the history (exported into the estimator graph; with a latent).
    pub history_normalizer: Normalizer,
    /// Iterations done.
    pub iteration: usize,
    /// Environment steps done.
    pub env_steps: u64,
    /// The log.
    pub log: Vec<LogRow>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("iteration", &self.iteration).field("envs", &self.envs.len()).finish()
    }
}

/// Standard normal draws (Box-Muller) from `rng`.
pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

pub(crate) fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

impl Trainer {
    /// A fresh run.
    pub fn new(robot: &Robot, settings: TrainSettings) -> Result<Self> {
        if settings.envs == 0 || settings.steps_per_env == 0 {
            bail!("envs and steps_per_env must be at least 1 (got {} and {})", settings.envs, settings.steps_per_env);
        }
        settings.imitation.validate().map_err(anyhow::Error::msg)?;
        let latent = settings.network.latent_dim;
        if settings.decimation == 0 {
            bail!("decimation must be at least 1 physics step per policy step (got 0)");
        }
        let mut contract = if latent > 0 { student_contract(robot)? } else { actor_contract(robot)? };
        for (name, x) in [("kp_scale", settings.kp_scale), ("kd_scale", settings.kd_scale)] {
            if !(x > 0.0 && x.is_finite()) {
                bail!("{name} = {x}: expected a positive factor on the robot's PD gains");
            }
        }
        if let Some(x) = settings.leg_kd_scale.filter(|x| !(*x > 0.0 && x.is_finite())) {
            bail!("leg_kd_scale = {x}: expected a positive factor on the robot's leg damping");
        }
        if let Some(s) = settings.resume_std.filter(|s| !(*s > 0.0 && s.is_finite())) {
            bail!("resume_std = {s}: expected a positive action standard deviation");
        }
        if !(settings.critic_warmup_lr > 0.0 && settings.critic_warmup_lr.is_finite()) {
            bail!("critic_warmup_lr = {}: expected a positive learning rate", settings.critic_warmup_lr);
        }
        let p = &settings.ppo;
        if !(p.min_learning_rate > 0.0 && p.min_learning_rate <= p.learning_rate && p.learning_rate.is_finite()) {
            bail!("ppo.min_learning_rate = {}: expected a positive floor at most ppo.learning_rate ({})", p.min_learning_rate, p.learning_rate);
        }
        if contract.config.decimation != settings.decimation || settings.kp_scale != 1.0 || settings.kd_scale != 1.0 || settings.leg_kd_scale.is_some() || !settings.observation_extra.is_empty()
            || !settings.observation_remove.is_empty()
            || settings.command_horizon_m.is_some()
        {
            let mut c = contract.config.clone();
            for &name in &settings.observation_remove {
                let before = c.observation.len();
                c.observation.retain(|t| t.name != name);
                if c.observation.len() == before {
                    bail!("observation_remove: {name:?} is not in the observation (expected one of its terms)");
                }
                if settings.observation_extra.contains(&name) {
                    bail!("observation_remove: {name:?} is also in observation_extra");
                }
            }
            for &name in &settings.observation_extra {
                if c.observation.iter().any(|t| t.name == name) {
                    bail!("observation_extra: {name:?} is already in the observation");
                }
                c.observation.push(wqm_policy::ObsTerm { name, dim: None, scale: 1.0, clip: f64::INFINITY });
            }
            c.decimation = settings.decimation;
            c.command_horizon_m = settings.command_horizon_m;
            // Legs and arm only: the wheels' damper is their velocity servo.
            for k in (0..c.kp.len()).filter(|&k| !contract.is_wheel[k]) {
                let leg = robot.ids.leg.contains(&contract.joint_map[k]);
                c.kp[k] *= settings.kp_scale;
                c.kd[k] *= settings.leg_kd_scale.filter(|_| leg).unwrap_or(settings.kd_scale);
            }
            contract = Contract::resolve(c, robot).map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let hold = if settings.network.residual { Some(HoldMap::new(&contract).map_err(anyhow::Error::msg)?) } else { None };
        let envs = VecEnv::new(robot, &contract, &settings.env, settings.envs, settings.seed).map_err(anyhow::Error::msg).context("environment settings")?;
        let (od, ad) = (envs.obs_dim, envs.act_dim);
        let hd = contract.config.history_length * contract.history_frame_dim;
        let dims = Dims { obs: od, critic: od + PRIVILEGED_DIM, act: ad, privileged: PRIVILEGED_DIM, history: hd, latent };
        let model = ActorCritic::new(&settings.network, dims, &mut stream(settings.seed, 999_999), &Default::default());
        let learner = Learner::new(model, settings.ppo.clone(), dims);
        Ok(Self {
            obs_normalizer: Normalizer::new(od),
            critic_normalizer: Normalizer::new(dims.critic),
            history_normalizer: Normalizer::new(hd),
            iteration: 0,
            env_steps: 0,
            log: Vec::new(),
            contract,
            envs,
            hold,
            learner,
            settings,
        })
    }

    /// Continues from a checkpoint: networks, normalisers, learning rate, iteration count and
    /// log are restored; the environments start new episodes and Adam's moments start from
    /// zero, so a resumed run is not bit-identical to an uninterrupted one.
    pub fn resume(robot: &Robot, checkpoint: Checkpoint, iterations: Option<usize>) -> Result<Self> {
        let mut settings = checkpoint.settings.clone();
        if let Some(n) = iterations {
            settings.iterations = n;
        }
        let mut t = Self::new(robot, settings)?;
        let d = Default::default();
        t.learner.model.actor = Mlp::import(&checkpoint.actor, &d);
        t.learner.model.critic = Mlp::import(&checkpoint.critic, &d);
        t.learner.model.log_std = burn::module::Param::from_tensor(burn::tensor::Tensor::from_data(
            burn::tensor::TensorData::new(checkpoint.log_std.clone(), [checkpoint.log_std.len()]),
            &d,
        ));
        if let (Some(e), Some(s)) = (&checkpoint.encoder, &checkpoint.estimator) {
            t.learner.model.encoder = Some(Mlp::import(e, &d));
            t.learner.model.estimator = Some(Mlp::import(s, &d));
        }
        if let Some(h) = checkpoint.history_normalizer {
            t.history_normalizer = h;
        }
        // A checkpoint that has done no PPO yet (the end of an imitation phase) starts PPO from
        // the settings it is resumed with: their learning rate and their `std_after`.
        if checkpoint.iteration == 0 {
            t.learner.lr.lr = t.settings.ppo.learning_rate;
            if t.settings.imitation.rounds > 0 {
                t.learner.set_std(t.settings.imitation.std_after);
            }
        } else {
            t.learner.lr.lr = checkpoint.learning_rate;
            if let Some(std) = t.settings.resume_std {
                t.learner.set_std(std);
            }
        }
        t.obs_normalizer = checkpoint.obs_normalizer;
        t.critic_normalizer = checkpoint.critic_normalizer;
        t.iteration = checkpoint.iteration;
        t.env_steps = checkpoint.env_steps;
        t.log = checkpoint.log;
        Ok(t)
    }

    /// The actor's contract.
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// The environments.
    pub fn envs(&self) -> &VecEnv {
        &self.envs
    }

    /// The environments, mutable.
    pub fn envs_mut(&mut self) -> &mut VecEnv {
        &mut self.envs
    }

    /// The residual head's hold actions of `n` raw observations (empty without a residual
    /// head): what [`Trainer::act_mean`] adds to the network's output.
    pub fn hold_actions(&self, raw: &[f32], n: usize) -> Vec<f32> {
        self.hold.as_ref().map_or_else(Vec::new, |h| h.apply(raw, n))
    }

    /// Raw observations (`k * obs_dim`) through the observation normaliser, its statistics
    /// first updated with them when `update`.
    pub fn normalize_obs(&mut self, raw: &[f32], update: bool) -> Vec<f32> {
        let od = self.learner.dims.obs;
        let mut x: Vec<f64> = raw.iter().map(|&v| v as f64).collect();
        if update {
            self.obs_normalizer.update(&x);
        }
        for c in x.chunks_mut(od) {
            self.obs_normalizer.normalize(c);
        }
        x.iter().map(|&v| v as f32).collect()
    }

    /// Normalised inputs of the current states: observation, critic input, privileged state and
    /// history (the last two empty without a latent).
    fn inputs(&mut self, update: bool) -> Inputs {
        let n = self.envs.len();
        let Dims { obs: od, critic: cd, history: hd, latent, .. } = self.learner.dims;
        let mut raw = vec![0.0f32; n * od];
        let mut privileged = vec![0.0f32; n * PRIVILEGED_DIM];
        self.envs.observations(&mut raw, &mut privileged);
        let hold = self.hold_actions(&raw, n);
        let mut history = Vec::new();
        if latent > 0 {
            let mut h64: Vec<f64> = self.envs.envs().iter().flat_map(|e| e.io().history().iter().map(|&x| x as f64)).collect();
            if update {
                self.history_normalizer.update(&h64);
            }
            for x in h64.chunks_mut(hd) {
                self.history_normalizer.normalize(x);
            }
            history = h64.iter().map(|&x| x as f32).collect();
        }
        let mut obs64: Vec<f64> = raw.iter().map(|&x| x as f64).collect();
        let mut critic64 = Vec::with_capacity(n * cd);
        for i in 0..n {
            critic64.extend_from_slice(&obs64[i * od..(i + 1) * od]);
            critic64.extend(privileged[i * PRIVILEGED_DIM..(i + 1) * PRIVILEGED_DIM].iter().map(|&x| x as f64));
        }
        if update {
            if !(self.settings.freeze_obs_normalizer || self.iteration < self.settings.critic_warmup) {
                self.obs_normalizer.update(&obs64);
            }
            self.critic_normalizer.update(&critic64);
        }
        for x in obs64.chunks_mut(od) {
            self.obs_normalizer.normalize(x);
        }
        for x in critic64.chunks_mut(cd) {
            self.critic_normalizer.normalize(x);
        }
        let critic: Vec<f32> = critic64.iter().map(|&x| x as f32).collect();
        let privileged = if latent > 0 { (0..n).flat_map(|i| critic[i * cd + od..(i + 1) * cd].iter().copied()).collect() } else { Vec::new() };
        Inputs { obs: obs64.iter().map(|&x| x as f32).collect(), critic, privileged, history, hold }
    }

    /// One iteration: rollout, advantages, update; returns its log row.
    pub fn iterate(&mut self) -> Result<LogRow> {
        let s = &self.settings;
        let (n, steps) = (self.envs.len(), s.steps_per_env);
        let ad = self.learner.dims.act;
        let mut rng = stream(s.seed, 1_000_000 + self.iteration as u64);
        let student_from = s.student_from.unwrap_or(s.iterations * 3 / 4);
        self.learner.student = self.learner.dims.latent > 0 && self.iteration >= student_from;
        self.learner.actor_frozen = self.iteration < s.critic_warmup;
        self.learner.critic_warmup_lr = s.critic_warmup_lr;
        // Entropy coefficient: linear from the initial value to the final one.
        let frac = if s.iterations > 1 { (self.iteration as f64 / (s.iterations - 1) as f64).min(1.0) } else { 1.0 };
        self.learner.ppo.entropy_coef = s.ppo.entropy_coef + frac * (s.entropy_coef_final - s.ppo.entropy_coef);
        let gamma = s.ppo.gamma;
        let lambda = s.ppo.lambda;
        let t0 = Instant::now();
        let mut ro = Rollout::default();
        let mut rewards = Vec::with_capacity(n * steps);
        let mut dones = Vec::with_capacity(n * steps);
        let mut timeouts = Vec::with_capacity(n * steps);
        let mut episodes: Vec<EpisodeInfo> = Vec::new();
        for _ in 0..steps {
            let Inputs { obs, critic: cobs, privileged, history, hold } = self.inputs(true);
            let (mut mu, values, std) = self.learner.act(&obs, &cobs, &privileged, &history, n);
            add_hold(&mut mu, &hold);
            let mut actions = vec![0.0f32; n * ad];
            for (i, a) in actions.iter_mut().enumerate() {
                *a = mu[i] + std[i % ad] * normal(&mut rng) as f32;
            }
            let log_std_sum: f32 = std.iter().map(|s| s.ln()).sum();
            for i in 0..n {
                let z2: f32 = (0..ad).map(|k| ((actions[i * ad + k] - mu[i * ad + k]) / std[k]).powi(2)).sum();
                ro.log_probs.push(-0.5 * z2 - log_std_sum - 0.5 * ad as f32 * 1.837_877_1);
            }
            let outcomes = self.envs.step(&actions).map_err(anyhow::Error::msg)?;
            for o in outcomes {
                rewards.push(o.reward);
                dones.push(o.terminal || o.timeout);
                timeouts.push(o.timeout);
                if let Some(e) = o.episode {
                    episodes.push(e);
                }
            }
            ro.obs.extend_from_slice(&obs);
            ro.critic_obs.extend_from_slice(&cobs);
            ro.privileged.extend_from_slice(&privileged);
            ro.history.extend_from_slice(&history);
            ro.actions.extend_from_slice(&actions);
            ro.hold.extend_from_slice(&hold);
            ro.mu.extend_from_slice(&mu);
            ro.values.extend_from_slice(&values);
            ro.std = std;
        }
        let last = self.inputs(false);
        let last_values: Vec<f64> = self.learner.values(&last.critic, n).iter().map(|&v| v as f64).collect();
        let values64: Vec<f64> = ro.values.iter().map(|&v| v as f64).collect();
        let mean_reward = rewards.iter().sum::<f64>() / rewards.len().max(1) as f64;
        bootstrap_timeouts(&mut rewards, &values64, &timeouts, gamma);
        let (mut adv, returns) = gae(&rewards, &values64, &dones, &last_values, gamma, lambda);
        normalize_advantages(&mut adv);
        ro.advantages = adv.iter().map(|&a| a as f32).collect();
        ro.returns = returns.iter().map(|&r| r as f32).collect();
        let rollout_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let stats: UpdateStats = self.learner.update(&ro, &mut rng);
        let update_s = t1.elapsed().as_secs_f64();
        self.iteration += 1;
        self.env_steps += (n * steps) as u64;
        let ne = episodes.len();
        let mean = |f: &dyn Fn(&EpisodeInfo) -> f64| if ne == 0 { f64::NAN } else { episodes.iter().map(f).sum::<f64>() / ne as f64 };
        let per_step = |f: &dyn Fn(&EpisodeInfo) -> f64| {
            let len: usize = episodes.iter().map(|e| e.length).sum();
            if len == 0 {
                f64::NAN
            } else {
                episodes.iter().map(f).sum::<f64>() / len as f64
            }
        };
        let row = LogRow {
            iteration: self.iteration,
            env_steps: self.env_steps,
            mean_reward,
            episode_return: mean(&|e| e.ret),
            episode_length: mean(&|e| e.length as f64),
            success_rate: mean(&|e| f64::from(u8::from(e.success))),
            failure_rate: mean(&|e| f64::from(u8::from(e.failed))),
            rfm_mani: per_step(&|e| e.terms.mani),
            rfm_loco: per_step(&|e| e.terms.loco),
            rfm_basic: per_step(&|e| e.terms.basic),
            rfm_r_ep: per_step(&|e| e.terms.r_ep),
            rfm_r_eo: per_step(&|e| e.terms.r_eo),
            rfm_r_cb: per_step(&|e| e.terms.r_cb),
            episodes: ne,
            surrogate_loss: stats.surrogate,
            value_loss: stats.value,
            entropy: stats.entropy,
            kl: stats.kl,
            learning_rate: stats.lr,
            action_std: stats.std,
            terrain_level: self.envs.envs().iter().map(|e| e.level() as f64).sum::<f64>() / n as f64,
            estimator_loss: stats.estimator,
            student: u8::from(self.learner.student),
            rollout_s,
            update_s,
            env_steps_per_s: (n * steps) as f64 / (rollout_s + update_s).max(1e-9),
        };
        self.log.push(row.clone());
        Ok(row)
    }

    /// Runs the deterministic policy (the action mean) for one episode in every environment,
    /// from fresh episodes, and returns `(mean return, success rate)`; the environments then
    /// start new episodes. Observation statistics are not updated.
    pub fn evaluate(&mut self) -> Result<(f64, f64)> {
        self.envs.reset_all().map_err(anyhow::Error::msg)?;
        let n = self.envs.len();
        let mut done: Vec<Option<EpisodeInfo>> = vec![None; n];
        while done.iter().any(|d| d.is_none()) {
            let x = self.inputs(false);
            let mut mu = self.learner.actor_mean(&x.obs, &x.privileged, &x.history, n);
            add_hold(&mut mu, &x.hold);
            let outcomes = self.envs.step(&mu).map_err(anyhow::Error::msg)?;
            for (d, o) in done.iter_mut().zip(outcomes) {
                if d.is_none() {
                    *d = o.episode;
                }
            }
        }
        let episodes: Vec<EpisodeInfo> = done.into_iter().flatten().collect();
        let ret = episodes.iter().map(|e| e.ret).sum::<f64>() / n as f64;
        let success = episodes.iter().filter(|e| e.success).count() as f64 / n as f64;
        self.envs.reset_all().map_err(anyhow::Error::msg)?;
        Ok((ret, success))
    }

    /// The deterministic action (the mean) of the deployed policy for environment `i`'s
    /// current observation and history, normalised as in training (a student's actor takes the
    /// estimator's z_hat, whatever the phase).
    pub fn act_mean(&mut self, i: usize) -> Vec<f32> {
        let x = self.inputs(false);
        let Dims { obs: od, history: hd, latent, .. } = self.learner.dims;
        let student = std::mem::replace(&mut self.learner.student, latent > 0);
        let h = if latent > 0 { &x.history[i * hd..(i + 1) * hd] } else { &[][..] };
        let mut mu = self.learner.actor_mean(&x.obs[i * od..(i + 1) * od], &[0.0; PRIVILEGED_DIM], h, 1);
        self.learner.student = student;
        let ad = self.learner.dims.act;
        if !x.hold.is_empty() {
            add_hold(&mut mu, &x.hold[i * ad..(i + 1) * ad]);
        }
        mu
    }

    /// The state to save.
    pub fn checkpoint(&self) -> Checkpoint {
        let m = &self.learner.model;
        Checkpoint {
            settings: self.settings.clone(),
            iteration: self.iteration,
            env_steps: self.env_steps,
            actor: m.actor.export(),
            critic: m.critic.export(),
            log_std: m.log_std.val().into_data().to_vec::<f32>().unwrap_or_default(),
            encoder: m.encoder.as_ref().map(|e| e.export()),
            estimator: m.estimator.as_ref().map(|e| e.export()),
            history_normalizer: (self.learner.dims.latent > 0).then(|| self.history_normalizer.clone()),
            obs_normalizer: self.obs_normalizer.clone(),
            critic_normalizer: self.critic_normalizer.clone(),
            learning_rate: self.learner.lr.lr,
            log: self.log.clone(),
        }
    }

    /// The policy as ONNX (normalisers inside, deploy TOML in the metadata) and its deploy
    /// TOML.
    pub fn export(&self) -> Result<Export> {
        export_actor(&self.checkpoint(), &self.contract)
    }

    /// The log as CSV (header and rows); `timing` false writes wall times as 0 so that runs can
    /// be compared byte for byte.
    pub fn log_csv(&self, timing: bool) -> String {
        let mut s = LOG_COLUMNS.join(",");
        s.push('\n');
        for r in &self.log {
            let _ = writeln!(s, "{}", r.to_csv(timing));
        }
        s
    }
}

/// The policy of `checkpoint` under `contract`: the actor (and a student's estimator) as ONNX,
/// and the deploy TOML.
pub fn export_actor(checkpoint: &Checkpoint, contract: &Contract) -> Result<Export> {
    let deploy = toml::to_string(&contract.config).context("deploy TOML")?;
    let scales = |n: &Normalizer| -> (Vec<f32>, Vec<f32>) { (n.mean.iter().map(|&m| m as f32).collect(), n.var.iter().map(|&v| (v.sqrt() + n.eps) as f32).collect()) };
    let (mean, scale) = scales(&checkpoint.obs_normalizer);
    let metadata = [("deploy_toml".to_string(), deploy.clone()), ("iteration".to_string(), checkpoint.iteration.to_string())];
    let latent = checkpoint.estimator.as_ref().and_then(|l| l.last()).map(|l| l.1);
    let skip = if checkpoint.settings.network.residual { Some(HoldMap::new(contract).map_err(anyhow::Error::msg)?.dense()) } else { None };
    let actor = export_mlp(&MlpExport {
        input: &contract.config.tensors.obs,
        output: &contract.config.tensors.actions,
        layers: &checkpoint.actor,
        normalizer: Some((&mean, &scale)),
        extra_input: latent.map(|d| (LATENT_TENSOR, d)),
        skip: skip.as_deref(),
        metadata: &metadata,
    })
    .map_err(anyhow::Error::msg)?;
    let estimator = match (&checkpoint.estimator, &checkpoint.history_normalizer) {
        (Some(layers), Some(h)) => {
            let (hm, hs) = scales(h);
            let input = contract.config.tensors.history.as_deref().unwrap_or("history");
            Some(
                export_mlp(&MlpExport { input, output: LATENT_TENSOR, layers, normalizer: Some((&hm, &hs)), extra_input: None, skip: None, metadata: &metadata[1..] })
                    .map_err(anyhow::Error::msg)?,
            )
        }
        _ => None,
    };
    Ok(Export { actor, estimator, deploy })
}

/// Reads a checkpoint file.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a wqm-train checkpoint", path.display()))
}

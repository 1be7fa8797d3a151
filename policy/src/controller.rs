//! A policy as a [`Controller`]: observation assembly at the policy rate, PD at the physics rate.

use nalgebra::{Matrix3, Vector3};
use wqm_models::{
    forward_kinematics, update_frame_placements, ControlStatus, Controller, Data, EeCommand, Measurement, Robot,
};

use crate::contract::{Contract, ObsKind};
use crate::{Network, PolicyError};

/// Policy steps the last targets are held after a fault, before the joints are only damped.
pub const HOLD_POLICY_STEPS: usize = 5;

/// Run-time options of a policy (evaluation turns them off, as legged_gym's play.py does).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolicyOptions {
    /// Uniform observation noise: amplitude per term, in the term's units before scaling
    /// (terms not listed get none). Empty by default.
    pub noise: Vec<(ObsKind, f64)>,
    /// Seed of the noise (ChaCha8).
    pub noise_seed: u64,
    /// Physics steps between a policy step and its targets reaching the PD (default 0).
    pub latency_steps: usize,
}

/// Where each network input comes from.
#[derive(Clone, Copy, Debug)]
enum Feed {
    Obs,
    History,
    Latent,
}

/// A learned whole-body policy behind the common controller interface.
///
/// Torques follow legged_gym: `tau = Kp (a s + q_default - q) - Kd qdot` for non-wheel joints
/// and `tau_w = Kd_w (a_w s_w - qdot_w)` for wheels, clipped to the torque limits. (The seed
/// prints the first formula with `q_default` and `q` swapped; this is the convention its
/// training code and every legged_gym derivative use.)
pub struct PolicyController {
    name: String,
    robot: Robot,
    contract: Contract,
    actor: Network,
    encoder: Option<Network>,
    feeds: Vec<Feed>,
    /// (term, scale, clip) of the observation and of one history frame, resolved once.
    obs_terms: Vec<(ObsKind, f64, f64)>,
    hist_terms: Vec<(ObsKind, f64, f64)>,
    data: Data,
    obs: Vec<f32>,
    frame: Vec<f32>,
    /// History frames, oldest first, flattened.
    history: Vec<f32>,
    last_action: Vec<f64>,
    q_target: Vec<f64>,
    qd_target: Vec<f64>,
    damp_only: bool,
    calls: usize,
    faulted_steps: usize,
    options: PolicyOptions,
    rng: rand_chacha::ChaCha8Rng,
    /// Targets waiting out the latency: (call at which they apply, q targets, qd targets).
    pending: std::collections::VecDeque<(usize, Vec<f64>, Vec<f64>)>,
}

impl std::fmt::Debug for PolicyController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyController")
            .field("name", &self.name)
            .field("obs_dim", &self.contract.obs_dim)
            .field("decimation", &self.contract.config.decimation)
            .finish()
    }
}

impl PolicyController {
    /// A controller from a resolved contract, the actor network and, for two-file students, the
    /// history encoder (history -> latent). Every dimension is checked here.
    pub fn new(name: &str, robot: &Robot, contract: Contract, actor: Network, encoder: Option<Network>) -> Result<Self, PolicyError> {
        let n = robot.model.joints().len();
        let names = &contract.config.tensors;
        let history_dim = contract.config.history_length * contract.history_frame_dim;
        let shape = |tensor: &str, got: usize, expected: usize, what: &str| {
            if got == expected {
                Ok(())
            } else {
                Err(PolicyError::Shape {
                    tensor: tensor.to_string(),
                    message: format!("has {got} features, the contract's {what} has {expected}"),
                })
            }
        };
        let mut feeds = Vec::new();
        let latent_dim = match &encoder {
            Some(enc) => {
                if enc.inputs.len() != 1 || enc.outputs.is_empty() {
                    return Err(PolicyError::Contract("the encoder must take one input (history) and give the latent".into()));
                }
                shape(&enc.inputs[0].name, enc.inputs[0].features, history_dim, "history (history_length x frame)")?;
                Some((enc.outputs[0].name.clone(), enc.outputs[0].features))
            }
            None => None,
        };
        for input in &actor.inputs {
            if input.name == names.obs {
                shape(&input.name, input.features, contract.obs_dim, "observation")?;
                feeds.push(Feed::Obs);
            } else if names.history.as_deref() == Some(input.name.as_str()) && encoder.is_none() {
                shape(&input.name, input.features, history_dim, "history (history_length x frame)")?;
                feeds.push(Feed::History);
            } else if let Some((latent, dim)) = latent_dim.as_ref().filter(|(l, _)| *l == input.name) {
                shape(latent, input.features, *dim, "encoder output")?;
                feeds.push(Feed::Latent);
            } else {
                return Err(PolicyError::Contract(format!(
                    "the actor input '{}' is none of the contract's tensors (obs '{}', history {:?}{})",
                    input.name,
                    names.obs,
                    names.history,
                    latent_dim.as_ref().map_or(String::new(), |(l, _)| format!(", latent '{l}'"))
                )));
            }
        }
        let out = actor.outputs.iter().find(|o| o.name == names.actions).ok_or_else(|| PolicyError::UnknownTensor {
            name: names.actions.clone(),
            valid: actor.outputs.iter().map(|o| o.name.clone()).collect(),
        })?;
        shape(&out.name, out.features, n, "actions (one per joint)")?;
        let cfg = &contract.config;
        let obs_terms = cfg.observation.iter().map(|t| (t.name, t.scale, t.clip)).collect();
        let hist_terms = contract
            .history_terms
            .iter()
            .map(|k| cfg.observation.iter().find(|t| t.name == *k).map_or((*k, 1.0, f64::INFINITY), |t| (t.name, t.scale, t.clip)))
            .collect();
        let mut c = Self {
            name: name.to_string(),
            obs_terms,
            hist_terms,
            data: Data::new(&robot.model),
            obs: vec![0.0; contract.obs_dim],
            frame: vec![0.0; contract.history_frame_dim],
            history: vec![0.0; history_dim],
            last_action: vec![0.0; n],
            q_target: vec![0.0; n],
            qd_target: vec![0.0; n],
            damp_only: false,
            calls: 0,
            faulted_steps: 0,
            options: PolicyOptions::default(),
            rng: rand::SeedableRng::seed_from_u64(0),
            pending: std::collections::VecDeque::new(),
            robot: robot.clone(),
            contract,
            actor,
            encoder,
            feeds,
        };
        c.set_default_targets();
        Ok(c)
    }

    fn set_default_targets(&mut self) {
        for (k, &j) in self.contract.joint_map.iter().enumerate() {
            self.q_target[j] = self.contract.config.default_joint_pos[k];
            self.qd_target[j] = 0.0;
        }
    }

    /// Sets the run-time options (noise, latency); takes effect from the next call.
    pub fn set_options(&mut self, options: PolicyOptions) {
        self.rng = rand::SeedableRng::seed_from_u64(options.noise_seed);
        self.options = options;
        self.pending.clear();
    }

    /// The resolved contract.
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// The last action `a_t` (policy joint order, clipped, before scaling): what the seed's
    /// action-rate and smoothness terms see.
    pub fn last_action(&self) -> &[f64] {
        &self.last_action
    }

    /// The last observation fed to the network.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// Computes the observation (`observation = true`) or one history frame at `m` into the
    /// controller's buffers, each term scaled and clipped as the contract says.
    pub fn assemble(&mut self, m: &Measurement<'_>, command: &EeCommand, observation: bool) {
        let Self { robot, contract, data, obs, frame, obs_terms, hist_terms, last_action, options, rng, .. } = self;
        let model = &robot.model;
        // Kinematics for the EE terms; q was validated when it entered the simulator or estimator.
        if forward_kinematics(model, data, m.q).is_ok() {
            update_frame_placements(model, data);
        }
        let base = data.o_m_f[robot.ids.base_frame];
        let ee = data.o_m_f[robot.ids.ee_frame];
        let rt = base.rotation.transpose();
        let (q, v) = (m.q, m.v);
        let cfg = &contract.config;
        let (kinds, out) = if observation { (&*obs_terms, obs) } else { (&*hist_terms, frame) };
        let mut i = 0;
        let amplitude = std::cell::Cell::new(0.0);
        let mut push = |x: f64, scale: f64, clip: f64| {
            let a = amplitude.get();
            let noisy = if a > 0.0 { x + rand::Rng::random_range(&mut *rng, -a..=a) } else { x };
            out[i] = (noisy * scale).clamp(-clip, clip) as f32;
            i += 1;
        };
        let rows = |m: &Matrix3<f64>| [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(2, 0)], m[(2, 1)], m[(2, 2)]];
        for &(kind, s, c) in kinds {
            amplitude.set(options.noise.iter().find(|(k, _)| *k == kind).map_or(0.0, |(_, a)| *a));
            match kind {
                ObsKind::NonWheelJointPos => {
                    for (k, &j) in contract.joint_map.iter().enumerate() {
                        if !contract.is_wheel[k] {
                            push(q[model.joints()[j].idx_q] - cfg.default_joint_pos[k], s, c);
                        }
                    }
                }
                ObsKind::JointVel => {
                    for &j in &contract.joint_map {
                        push(v[model.joints()[j].idx_v], s, c);
                    }
                }
                ObsKind::EePosBase => {
                    let p = rt * (ee.translation - base.translation);
                    p.iter().for_each(|x| push(*x, s, c));
                }
                ObsKind::EeRotBase => rows(&(rt * ee.rotation)).iter().for_each(|x| push(*x, s, c)),
                ObsKind::LastAction => last_action.iter().for_each(|a| push(*a, s, c)),
                ObsKind::BaseAngVel => (3..6).for_each(|k| push(v[k], s, c)),
                ObsKind::ProjectedGravity => {
                    let g = rt * Vector3::new(0.0, 0.0, -1.0);
                    g.iter().for_each(|x| push(*x, s, c));
                }
                ObsKind::EpsRef => push(command.eps_ref, s, c),
                ObsKind::Command => {
                    let t = &command.world_from_target;
                    rows(&(rt * t.rotation)).iter().for_each(|x| push(*x, s, c));
                    let p = rt * (t.translation - base.translation);
                    p.iter().for_each(|x| push(*x, s, c));
                }
            }
        }
    }

    fn policy_step(&mut self, m: &Measurement<'_>, command: &EeCommand) -> Result<(), String> {
        self.assemble(m, command, true);
        let h = self.contract.config.history_length;
        if h > 0 {
            self.assemble(m, command, false);
            let f = self.contract.history_frame_dim;
            self.history.copy_within(f.., 0);
            let start = (h - 1) * f;
            self.history[start..].copy_from_slice(&self.frame);
        }
        let latent = match &mut self.encoder {
            Some(enc) => Some(enc.run(&[&self.history]).map_err(|e| e.to_string())?.swap_remove(0)),
            None => None,
        };
        let inputs: Vec<&[f32]> = self
            .feeds
            .iter()
            .map(|f| match f {
                Feed::Obs => self.obs.as_slice(),
                Feed::History => self.history.as_slice(),
                Feed::Latent => latent.as_deref().unwrap_or(&[]),
            })
            .collect();
        let outputs = self.actor.run(&inputs).map_err(|e| e.to_string())?;
        let idx = self.actor.outputs.iter().position(|o| o.name == self.contract.config.tensors.actions).unwrap_or(0);
        let action = &outputs[idx];
        if let Some(k) = action.iter().position(|a| !a.is_finite()) {
            return Err(format!("the network returned a non-finite action at index {k}"));
        }
        let clip = self.contract.config.action_clip;
        let (mut q_target, mut qd_target) = (self.q_target.clone(), self.qd_target.clone());
        for (k, &j) in self.contract.joint_map.iter().enumerate() {
            let a = (action[k] as f64).clamp(-clip, clip);
            self.last_action[k] = a;
            if self.contract.is_wheel[k] {
                qd_target[j] = a * self.contract.scale[k];
            } else {
                q_target[j] = a * self.contract.scale[k] + self.contract.config.default_joint_pos[k];
            }
        }
        if self.options.latency_steps == 0 {
            self.q_target = q_target;
            self.qd_target = qd_target;
        } else {
            self.pending.push_back((self.calls + self.options.latency_steps, q_target, qd_target));
        }
        Ok(())
    }
}

impl Controller for PolicyController {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, _m: &Measurement<'_>) {
        self.history.fill(0.0);
        self.last_action.fill(0.0);
        self.set_default_targets();
        self.damp_only = false;
        self.calls = 0;
        self.faulted_steps = 0;
        self.pending.clear();
        self.rng = rand::SeedableRng::seed_from_u64(self.options.noise_seed);
    }

    fn control(&mut self, m: &Measurement<'_>, command: &EeCommand, tau: &mut [f64]) -> ControlStatus {
        let mut status = ControlStatus::Ok;
        if self.calls.is_multiple_of(self.contract.config.decimation) {
            match self.policy_step(m, command) {
                Ok(()) if self.faulted_steps == 0 => {}
                Ok(()) => {
                    self.faulted_steps = 0;
                    self.damp_only = false;
                }
                Err(reason) => {
                    // Hold the last targets for a while, then only damp the joints.
                    self.faulted_steps += 1;
                    self.damp_only = self.faulted_steps > HOLD_POLICY_STEPS;
                    status = ControlStatus::Fallback(if self.damp_only {
                        format!("{reason}; damping only")
                    } else {
                        format!("{reason}; holding the last targets")
                    });
                }
            }
        } else if self.faulted_steps > 0 {
            status = ControlStatus::Fallback("waiting for a healthy policy step".to_string());
        }
        // Targets whose latency has passed reach the PD.
        while self.pending.front().is_some_and(|(due, _, _)| *due <= self.calls) {
            if let Some((_, q, qd)) = self.pending.pop_front() {
                self.q_target = q;
                self.qd_target = qd;
            }
        }
        self.calls += 1;
        let model = &self.robot.model;
        let cfg = &self.contract.config;
        for (k, &j) in self.contract.joint_map.iter().enumerate() {
            let joint = &model.joints()[j];
            let (q, qd) = (m.q[joint.idx_q], m.v[joint.idx_v]);
            let t = if self.contract.is_wheel[k] {
                let target = if self.damp_only { 0.0 } else { self.qd_target[j] };
                cfg.kd[k] * (target - qd)
            } else if self.damp_only {
                -cfg.kd[k] * qd
            } else {
                cfg.kp[k] * (self.q_target[j] - q) - cfg.kd[k] * qd
            };
            let limit = self.contract.torque_limits[k];
            tau[j] = if t.is_finite() { t.clamp(-limit, limit) } else { 0.0 };
        }
        status
    }
}

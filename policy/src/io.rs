//! The policy's side of the deploy contract without a network: observation and history
//! assembly, actions to joint targets, and the PD that turns targets into torques. The runner
//! ([`crate::PolicyController`]) and the trainer share it, so a trained policy sees in
//! deployment exactly what it saw in training.

use nalgebra::{Matrix3, Vector3};
use wqm_models::spatial::log3;
use wqm_models::{forward_kinematics, update_frame_placements, Data, EeCommand, Measurement, Robot};

use crate::contract::{Contract, ObsKind};

/// The target's position as the policy observes it: `target` itself, or, when it lies farther
/// than `horizon` m horizontally from `base`, the point at that distance on the horizontal line
/// to it, at the target's own height (`DeployConfig::command_horizon_m`).
pub fn within_horizon(target: &Vector3<f64>, base: &Vector3<f64>, horizon: Option<f64>) -> Vector3<f64> {
    let Some(r) = horizon else { return *target };
    let (dx, dy) = (target.x - base.x, target.y - base.y);
    let d = dx.hypot(dy);
    if d <= r || !d.is_finite() {
        return *target;
    }
    Vector3::new(base.x + dx * r / d, base.y + dy * r / d, target.z)
}

/// Observation, history, last action and joint targets of one policy on one robot.
#[derive(Clone, Debug)]
pub struct PolicyIo {
    robot: Robot,
    contract: Contract,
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
    noise: Vec<(ObsKind, f64)>,
    noise_seed: u64,
    rng: rand_chacha::ChaCha8Rng,
}

impl PolicyIo {
    /// The buffers of `contract` on `robot`, targets at the default joint positions.
    pub fn new(robot: &Robot, contract: Contract) -> Self {
        let n = robot.model.joints().len();
        let cfg = &contract.config;
        let obs_terms = cfg.observation.iter().map(|t| (t.name, t.scale, t.clip)).collect();
        let hist_terms = contract
            .history_terms
            .iter()
            .map(|k| cfg.observation.iter().find(|t| t.name == *k).map_or((*k, 1.0, f64::INFINITY), |t| (t.name, t.scale, t.clip)))
            .collect();
        let history_dim = cfg.history_length * contract.history_frame_dim;
        let mut io = Self {
            obs_terms,
            hist_terms,
            data: Data::new(&robot.model),
            obs: vec![0.0; contract.obs_dim],
            frame: vec![0.0; contract.history_frame_dim],
            history: vec![0.0; history_dim],
            last_action: vec![0.0; n],
            q_target: vec![0.0; n],
            qd_target: vec![0.0; n],
            noise: Vec::new(),
            noise_seed: 0,
            rng: rand::SeedableRng::seed_from_u64(0),
            robot: robot.clone(),
            contract,
        };
        io.set_default_targets();
        io
    }

    /// The resolved contract.
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// Uniform observation noise (amplitude per term, in the term's units before scaling) and
    /// its seed (ChaCha8); takes effect at once and again at every [`PolicyIo::reset`].
    pub fn set_noise(&mut self, noise: Vec<(ObsKind, f64)>, seed: u64) {
        self.noise = noise;
        self.noise_seed = seed;
        self.rng = rand::SeedableRng::seed_from_u64(seed);
    }

    /// Forgets history and last action, targets back to the defaults, noise restarted.
    pub fn reset(&mut self) {
        self.history.fill(0.0);
        self.last_action.fill(0.0);
        self.set_default_targets();
        self.rng = rand::SeedableRng::seed_from_u64(self.noise_seed);
    }

    /// Targets at the default joint positions, wheels at rest.
    pub fn set_default_targets(&mut self) {
        for (k, &j) in self.contract.joint_map.iter().enumerate() {
            self.q_target[j] = self.contract.config.default_joint_pos[k];
            self.qd_target[j] = 0.0;
        }
    }

    /// The last observation.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// The history, oldest frame first, flattened (`history_length x frame`).
    pub fn history(&self) -> &[f32] {
        &self.history
    }

    /// The last action `a_t` (policy joint order, clipped, before scaling).
    pub fn last_action(&self) -> &[f64] {
        &self.last_action
    }

    /// Joint position and velocity targets, model joint order.
    pub fn targets(&self) -> (&[f64], &[f64]) {
        (&self.q_target, &self.qd_target)
    }

    /// Replaces the joint targets (model joint order).
    pub fn set_targets(&mut self, q: &[f64], qd: &[f64]) {
        self.q_target.copy_from_slice(q);
        self.qd_target.copy_from_slice(qd);
    }

    /// One policy step's inputs: the observation, and the history shifted by one frame when
    /// the contract has one.
    pub fn observe(&mut self, m: &Measurement<'_>, command: &EeCommand) {
        self.assemble(m, command, true);
        let h = self.contract.config.history_length;
        if h > 0 {
            self.assemble(m, command, false);
            let f = self.contract.history_frame_dim;
            self.history.copy_within(f.., 0);
            let start = (h - 1) * f;
            self.history[start..].copy_from_slice(&self.frame);
        }
    }

    /// Computes the observation (`observation = true`) or one history frame at `m` into the
    /// buffers, each term scaled and clipped as the contract says.
    pub fn assemble(&mut self, m: &Measurement<'_>, command: &EeCommand, observation: bool) {
        let Self { robot, contract, data, obs, frame, obs_terms, hist_terms, last_action, noise, rng, .. } = self;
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
            amplitude.set(noise.iter().find(|(k, _)| *k == kind).map_or(0.0, |(_, a)| *a));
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
                ObsKind::BaseLinVel => (0..3).for_each(|k| push(v[k], s, c)),
                ObsKind::ProjectedGravity => {
                    let g = rt * Vector3::new(0.0, 0.0, -1.0);
                    g.iter().for_each(|x| push(*x, s, c));
                }
                ObsKind::EpsRef => push(command.eps_ref, s, c),
                ObsKind::Command => {
                    let t = &command.world_from_target;
                    rows(&(rt * t.rotation)).iter().for_each(|x| push(*x, s, c));
                    let p = rt * (within_horizon(&t.translation, &base.translation, cfg.command_horizon_m) - base.translation);
                    p.iter().for_each(|x| push(*x, s, c));
                }
                ObsKind::EeTargetError => {
                    let t = &command.world_from_target;
                    let p = rt * (within_horizon(&t.translation, &base.translation, cfg.command_horizon_m) - ee.translation);
                    let w = rt * log3(&(t.rotation * ee.rotation.transpose()));
                    p.iter().chain(w.iter()).for_each(|x| push(*x, s, c));
                }
            }
        }
    }

    /// The joint targets an action asks for (model joint order), without applying them; the
    /// clipped action becomes the last action. A non-finite entry is refused, naming its index,
    /// and changes nothing.
    pub fn targets_for(&mut self, action: &[f32], q_target: &mut [f64], qd_target: &mut [f64]) -> Result<(), String> {
        if let Some(k) = action.iter().position(|a| !a.is_finite()) {
            return Err(format!("the network returned a non-finite action at index {k}"));
        }
        if action.len() != self.contract.joint_map.len() {
            return Err(format!("the action has {} entries, expected {} (one per joint)", action.len(), self.contract.joint_map.len()));
        }
        q_target.copy_from_slice(&self.q_target);
        qd_target.copy_from_slice(&self.qd_target);
        let clip = self.contract.config.action_clip;
        for (k, &j) in self.contract.joint_map.iter().enumerate() {
            let a = (action[k] as f64).clamp(-clip, clip);
            self.last_action[k] = a;
            if self.contract.is_wheel[k] {
                qd_target[j] = a * self.contract.scale[k];
            } else {
                q_target[j] = a * self.contract.scale[k] + self.contract.config.default_joint_pos[k];
            }
        }
        Ok(())
    }

    /// Applies an action at once: [`PolicyIo::targets_for`], then the targets.
    pub fn apply_action(&mut self, action: &[f32]) -> Result<(), String> {
        let (mut q, mut qd) = (self.q_target.clone(), self.qd_target.clone());
        self.targets_for(action, &mut q, &mut qd)?;
        self.q_target = q;
        self.qd_target = qd;
        Ok(())
    }

    /// PD torques toward the targets, clipped to the contract's torque limits (model joint
    /// order): `Kp (q* - q) - Kd qdot` for non-wheel joints, `Kd_w (qdot*_w - qdot_w)` for
    /// wheels; `damp_only` drops the targets (joints damped, wheels braked by damping). A
    /// non-finite torque becomes 0. `gains` scales Kp and Kd per policy joint (domain
    /// randomisation; `None` is 1).
    pub fn torques(&self, m: &Measurement<'_>, damp_only: bool, gains: Option<(&[f64], &[f64])>, tau: &mut [f64]) {
        let model = &self.robot.model;
        let cfg = &self.contract.config;
        for (k, &j) in self.contract.joint_map.iter().enumerate() {
            let joint = &model.joints()[j];
            let (q, qd) = (m.q[joint.idx_q], m.v[joint.idx_v]);
            let (kp, kd) = match gains {
                Some((p, d)) => (cfg.kp[k] * p[k], cfg.kd[k] * d[k]),
                None => (cfg.kp[k], cfg.kd[k]),
            };
            let t = if self.contract.is_wheel[k] {
                let target = if damp_only { 0.0 } else { self.qd_target[j] };
                kd * (target - qd)
            } else if damp_only {
                -kd * qd
            } else {
                kp * (self.q_target[j] - q) - kd * qd
            };
            let limit = self.contract.torque_limits[k];
            tau[j] = if t.is_finite() { t.clamp(-limit, limit) } else { 0.0 };
        }
    }
}

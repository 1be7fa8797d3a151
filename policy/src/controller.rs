//! A policy as a [`Controller`]: observation assembly at the policy rate, PD at the physics rate.

use wqm_models::{ControlStatus, Controller, EeCommand, Measurement, Robot};

use crate::contract::{Contract, ObsKind};
use crate::{Network, PolicyError, PolicyIo};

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
    io: PolicyIo,
    actor: Network,
    encoder: Option<Network>,
    feeds: Vec<Feed>,
    damp_only: bool,
    calls: usize,
    faulted_steps: usize,
    options: PolicyOptions,
    /// Targets waiting out the latency: (call at which they apply, q targets, qd targets).
    pending: std::collections::VecDeque<(usize, Vec<f64>, Vec<f64>)>,
}

impl std::fmt::Debug for PolicyController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyController")
            .field("name", &self.name)
            .field("obs_dim", &self.io.contract().obs_dim)
            .field("decimation", &self.io.contract().config.decimation)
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
        Ok(Self {
            name: name.to_string(),
            io: PolicyIo::new(robot, contract),
            damp_only: false,
            calls: 0,
            faulted_steps: 0,
            options: PolicyOptions::default(),
            pending: std::collections::VecDeque::new(),
            actor,
            encoder,
            feeds,
        })
    }

    /// Sets the run-time options (noise, latency); takes effect from the next call.
    pub fn set_options(&mut self, options: PolicyOptions) {
        self.io.set_noise(options.noise.clone(), options.noise_seed);
        self.options = options;
        self.pending.clear();
    }

    /// The resolved contract.
    pub fn contract(&self) -> &Contract {
        self.io.contract()
    }

    /// The last action `a_t` (policy joint order, clipped, before scaling): what the seed's
    /// action-rate and smoothness terms see.
    pub fn last_action(&self) -> &[f64] {
        self.io.last_action()
    }

    /// The last observation fed to the network.
    pub fn observation(&self) -> &[f32] {
        self.io.observation()
    }

    /// Computes the observation (`observation = true`) or one history frame at `m`, each term
    /// scaled and clipped as the contract says (see [`PolicyIo::assemble`]).
    pub fn assemble(&mut self, m: &Measurement<'_>, command: &EeCommand, observation: bool) {
        self.io.assemble(m, command, observation);
    }

    fn policy_step(&mut self, m: &Measurement<'_>, command: &EeCommand) -> Result<(), String> {
        self.io.observe(m, command);
        let latent = match &mut self.encoder {
            Some(enc) => Some(enc.run(&[self.io.history()]).map_err(|e| e.to_string())?.swap_remove(0)),
            None => None,
        };
        let inputs: Vec<&[f32]> = self
            .feeds
            .iter()
            .map(|f| match f {
                Feed::Obs => self.io.observation(),
                Feed::History => self.io.history(),
                Feed::Latent => latent.as_deref().unwrap_or(&[]),
            })
            .collect();
        let outputs = self.actor.run(&inputs).map_err(|e| e.to_string())?;
        let actions = &self.io.contract().config.tensors.actions;
        let idx = self.actor.outputs.iter().position(|o| &o.name == actions).unwrap_or(0);
        let (q, qd) = self.io.targets();
        let (mut q_target, mut qd_target) = (q.to_vec(), qd.to_vec());
        self.io.targets_for(&outputs[idx], &mut q_target, &mut qd_target)?;
        if self.options.latency_steps == 0 {
            self.io.set_targets(&q_target, &qd_target);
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
        self.io.reset();
        self.damp_only = false;
        self.calls = 0;
        self.faulted_steps = 0;
        self.pending.clear();
    }

    fn control(&mut self, m: &Measurement<'_>, command: &EeCommand, tau: &mut [f64]) -> ControlStatus {
        let mut status = ControlStatus::Ok;
        if self.calls.is_multiple_of(self.io.contract().config.decimation) {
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
                self.io.set_targets(&q, &qd);
            }
        }
        self.calls += 1;
        self.io.torques(m, self.damp_only, None, tau);
        status
    }
}

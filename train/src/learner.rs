//! The actor-critic networks in burn (ndarray backend, reverse-mode autodiff) and the PPO
//! update on them: clipped surrogate, clipped value loss, entropy bonus, Adam with per-tensor
//! gradient-norm clipping, KL-adaptive learning rate (rsl_rl's `PPO.update`).
//!
//! Weights are initialised from the trainer's own ChaCha8 stream (uniform `+-1/sqrt(fan_in)`,
//! PyTorch's `nn.Linear` default), so a seed reproduces a run whatever burn's global RNG does.

use burn::backend::{Autodiff, NdArray};
use burn::module::{AutodiffModule, Module, Param};
use burn::nn::Linear;
use burn::optim::adaptor::OptimizerAdaptor;
use burn::optim::{Adam, AdamConfig, GradientsParams, Optimizer};
use burn::grad_clipping::GradientClippingConfig;
use burn::tensor::backend::Backend;
use burn::tensor::{Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::ppo::{gaussian_kl, AdaptiveLr, PpoSettings};

/// The training backend: f32 on the CPU with autodiff.
pub type TrainBackend = Autodiff<NdArray<f32>>;
/// The inference backend (rollouts).
pub type InferBackend = NdArray<f32>;

/// A multilayer perceptron with ELU between layers (rsl_rl's activation), none after the last.
#[derive(Module, Debug)]
pub struct Mlp<B: Backend> {
    /// The layers, input first.
    pub layers: Vec<Linear<B>>,
}

/// ELU with alpha 1: `max(x, 0) + min(exp(x) - 1, 0)`.
pub fn elu<B: Backend, const D: usize>(x: Tensor<B, D>) -> Tensor<B, D> {
    x.clone().clamp_min(0.0) + (x.clamp_max(0.0).exp() - 1.0)
}

impl<B: Backend> Mlp<B> {
    /// Layers `dims[0] -> dims[1] -> ... -> dims[last]`, initialised from `rng`.
    pub fn new(dims: &[usize], rng: &mut ChaCha8Rng, device: &B::Device) -> Self {
        let layers = dims
            .windows(2)
            .map(|w| {
                let (i, o) = (w[0], w[1]);
                let k = 1.0 / (i as f32).sqrt();
                let weight: Vec<f32> = (0..i * o).map(|_| rng.random_range(-k..=k)).collect();
                let bias: Vec<f32> = (0..o).map(|_| rng.random_range(-k..=k)).collect();
                Linear {
                    weight: Param::from_tensor(Tensor::from_data(TensorData::new(weight, [i, o]), device)),
                    bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(bias, [o]), device))),
                }
            })
            .collect();
        Self { layers }
    }

    /// Forward pass.
    pub fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        let last = self.layers.len().saturating_sub(1);
        let mut h = x;
        for (k, l) in self.layers.iter().enumerate() {
            h = l.forward(h);
            if k < last {
                h = elu(h);
            }
        }
        h
    }

    /// Weights and biases as plain arrays, input layer first: `(weight [in x out] row-major, bias)`.
    pub fn export(&self) -> Vec<(usize, usize, Vec<f32>, Vec<f32>)> {
        self.layers
            .iter()
            .map(|l| {
                let [i, o] = l.weight.val().dims();
                let w = l.weight.val().into_data().to_vec::<f32>().unwrap_or_default();
                let b = l.bias.as_ref().map(|b| b.val().into_data().to_vec::<f32>().unwrap_or_default()).unwrap_or_else(|| vec![0.0; o]);
                (i, o, w, b)
            })
            .collect()
    }

    /// An MLP from exported arrays.
    pub fn import(layers: &[(usize, usize, Vec<f32>, Vec<f32>)], device: &B::Device) -> Self {
        Self {
            layers: layers
                .iter()
                .map(|(i, o, w, b)| Linear {
                    weight: Param::from_tensor(Tensor::from_data(TensorData::new(w.clone(), [*i, *o]), device)),
                    bias: Some(Param::from_tensor(Tensor::from_data(TensorData::new(b.clone(), [*o]), device))),
                })
                .collect(),
        }
    }
}

/// Actor (observation and latent -> action mean), state-independent log standard deviation,
/// critic (observation and privileged state -> value), and for teacher-student training the
/// seed's privilege encoder (privileged state -> z) and the student's estimator (history of
/// observations -> z_hat).
#[derive(Module, Debug)]
pub struct ActorCritic<B: Backend> {
    /// The actor.
    pub actor: Mlp<B>,
    /// The critic.
    pub critic: Mlp<B>,
    /// Log standard deviation per action.
    pub log_std: Param<Tensor<B, 1>>,
    /// Privilege encoder (teacher).
    pub encoder: Option<Mlp<B>>,
    /// History estimator (student).
    pub estimator: Option<Mlp<B>>,
}

/// Network sizes (TOML, unknown keys refused).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworkSettings {
    /// Hidden layers of the actor (default 256, 128, 64).
    pub actor_hidden: Vec<usize>,
    /// Hidden layers of the critic (default 256, 128, 64).
    pub critic_hidden: Vec<usize>,
    /// Initial action standard deviation (default 1.0, rsl_rl's `init_noise_std`).
    pub init_std: f64,
    /// Dimension of the latent z (default 32: the seed's teacher-student scheme; 0 trains a
    /// plain actor on the observation alone, deployed as one file without history).
    pub latent_dim: usize,
    /// Hidden layers of the privilege encoder (default 64).
    pub encoder_hidden: Vec<usize>,
    /// Hidden layers of the history estimator (default 128, 64).
    pub estimator_hidden: Vec<usize>,
    /// Residual action head (default false): the actor's output is added to the action that
    /// holds every joint at its position and every wheel at its speed, read from the raw
    /// observation and exported into the graph (see [`crate::residual`]).
    pub residual: bool,
}

impl Default for NetworkSettings {
    fn default() -> Self {
        Self {
            actor_hidden: vec![256, 128, 64],
            critic_hidden: vec![256, 128, 64],
            init_std: 1.0,
            latent_dim: 32,
            encoder_hidden: vec![64],
            estimator_hidden: vec![128, 64],
            residual: false,
        }
    }
}

/// Input and output sizes of the networks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Observation.
    pub obs: usize,
    /// Critic input (observation and privileged state).
    pub critic: usize,
    /// Actions.
    pub act: usize,
    /// Privileged state (encoder input).
    pub privileged: usize,
    /// History (estimator input).
    pub history: usize,
    /// Latent (0: none).
    pub latent: usize,
}

impl<B: Backend> ActorCritic<B> {
    /// Fresh networks of the sizes `d` (the latent's from `settings`).
    pub fn new(settings: &NetworkSettings, d: Dims, rng: &mut ChaCha8Rng, device: &B::Device) -> Self {
        let dims = |input: usize, hidden: &[usize], out: usize| -> Vec<usize> { std::iter::once(input).chain(hidden.iter().copied()).chain(std::iter::once(out)).collect() };
        let actor = Mlp::new(&dims(d.obs + d.latent, &settings.actor_hidden, d.act), rng, device);
        let critic = Mlp::new(&dims(d.critic, &settings.critic_hidden, 1), rng, device);
        let log_std = Param::from_tensor(Tensor::from_data(TensorData::new(vec![settings.init_std.ln() as f32; d.act], [d.act]), device));
        let (encoder, estimator) = if d.latent > 0 {
            (
                Some(Mlp::new(&dims(d.privileged, &settings.encoder_hidden, d.latent), rng, device)),
                Some(Mlp::new(&dims(d.history, &settings.estimator_hidden, d.latent), rng, device)),
            )
        } else {
            (None, None)
        };
        Self { actor, critic, log_std, encoder, estimator }
    }

    /// The actor's mean for a batch: `actor([obs, z])`, z from the encoder (teacher) or the
    /// estimator (student, `student = true`), none without a latent. The student's z carries no
    /// gradient into the estimator (it learns by its own loss only).
    pub fn mean(&self, obs: Tensor<B, 2>, privileged: Tensor<B, 2>, history: Tensor<B, 2>, student: bool) -> Tensor<B, 2> {
        let z = match (&self.encoder, &self.estimator, student) {
            (_, Some(est), true) => Some(est.forward(history).detach()),
            (Some(enc), _, _) => Some(enc.forward(privileged)),
            _ => None,
        };
        match z {
            Some(z) => self.actor.forward(Tensor::cat(vec![obs, z], 1)),
            None => self.actor.forward(obs),
        }
    }
}

/// One rollout, step-major (`t * n_envs + e`), observations already normalised.
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Actor inputs, `obs_dim` per sample.
    pub obs: Vec<f32>,
    /// Critic inputs, `critic_dim` per sample.
    pub critic_obs: Vec<f32>,
    /// Normalised privileged states, `privileged` per sample (with a latent).
    pub privileged: Vec<f32>,
    /// Normalised histories, `history` per sample (with a latent).
    pub history: Vec<f32>,
    /// Actions taken, `act_dim` per sample.
    pub actions: Vec<f32>,
    /// Hold actions added to the actor's output (residual head), `act_dim` per sample; empty
    /// without one.
    pub hold: Vec<f32>,
    /// Log-probability of each action under the rollout policy.
    pub log_probs: Vec<f32>,
    /// Action means of the rollout policy.
    pub mu: Vec<f32>,
    /// Action standard deviation of the rollout policy (state-independent), `act_dim`.
    pub std: Vec<f32>,
    /// Value estimates of the rollout.
    pub values: Vec<f32>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// Returns (advantages + values).
    pub returns: Vec<f32>,
}

/// Statistics of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean surrogate loss.
    pub surrogate: f64,
    /// Mean value loss.
    pub value: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Mean approximate KL between the rollout policy and the updated one.
    pub kl: f64,
    /// Learning rate after the update.
    pub lr: f64,
    /// Mean action standard deviation.
    pub std: f64,
    /// Mean estimator loss `||z_hat - sg[z]||^2` (0 without a latent).
    pub estimator: f64,
}

/// The networks, the optimiser and the learning-rate schedule.
pub struct Learner {
    /// Networks on the autodiff backend.
    pub model: ActorCritic<TrainBackend>,
    optim: OptimizerAdaptor<Adam, ActorCritic<TrainBackend>, TrainBackend>,
    /// The KL-adaptive learning rate.
    pub lr: AdaptiveLr,
    /// PPO settings.
    pub ppo: PpoSettings,
    device: <TrainBackend as Backend>::Device,
    /// Network sizes.
    pub dims: Dims,
    /// The actor takes the estimator's z_hat (student phase) instead of the encoder's z.
    pub student: bool,
    /// Only the critic (and the estimator) learn: the surrogate and entropy terms are left out
    /// of the loss, so the actor and its standard deviation get no gradient (critic warm-up).
    pub actor_frozen: bool,
    /// Adam's learning rate while the actor is frozen.
    pub critic_warmup_lr: f64,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner").field("dims", &self.dims).field("lr", &self.lr.lr).finish()
    }
}

fn tensor2<B: Backend>(v: &[f32], rows: usize, cols: usize, d: &B::Device) -> Tensor<B, 2> {
    Tensor::from_data(TensorData::new(v.to_vec(), [rows, cols]), d)
}

fn tensor1<B: Backend>(v: &[f32], d: &B::Device) -> Tensor<B, 1> {
    Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), d)
}

fn to_vec<B: Backend, const D: usize>(t: Tensor<B, D>) -> Vec<f32> {
    t.into_data().to_vec::<f32>().unwrap_or_default()
}

const LN_2PI: f32 = 1.837_877_1;

impl Learner {
    /// A learner around `model`.
    pub fn new(model: ActorCritic<TrainBackend>, ppo: PpoSettings, dims: Dims) -> Self {
        let optim = AdamConfig::new().with_grad_clipping(Some(GradientClippingConfig::Norm(ppo.max_grad_norm as f32))).init();
        let lr = AdaptiveLr { lr: ppo.learning_rate, desired_kl: ppo.desired_kl, min: ppo.min_learning_rate };
        Self { model, optim, lr, ppo, device: Default::default(), dims, student: false, actor_frozen: false, critic_warmup_lr: 1e-3 }
    }

    /// Action means and values for a batch of `n` samples (no gradients), and the standard
    /// deviation per action; `privileged` and `history` are read only with a latent.
    pub fn act(&self, obs: &[f32], critic_obs: &[f32], privileged: &[f32], history: &[f32], n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let m = self.model.valid();
        let mu = self.mean_with(&m, obs, privileged, history, n);
        let v = to_vec(m.critic.forward(tensor2::<InferBackend>(critic_obs, n, self.dims.critic, &Default::default())));
        let std = to_vec(m.log_std.val().exp());
        (mu, v, std)
    }

    fn mean_with(&self, m: &ActorCritic<InferBackend>, obs: &[f32], privileged: &[f32], history: &[f32], n: usize) -> Vec<f32> {
        let d = Default::default();
        let Dims { obs: od, privileged: pd, history: hd, latent, .. } = self.dims;
        let (p, h) = if latent > 0 {
            (tensor2::<InferBackend>(privileged, n, pd, &d), tensor2::<InferBackend>(history, n, hd, &d))
        } else {
            (Tensor::zeros([n, 1], &d), Tensor::zeros([n, 1], &d))
        };
        to_vec(m.mean(tensor2::<InferBackend>(obs, n, od, &d), p, h, self.student))
    }

    /// Action means of a batch of `n` normalised inputs (no gradients).
    pub fn actor_mean(&self, obs: &[f32], privileged: &[f32], history: &[f32], n: usize) -> Vec<f32> {
        self.mean_with(&self.model.valid(), obs, privileged, history, n)
    }

    /// The estimator's z_hat for a batch of normalised histories (empty without a latent).
    pub fn estimate(&self, history: &[f32], n: usize) -> Vec<f32> {
        let m = self.model.valid();
        match &m.estimator {
            Some(e) => to_vec(e.forward(tensor2::<InferBackend>(history, n, self.dims.history, &Default::default()))),
            None => Vec::new(),
        }
    }

    /// Values of a batch (no gradients).
    pub fn values(&self, critic_obs: &[f32], n: usize) -> Vec<f32> {
        let m = self.model.valid();
        let d = Default::default();
        to_vec(m.critic.forward(tensor2::<InferBackend>(critic_obs, n, self.dims.critic, &d)))
    }

    /// One Adam step of behaviour cloning at learning rate `lr`: the actor's mean on `n`
    /// normalised observations toward `labels`, the error of action k weighted by `weights[k]`
    /// (mean of the squared weighted errors over samples and actions, plain actor); returns the
    /// loss before the step.
    pub fn imitate(&mut self, obs: &[f32], labels: &[f32], weights: &[f32], n: usize, lr: f64) -> f64 {
        let d = self.device;
        let Dims { obs: od, act: ad, .. } = self.dims;
        let mu = self.model.actor.forward(tensor2::<TrainBackend>(obs, n, od, &d));
        let w = tensor2::<TrainBackend>(weights, 1, ad, &d);
        let loss = ((mu - tensor2::<TrainBackend>(labels, n, ad, &d)) * w).powf_scalar(2.0).mean();
        let value = to_vec(loss.clone().inner()).first().copied().unwrap_or(f32::NAN) as f64;
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        self.model = self.optim.step(lr, self.model.clone(), grads);
        value
    }

    /// Sets every action's standard deviation to `std`.
    pub fn set_std(&mut self, std: f64) {
        let ad = self.dims.act;
        self.model.log_std = Param::from_tensor(Tensor::from_data(TensorData::new(vec![std.ln() as f32; ad], [ad]), &self.device));
    }

    /// PPO epochs over `rollout` in shuffled minibatches drawn from `rng`.
    pub fn update(&mut self, rollout: &Rollout, rng: &mut ChaCha8Rng) -> UpdateStats {
        let Dims { obs: od, critic: cd, act: ad, privileged: pd, history: hd, latent } = self.dims;
        let n = rollout.values.len();
        let mb = self.ppo.minibatches.max(1);
        let size = (n / mb).max(1);
        let eps = self.ppo.clip as f32;
        let mut stats = UpdateStats::default();
        let mut count = 0usize;
        let mut idx: Vec<usize> = (0..n).collect();
        let d = self.device;
        for _ in 0..self.ppo.epochs {
            // Fisher-Yates from the trainer's stream.
            for i in (1..n).rev() {
                let j = rng.random_range(0..=i);
                idx.swap(i, j);
            }
            for chunk in idx.chunks(size).filter(|c| c.len() == size) {
                let gather = |src: &[f32], dim: usize| -> Vec<f32> { chunk.iter().flat_map(|&i| src[i * dim..(i + 1) * dim].iter().copied()).collect() };
                let b = chunk.len();
                let obs = tensor2::<TrainBackend>(&gather(&rollout.obs, od), b, od, &d);
                let cobs = tensor2::<TrainBackend>(&gather(&rollout.critic_obs, cd), b, cd, &d);
                let actions = tensor2::<TrainBackend>(&gather(&rollout.actions, ad), b, ad, &d);
                let old_logp = tensor1::<TrainBackend>(&gather(&rollout.log_probs, 1), &d);
                let adv = tensor1::<TrainBackend>(&gather(&rollout.advantages, 1), &d);
                let ret = tensor1::<TrainBackend>(&gather(&rollout.returns, 1), &d);
                let old_v = tensor1::<TrainBackend>(&gather(&rollout.values, 1), &d);
                let old_mu = gather(&rollout.mu, ad);
                let (privileged, history) = if latent > 0 {
                    (tensor2::<TrainBackend>(&gather(&rollout.privileged, pd), b, pd, &d), tensor2::<TrainBackend>(&gather(&rollout.history, hd), b, hd, &d))
                } else {
                    (Tensor::zeros([b, 1], &d), Tensor::zeros([b, 1], &d))
                };
                // The estimator learns z from the history: mean ||z_hat - sg[z]||^2 (the seed's
                // student loss), trained alongside PPO from the start.
                let estimator_loss = match (&self.model.encoder, &self.model.estimator) {
                    (Some(enc), Some(est)) => Some((est.forward(history.clone()) - enc.forward(privileged.clone()).detach()).powf_scalar(2.0).sum_dim(1).mean()),
                    _ => None,
                };
                let mut mu = self.model.mean(obs, privileged, history, self.student);
                if !rollout.hold.is_empty() {
                    mu = mu + tensor2::<TrainBackend>(&gather(&rollout.hold, ad), b, ad, &d);
                }
                let log_std = self.model.log_std.val();
                let std = log_std.clone().exp();
                let z = (actions - mu.clone()) / std.clone().unsqueeze::<2>();
                let logp: Tensor<TrainBackend, 1> =
                    (z.powf_scalar(2.0).sum_dim(1).mul_scalar(-0.5)).squeeze::<1>(1) - log_std.clone().sum() - 0.5 * ad as f32 * LN_2PI;
                let ratio = (logp - old_logp).exp();
                let s1 = -adv.clone() * ratio.clone();
                let s2 = -adv * ratio.clamp(1.0 - eps, 1.0 + eps);
                let surrogate = s1.max_pair(s2).mean();
                let v: Tensor<TrainBackend, 1> = self.model.critic.forward(cobs).squeeze::<1>(1);
                let value_loss = if self.ppo.clipped_value_loss {
                    let v_clip = old_v.clone() + (v.clone() - old_v).clamp(-eps, eps);
                    (v - ret.clone()).powf_scalar(2.0).max_pair((v_clip - ret).powf_scalar(2.0)).mean()
                } else {
                    (v - ret).powf_scalar(2.0).mean()
                };
                let entropy = log_std.sum() + 0.5 * ad as f32 * (1.0 + LN_2PI);
                let value_term = value_loss.clone().mul_scalar(self.ppo.value_loss_coef as f32);
                let mut loss = if self.actor_frozen {
                    value_term
                } else {
                    surrogate.clone() + value_term - entropy.clone().mul_scalar(self.ppo.entropy_coef as f32)
                };
                if let Some(e) = estimator_loss {
                    stats.estimator += to_vec(e.clone().inner())[0] as f64;
                    loss = loss + e;
                }

                // KL of the rollout policy to the current one on this minibatch (before the
                // step), driving the learning rate as rsl_rl does.
                // (Not while the actor is frozen: its KL is 0 and would only raise the rate.)
                if self.ppo.desired_kl > 0.0 && !self.actor_frozen {
                    let mu_now = to_vec(mu.inner());
                    let std_now = to_vec(std.inner());
                    let as64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
                    let sig: Vec<f64> = (0..b * ad).map(|i| std_now[i % ad] as f64).collect();
                    let old_sig: Vec<f64> = (0..b * ad).map(|i| rollout.std[i % ad] as f64).collect();
                    let kl = gaussian_kl(&as64(&mu_now), &sig, &as64(&old_mu), &old_sig, ad);
                    stats.kl += kl;
                    self.lr.update(kl);
                }
                stats.surrogate += to_vec(surrogate.inner())[0] as f64;
                stats.value += to_vec(value_loss.inner())[0] as f64;
                stats.entropy += to_vec(entropy.inner())[0] as f64;
                count += 1;
                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                let lr = if self.actor_frozen { self.critic_warmup_lr } else { self.lr.lr };
                self.model = self.optim.step(lr, self.model.clone(), grads);
            }
        }
        let c = count.max(1) as f64;
        stats.surrogate /= c;
        stats.value /= c;
        stats.entropy /= c;
        stats.kl /= c;
        stats.estimator /= c;
        stats.lr = self.lr.lr;
        let std = to_vec(self.model.log_std.val().inner().exp());
        stats.std = std.iter().map(|&s| s as f64).sum::<f64>() / std.len().max(1) as f64;
        stats
    }
}

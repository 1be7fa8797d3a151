//! PPO's arithmetic without automatic differentiation, as rsl_rl computes it (the seed trains
//! with an rsl_rl-style PPO): advantages, normaliser, losses as values, KL and the learning-rate
//! schedule. Rollout buffers are step-major: index `t * n_envs + e`.

use serde::{Deserialize, Serialize};

/// PPO hyper-parameters (rsl_rl's defaults, which legged_gym and the seed start from).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoSettings {
    /// Surrogate clip `epsilon` (default 0.2).
    pub clip: f64,
    /// Discount `gamma` (default 0.99).
    pub gamma: f64,
    /// GAE `lambda` (default 0.95).
    pub lambda: f64,
    /// Target KL of the adaptive learning rate (default 0.01).
    pub desired_kl: f64,
    /// Initial learning rate (default 1e-3).
    pub learning_rate: f64,
    /// Floor of the adaptive learning rate (default 1e-5, rsl_rl's). The KL of a given change
    /// of the action mean grows as 1 / std^2: a fine-tune at a small action std needs a lower
    /// floor to meet its KL target.
    pub min_learning_rate: f64,
    /// Epochs over each rollout (default 5).
    pub epochs: usize,
    /// Minibatches per epoch (default 4).
    pub minibatches: usize,
    /// Value-loss coefficient (default 1.0).
    pub value_loss_coef: f64,
    /// Clip the value loss around the old values (default true).
    pub clipped_value_loss: bool,
    /// Entropy coefficient (default 0.01).
    pub entropy_coef: f64,
    /// Gradient-norm clip (default 1.0).
    pub max_grad_norm: f64,
}

impl Default for PpoSettings {
    fn default() -> Self {
        Self {
            clip: 0.2,
            gamma: 0.99,
            lambda: 0.95,
            desired_kl: 0.01,
            learning_rate: 1e-3,
            min_learning_rate: 1e-5,
            epochs: 5,
            minibatches: 4,
            value_loss_coef: 1.0,
            clipped_value_loss: true,
            entropy_coef: 0.01,
            max_grad_norm: 1.0,
        }
    }
}

/// Generalised advantage estimation (Schulman et al. 2016) over a step-major rollout of
/// `n_envs` environments: `delta_t = r_t + gamma (1 - done_t) V_{t+1} - V_t`,
/// `A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}`; returns `(advantages, returns = A + V)`.
/// `done_t` marks a termination after step `t` (time-outs are bootstrapped through the reward,
/// see [`bootstrap_timeouts`]); `last_values` are `V` after the last step.
pub fn gae(rewards: &[f64], values: &[f64], dones: &[bool], last_values: &[f64], gamma: f64, lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let n = last_values.len();
    let steps = rewards.len().checked_div(n).unwrap_or(0);
    let mut adv = vec![0.0; rewards.len()];
    let mut next_adv = vec![0.0; n];
    for t in (0..steps).rev() {
        for e in 0..n {
            let i = t * n + e;
            let next_value = if t + 1 == steps { last_values[e] } else { values[i + n] };
            let not_terminal = if dones[i] { 0.0 } else { 1.0 };
            let delta = rewards[i] + not_terminal * gamma * next_value - values[i];
            next_adv[e] = delta + not_terminal * gamma * lambda * next_adv[e];
            adv[i] = next_adv[e];
        }
    }
    let returns = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, returns)
}

/// rsl_rl's time-out bootstrap: an episode cut by the time limit (not by a failure) adds
/// `gamma V(s_t)` to its last reward, so that truncation is not learned as termination.
pub fn bootstrap_timeouts(rewards: &mut [f64], values: &[f64], timeouts: &[bool], gamma: f64) {
    for ((r, v), t) in rewards.iter_mut().zip(values).zip(timeouts) {
        if *t {
            *r += gamma * v;
        }
    }
}

/// `(a - mean) / (std + 1e-8)` over the batch, in place (population standard deviation).
pub fn normalize_advantages(adv: &mut [f64]) {
    if adv.is_empty() {
        return;
    }
    let n = adv.len() as f64;
    let mean = adv.iter().sum::<f64>() / n;
    let std = (adv.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n).sqrt();
    for a in adv.iter_mut() {
        *a = (*a - mean) / (std + 1e-8);
    }
}

/// The clipped surrogate loss `mean(max(-A r, -A clip(r, 1 - eps, 1 + eps)))` for probability
/// ratios `r = pi / pi_old`.
pub fn surrogate_loss(ratios: &[f64], advantages: &[f64], clip: f64) -> f64 {
    let n = ratios.len().max(1) as f64;
    ratios.iter().zip(advantages).map(|(r, a)| (-a * r).max(-a * r.clamp(1.0 - clip, 1.0 + clip))).sum::<f64>() / n
}

/// The value loss: with clipping `mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2))`,
/// without `mean((R - V)^2)`.
pub fn value_loss(values: &[f64], old_values: &[f64], returns: &[f64], clip: f64, clipped: bool) -> f64 {
    let n = values.len().max(1) as f64;
    values
        .iter()
        .zip(old_values)
        .zip(returns)
        .map(|((v, o), r)| {
            let plain = (v - r).powi(2);
            if clipped {
                let vc = o + (v - o).clamp(-clip, clip);
                plain.max((vc - r).powi(2))
            } else {
                plain
            }
        })
        .sum::<f64>()
        / n
}

/// KL(old || new) of two diagonal Gaussians, summed over action dimensions and averaged over
/// samples (`dim` values per sample), as rsl_rl's adaptive schedule measures it.
pub fn gaussian_kl(mu: &[f64], sigma: &[f64], old_mu: &[f64], old_sigma: &[f64], dim: usize) -> f64 {
    let samples = (mu.len() / dim.max(1)).max(1) as f64;
    let total: f64 = (0..mu.len())
        .map(|i| (sigma[i] / old_sigma[i]).ln() + (old_sigma[i].powi(2) + (old_mu[i] - mu[i]).powi(2)) / (2.0 * sigma[i].powi(2)) - 0.5)
        .sum();
    total / samples
}

/// rsl_rl's KL-adaptive learning rate: divided by 1.5 when the KL exceeds twice the target
/// (not below 1e-5), multiplied by 1.5 when it is under half of it (not above 1e-2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveLr {
    /// The current learning rate.
    pub lr: f64,
    /// Target KL.
    pub desired_kl: f64,
    /// Floor of the rate.
    pub min: f64,
}

impl AdaptiveLr {
    /// Adapts to the KL measured on a minibatch; returns the new rate.
    pub fn update(&mut self, kl: f64) -> f64 {
        if kl > 2.0 * self.desired_kl {
            self.lr = (self.lr / 1.5).max(self.min);
        } else if kl < 0.5 * self.desired_kl && kl > 0.0 {
            self.lr = (self.lr * 1.5).min(1e-2);
        }
        self.lr
    }
}

/// rsl_rl's empirical normaliser: running mean and population variance of every feature over
/// all samples seen, `y = (x - mean) / (std + eps)` with `eps = 0.01`; exported into the ONNX
/// graph so that the deployed policy sees what it was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Mean per feature.
    pub mean: Vec<f64>,
    /// Population variance per feature.
    pub var: Vec<f64>,
    /// Samples seen.
    pub count: u64,
    /// `eps` added to the standard deviation.
    pub eps: f64,
}

impl Normalizer {
    /// A normaliser of `dim` features (mean 0, variance 1 until updated).
    pub fn new(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], var: vec![1.0; dim], count: 0, eps: 0.01 }
    }

    /// Merges a batch of samples (`dim` values each, sample-major) into the running moments
    /// (Chan et al.'s parallel update: exact, whatever the batch sizes).
    pub fn update(&mut self, batch: &[f64]) {
        let dim = self.mean.len();
        if dim == 0 || batch.len() < dim {
            return;
        }
        let m = (batch.len() / dim) as u64;
        let rate = m as f64 / (self.count + m) as f64;
        for j in 0..dim {
            let xs = batch.chunks_exact(dim).map(|s| s[j]);
            let mean_x = xs.clone().sum::<f64>() / m as f64;
            let var_x = xs.map(|x| (x - mean_x).powi(2)).sum::<f64>() / m as f64;
            let delta = mean_x - self.mean[j];
            if self.count == 0 {
                self.mean[j] = mean_x;
                self.var[j] = var_x;
            } else {
                self.mean[j] += rate * delta;
                self.var[j] += rate * (var_x - self.var[j] + delta * (mean_x - self.mean[j]));
            }
        }
        self.count += m;
    }

    /// `(x - mean) / (std + eps)` in place, one sample.
    pub fn normalize(&self, x: &mut [f64]) {
        for ((x, m), v) in x.iter_mut().zip(&self.mean).zip(&self.var) {
            *x = (*x - m) / (v.sqrt() + self.eps);
        }
    }
}

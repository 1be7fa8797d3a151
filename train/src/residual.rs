//! The residual action head (`network.residual = true`): the actor's output is added to the
//! action that holds every joint where it is and every wheel at its speed,
//!
//! ```text
//! legs, arm:  a_hold = (q - q_default) / s          (from non_wheel_joint_pos)
//! wheels:     a_hold = qdot / s_w                   (from joint_vel)
//! ```
//!
//! so that a zero network output is the PD's pure damping and the network learns the
//! correction (the expert's torque over the gain) instead of reproducing the identity in q.
//! Both are linear in the observation the policy already takes, so the hold is a fixed sparse
//! map of the raw (unnormalised) observation, applied beside the network in training and
//! exported into the ONNX graph as one `MatMul` and `Add`: the deployed file is still
//! `obs -> actions` and the runner does not change.

use wqm_policy::{Contract, ObsKind};

/// The hold action as a linear map of the raw observation.
#[derive(Clone, Debug, PartialEq)]
pub struct HoldMap {
    /// `(observation index, action index, coefficient)`, one per action.
    pub entries: Vec<(usize, usize, f32)>,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
}

impl HoldMap {
    /// The map of `contract`'s observation. Needs the terms `non_wheel_joint_pos` and
    /// `joint_vel` with a non-zero scale and no clip (a clip would make the hold non-linear).
    pub fn new(contract: &Contract) -> Result<Self, String> {
        let n = contract.joint_map.len();
        let wheels = contract.is_wheel.iter().filter(|&&w| w).count();
        let mut offset = 0;
        let (mut pos, mut vel) = (None, None);
        for t in &contract.config.observation {
            let slot = match t.name {
                ObsKind::NonWheelJointPos => Some(&mut pos),
                ObsKind::JointVel => Some(&mut vel),
                _ => None,
            };
            if let Some(slot) = slot {
                if t.clip.is_finite() || t.scale == 0.0 {
                    return Err(format!(
                        "network.residual: observation term {} has scale {} and clip {}; the hold action needs a non-zero scale and no clip",
                        term_name(t.name),
                        t.scale,
                        t.clip
                    ));
                }
                *slot = Some((offset, t.scale));
            }
            offset += t.name.dim(n, wheels);
        }
        let missing = |name: &str| format!("network.residual: the observation has no {name} term, which the hold action is read from");
        let (pos_at, pos_scale) = pos.ok_or_else(|| missing("non_wheel_joint_pos"))?;
        let (vel_at, vel_scale) = vel.ok_or_else(|| missing("joint_vel"))?;
        let mut entries = Vec::with_capacity(n);
        let mut non_wheel = 0;
        for k in 0..n {
            if contract.is_wheel[k] {
                entries.push((vel_at + k, k, (1.0 / (vel_scale * contract.scale[k])) as f32));
            } else {
                entries.push((pos_at + non_wheel, k, (1.0 / (pos_scale * contract.scale[k])) as f32));
                non_wheel += 1;
            }
        }
        Ok(Self { entries, obs_dim: offset, act_dim: n })
    }

    /// The hold actions of `n` raw observations (`n * obs_dim`), `n * act_dim` values.
    pub fn apply(&self, raw: &[f32], n: usize) -> Vec<f32> {
        let mut out = vec![0.0f32; n * self.act_dim];
        for i in 0..n {
            let (o, a) = (&raw[i * self.obs_dim..(i + 1) * self.obs_dim], &mut out[i * self.act_dim..(i + 1) * self.act_dim]);
            for &(j, k, c) in &self.entries {
                a[k] += c * o[j];
            }
        }
        out
    }

    /// The map as a dense `[obs_dim x act_dim]` matrix, row-major (the exported `MatMul`).
    pub fn dense(&self) -> Vec<f32> {
        let mut w = vec![0.0f32; self.obs_dim * self.act_dim];
        for &(j, k, c) in &self.entries {
            w[j * self.act_dim + k] += c;
        }
        w
    }
}

/// The term's name as the deploy TOML spells it.
fn term_name(k: ObsKind) -> String {
    serde_json::to_string(&k).map(|s| s.trim_matches('"').to_string()).unwrap_or_else(|_| format!("{k:?}"))
}

/// `mu += hold`, element by element (nothing when `hold` is empty: no residual head).
pub fn add_hold(mu: &mut [f32], hold: &[f32]) {
    if !hold.is_empty() {
        mu.iter_mut().zip(hold).for_each(|(m, h)| *m += h);
    }
}

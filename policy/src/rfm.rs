//! The seed's Reward Fusion Module (Section IV), one function per equation, and the per-step
//! reward with its state (cumulative error, previous actions and torques, last potential).
//!
//! Equations (the seed's numbering in words):
//! - tracking terms `r_ep = exp(-d_p / sigma)`, `r_eo = exp(-d_theta / sigma_s)` ([`r_ep`], [`r_eo`]);
//! - micro enhancement `r* = r + r^M`, `M > 1` ([`micro_enhance`]);
//! - reward prioritisation by multiplication `reg + reg (r*_ep + r_ep r*_eo)` ([`prioritise`]);
//! - SE(3) distance `eps = a1 ||log(R* R')||_F + a2 ||P* - P||` ([`se3_distance`]);
//! - cumulative error `e_cb,t = e_cb,t-1 + kappa eps_t`, `kappa = 1 - D(eps_ref)`,
//!   `r_cb = min(e_cb, 20)` ([`cumulative_error`], [`r_cb`]);
//! - reference `eps_ref = max(eps_0 - v t, 0)` (`wqm_models::EpsRefSchedule`) and phase
//!   `D(x; mu, l) = 1 / (1 + exp(-5 (x - mu) / l))` with `mu = l = 2 l_a` (`wqm_models::PhaseVariable`);
//! - displacement `e_ref = max(|eps_ref - eps| - gamma, 0)`, `r_dw = exp(-e_ref / sigma_s)` ([`r_dw`];
//!   its scale may be set apart from `r_eo`'s: [`RfmSettings::dw_sigma`]);
//! - potential-based shaping (Jeon et al. 2023, after Ng et al. 1999)
//!   `r_pb = gamma_pb Phi(s') - Phi(s)` with `Phi = -eps` ([`r_pb`]);
//! - groups `r_mani = reg_m + reg_m (r*_ep + r_ep r*_eo) + r_pb - r_cb + r_ac`,
//!   `r_loco = reg_l + reg_l r_dw - w_sa r_sa`, and the basic terms of the seed's table
//!   ([`r_mani`], [`r_loco`], [`BasicTerms`]);
//! - fusion `r_t = (1 - D) r_mani + D r_loco + r_basic` ([`fuse`]);
//! - our pace term of the locomotion group, off by default ([`r_pace`], [`RfmSettings::pace_weight`]);
//! - our hold factor of the manipulation regularisation, off by default ([`regularisation_hold`]);
//! - our facing factor of the manipulation regularisation, off by default ([`regularisation_face`],
//!   with the bearing of [`target_bearing`]).
//!
//! What the seed leaves open is a setting here with the choice documented on its field
//! ([`RfmSettings`]): sigma, sigma_s, M, gamma, a1, a2, the potential's discount, and the two
//! regularisation rewards the seed omits (ours: [`regularisation_mani`], [`regularisation_loco`]).
//! The seed's ablations are [`Fusion`] variants with the seed's weights.

use serde::{Deserialize, Serialize};
use wqm_models::PhaseVariable;

/// `r_ep = exp(-d_p / sigma)`, in (0, 1].
pub fn r_ep(d_p: f64, sigma: f64) -> f64 {
    (-d_p / sigma).exp()
}

/// `r_eo = exp(-d_theta / sigma_s)`, in (0, 1].
pub fn r_eo(d_theta: f64, sigma_s: f64) -> f64 {
    (-d_theta / sigma_s).exp()
}

/// Micro enhancement `r* = r + r^M` (`M > 1`): a steeper reward near `r = 1` only.
pub fn micro_enhance(r: f64, m: f64) -> f64 {
    r + r.powf(m)
}

/// Reward prioritisation `reg + reg (r_ep* + r_ep r_eo*)`: orientation counts only once the
/// position term is large, and tracking only once the regularisation is.
pub fn prioritise(reg: f64, r_ep_star: f64, r_ep: f64, r_eo_star: f64) -> f64 {
    reg + reg * (r_ep_star + r_ep * r_eo_star)
}

/// The SE(3) distance `a1 ||log(R* R')||_F + a2 d_p` from the Frobenius norm of the log.
pub fn se3_distance(log_frobenius: f64, d_p: f64, a1: f64, a2: f64) -> f64 {
    a1 * log_frobenius + a2 * d_p
}

/// One step of the cumulative error `e_t = min(e_{t-1} + kappa eps_t, clip)`.
pub fn cumulative_error(previous: f64, kappa: f64, eps: f64, clip: f64) -> f64 {
    (previous + kappa * eps).min(clip)
}

/// `r_cb = min(e_cb, clip)` (entered with a minus sign in `r_mani`).
pub fn r_cb(e_cb: f64, clip: f64) -> f64 {
    e_cb.min(clip)
}

/// Displacement reward: `e_ref = max(|eps_ref - eps| - gamma, 0)`, `r_dw = exp(-e_ref / sigma_s)`.
pub fn r_dw(eps_ref: f64, eps: f64, gamma: f64, sigma_s: f64) -> f64 {
    let e = ((eps_ref - eps).abs() - gamma).max(0.0);
    (-e / sigma_s).exp()
}

/// Pace of the locomotion phase: the share `p = (eps_prev - eps) / (eps_ref_prev - eps_ref)` of the
/// reference's progress that this step made, paid as `r_pace = exp(-(1 - p)^2 / sigma^2)`; 0 while
/// the reference does not move (at or before its first step, and once `eps_ref = 0`). It does not
/// depend on the lag: a policy behind the reference still earns it for closing at the
/// reference's rate, where `r_dw` pays nothing beyond the release.
pub fn r_pace(eps_previous: f64, eps: f64, eps_ref_previous: f64, eps_ref: f64, sigma: f64) -> f64 {
    let step = eps_ref_previous - eps_ref;
    if step.is_nan() || step <= 0.0 {
        return 0.0;
    }
    let p = (eps_previous - eps) / step;
    let r = (-(1.0 - p).powi(2) / (sigma * sigma)).exp();
    if r.is_finite() {
        r
    } else {
        0.0
    }
}

/// Potential-based shaping with `Phi(s) = -eps(s)`: `gamma_pb Phi(s') - Phi(s)`.
pub fn r_pb(eps_previous: f64, eps: f64, gamma_pb: f64) -> f64 {
    gamma_pb * (-eps) - (-eps_previous)
}

/// Our manipulation regularisation (the seed omits its own): the trunk may bend for the arm,
/// so it rewards a calm trunk and wheels near their nominal stance,
/// `exp(-|w_base|^2 / s_w) exp(-nominal_dev / s_nd)`, in (0, 1].
pub fn regularisation_mani(base_angular_velocity_sq: f64, nominal_dev_m: f64, s: &RfmSettings) -> f64 {
    (-base_angular_velocity_sq / s.reg_angular_velocity_sq).exp() * (-nominal_dev_m / s.reg_nominal_dev_m).exp()
}

/// Our hold factor of the manipulation regularisation (off unless `hold_velocity_sq` is set): a
/// trunk that stays put once the EE is at the target, `exp(-g |v_xy|^2 / s_v)` with the gate
/// `g = exp(-d_p / hold_sigma_m)`, so that driving toward a target far away costs nothing and a
/// drift of the trunk away from a target already reached costs at once, in (0, 1].
pub fn regularisation_hold(d_p: f64, base_linear_velocity_xy_sq: f64, s: &RfmSettings) -> f64 {
    match s.hold_velocity_sq {
        Some(s_v) => (-(-d_p / s.hold_sigma_m).exp() * base_linear_velocity_xy_sq / s_v).exp(),
        None => 1.0,
    }
}

/// The target's bearing from the trunk's heading, rad in `[-pi, pi]`: the angle in the world's
/// horizontal plane from the trunk's x axis to the line from the trunk's origin to the target,
/// positive to the left. 0 where either is vertical or the target is above the origin.
pub fn target_bearing(world_from_base_rotation: &nalgebra::Matrix3<f64>, base_position: &nalgebra::Vector3<f64>, target_position: &nalgebra::Vector3<f64>) -> f64 {
    let h = world_from_base_rotation.column(0);
    let d = target_position - base_position;
    let (cross, dot) = (h.x * d.y - h.y * d.x, h.x * d.x + h.y * d.y);
    if (cross == 0.0 && dot == 0.0) || !(cross.is_finite() && dot.is_finite()) {
        return 0.0;
    }
    cross.atan2(dot)
}

/// Our facing factor of the manipulation regularisation (off unless `face_bearing_sq` is set): a
/// trunk that faces the target, `exp(-max(|b| - b_0, 0)^2 / s_b)` with `b` the target's bearing
/// ([`target_bearing`]) and `b_0 = face_dead_zone_rad`, in (0, 1]. A target within the dead zone
/// costs nothing; one beside or behind the trunk, which the arm reaches only across the narrow
/// side of the support, costs the whole manipulation group a share that grows with the bearing,
/// so that the turn toward it pays until it is in front.
pub fn regularisation_face(bearing_rad: f64, s: &RfmSettings) -> f64 {
    match s.face_bearing_sq {
        // A non-finite bearing counts as within the dead zone (`max` drops the NaN); `s_b` is
        // validated finite and positive, so the factor stays in [0, 1].
        Some(s_b) => {
            let e = (bearing_rad.abs() - s.face_dead_zone_rad).max(0.0);
            (-e * e / s_b).exp()
        }
        None => 1.0,
    }
}

/// The smallest wheel's share of the mean normal load, `min_i f_i / mean_i f_i` of the wheels'
/// ground normal forces `f_i` (N), in `[0, 1]`: 1 when the load is even, 0 when a wheel carries
/// nothing (the support is on its tipping edge). 0 where the total load is not positive or a
/// force is not finite (airborne, or a bad reading); 1 for no wheels.
pub fn wheel_load_share(normal_forces_n: impl IntoIterator<Item = f64>) -> f64 {
    // One pass, no allocation: the count, the sum and the smallest force.
    let (mut n, mut sum, mut min) = (0usize, 0.0, f64::INFINITY);
    for f in normal_forces_n {
        if !f.is_finite() {
            return 0.0;
        }
        n += 1;
        sum += f;
        min = min.min(f);
    }
    if n == 0 {
        return 1.0;
    }
    let mean = sum / n as f64;
    if mean <= 0.0 {
        return 0.0;
    }
    (min / mean).max(0.0)
}

/// Our support factor of the manipulation regularisation (off unless `support_load_sq` is set):
/// a support that keeps every wheel loaded, `exp(-max(w_0 - w, 0)^2 / s_w)` with `w` the smallest
/// wheel's share of the mean load ([`wheel_load_share`]) and `w_0 = support_load_share`, in
/// (0, 1]. A wheel that unloads is the first sign of a tip over its neighbours' edge (an arm
/// held out across the narrow side of the support), one to two seconds before the fall.
pub fn regularisation_support(load_share: f64, s: &RfmSettings) -> f64 {
    match s.support_load_sq {
        Some(s_w) => {
            // A NaN share counts as even (`max` drops the NaN); `wheel_load_share` gives none.
            let e = (s.support_load_share - load_share).max(0.0);
            (-e * e / s_w).exp()
        }
        None => 1.0,
    }
}

/// Our locomotion regularisation (the seed omits its own): a level trunk while driving,
/// `exp(-(g_x^2 + g_y^2) / s_tilt)` with `g` the projected gravity, in (0, 1].
pub fn regularisation_loco(projected_gravity_xy_sq: f64, s: &RfmSettings) -> f64 {
    (-projected_gravity_xy_sq / s.reg_tilt_sq).exp()
}

/// The manipulation group `reg + reg (r*_ep + r_ep r*_eo) + r_pb - r_cb + r_ac`.
pub fn r_mani(reg: f64, r_ep_star: f64, r_ep: f64, r_eo_star: f64, r_pb: f64, r_cb: f64, r_ac: f64) -> f64 {
    prioritise(reg, r_ep_star, r_ep, r_eo_star) + r_pb - r_cb + r_ac
}

/// The locomotion group `reg + reg r_dw - w_sa r_sa`.
pub fn r_loco(reg: f64, r_dw: f64, static_arm_weight: f64, r_sa: f64) -> f64 {
    reg + reg * r_dw - static_arm_weight * r_sa
}

/// Loco-mani fusion `(1 - D) r_mani + D r_loco + r_basic`.
pub fn fuse(d: f64, r_mani: f64, r_loco: f64, r_basic: f64) -> f64 {
    (1.0 - d) * r_mani + d * r_loco + r_basic
}

/// The basic terms of the seed's table (values before weighting) and their weighted sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BasicTerms {
    /// `|a_{t-1} - a_t|^2`.
    pub action_rate: f64,
    /// `|a_{t-2} - 2 a_{t-1} + a_t|^2`.
    pub action_smoothness: f64,
    /// 1 if a non-wheel body touches the ground.
    pub collision: f64,
    /// 1 while alive.
    pub alive: f64,
    /// `sum |tau qdot| Omega_p` (W, joint weights 1).
    pub power: f64,
    /// `sum tau^2 Omega_tau`.
    pub torque: f64,
    /// `sum |tau_t - tau_{t-1}| / tau_limit`.
    pub torque_rate: f64,
}

impl BasicTerms {
    /// `r_basic`: the weighted sum with the seed's weights in `w`.
    pub fn weighted(&self, w: &BasicWeights) -> f64 {
        w.action_rate * self.action_rate
            + w.action_smoothness * self.action_smoothness
            + w.collision * self.collision
            + w.alive * self.alive
            + w.power * self.power
            + w.torque * self.torque
            + w.torque_rate * self.torque_rate
    }
}

/// Weights of the basic terms (the seed's table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BasicWeights {
    /// Action rate (default -0.003).
    pub action_rate: f64,
    /// Action smoothness (default -0.001).
    pub action_smoothness: f64,
    /// Collision (default -5).
    pub collision: f64,
    /// Alive (default 2.0).
    pub alive: f64,
    /// Weighted power (default -3.3e-4).
    pub power: f64,
    /// Weighted torque (default -4e-5).
    pub torque: f64,
    /// Relative torque rate (default -0.1).
    pub torque_rate: f64,
}

impl Default for BasicWeights {
    fn default() -> Self {
        Self { action_rate: -0.003, action_smoothness: -0.001, collision: -5.0, alive: 2.0, power: -3.3e-4, torque: -4e-5, torque_rate: -0.1 }
    }
}

/// How the groups are fused: the RFM, or one of the seed's ablations with its weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fusion {
    /// The full RFM.
    Rfm,
    /// "RFM w/o loco-mani fusion": `w1 r_mani + w2 r_loco + w3 r_basic` (seed: 1.2, 0.4, 1.0).
    NoLocoManiFusion {
        /// `[w1, w2, w3]`.
        weights: [f64; 3],
    },
    /// "RFM w/o reward prioritisation": `r_mani = w1 r*_ep + w2 r*_eo + w3 r_pb + w4 r_cb +
    /// w5 reg + w6 r_ac` (seed: 2.0, 3.0, 3, -0.6, 3.0, 1.5).
    NoPrioritisation {
        /// `[w1, ..., w6]`.
        weights: [f64; 6],
    },
    /// "RFM w/o enhancement": `r_mani = reg + reg (2 r_ep + 2 r_ep r_eo) + r_pb + r_ac` (no
    /// micro enhancement, no cumulative penalty).
    NoEnhancement,
    /// "Standard PPO w/o RFM": `r_mani = w1 reg + w2 r_ep + w3 r_eo + w4 r_pb + w5 r_ac`,
    /// `r_t = w6 r_mani + w7 r_loco + w8 r_basic` (seed: 1.0, 2.0, 3.0, 3.0, 1.0, 1.2, 0.5, 1.0).
    NoRfm {
        /// `[w1, ..., w8]`.
        weights: [f64; 8],
    },
}

impl Fusion {
    /// The ablation by its seed name with the seed's weights: `rfm`, `no_loco_mani_fusion`,
    /// `no_prioritisation`, `no_enhancement`, `no_rfm`.
    pub fn seed(name: &str) -> Option<Self> {
        Some(match name {
            "rfm" => Self::Rfm,
            "no_loco_mani_fusion" => Self::NoLocoManiFusion { weights: [1.2, 0.4, 1.0] },
            "no_prioritisation" => Self::NoPrioritisation { weights: [2.0, 3.0, 3.0, -0.6, 3.0, 1.5] },
            "no_enhancement" => Self::NoEnhancement,
            "no_rfm" => Self::NoRfm { weights: [1.0, 2.0, 3.0, 3.0, 1.0, 1.2, 0.5, 1.0] },
            _ => return None,
        })
    }
}

/// RFM settings; the seed's values where it gives them, documented choices where it does not.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RfmSettings {
    /// `sigma` of `r_ep`, m (default 0.25: the value of the seed's Fig. 4).
    pub sigma_m: f64,
    /// `sigma_s` of `r_eo` and `r_dw` (default 0.5: `r_eo = 0.82` at the seed's 0.1 rad threshold).
    pub sigma_s: f64,
    /// Micro enhancement power `M > 1` (default 10: doubles the gradient within ~2 cm only).
    pub micro_m: f64,
    /// Release `gamma` of `r_dw` (default 0.3 SE(3) units).
    pub release_gamma: f64,
    /// `a1` on `||log(R* R')||_F` (default `1/sqrt(2)`, so that `eps` equals the comparison's
    /// SE(3) distance `d_theta + 2 d_p` and the `eps_ref` every controller is commanded with).
    pub a1: f64,
    /// `a2` on `d_p` (default 2).
    pub a2: f64,
    /// Clip of the cumulative error and of `r_cb` (the seed: 20).
    pub cumulative_clip: f64,
    /// Discount of the potential-based term (default 0.99, PPO's gamma).
    pub potential_gamma: f64,
    /// Static-arm weight `w_sa` (the seed: 0.15, entered as `-0.15 r_sa`).
    pub static_arm_weight: f64,
    /// Phase `mu` in arm spans (the seed: 2).
    pub mu_arm_spans: f64,
    /// Phase `l` in arm spans (the seed: 2).
    pub l_arm_spans: f64,
    /// Scale of `|w_base|^2` in our manipulation regularisation, rad^2/s^2 (default 1).
    pub reg_angular_velocity_sq: f64,
    /// Scale of the nominal deviation in our manipulation regularisation, m (default 0.5).
    pub reg_nominal_dev_m: f64,
    /// Scale of the squared trunk tilt in our locomotion regularisation (default 0.05).
    pub reg_tilt_sq: f64,
    /// Scale of the trunk's squared horizontal velocity in the hold factor of the manipulation
    /// regularisation ([`regularisation_hold`]), m^2/s^2 (default none: no hold factor, the
    /// regularisation of the bundled chain).
    pub hold_velocity_sq: Option<f64>,
    /// Distance scale of the hold factor's gate `exp(-d_p / hold_sigma_m)`, m (default 0.05).
    pub hold_sigma_m: f64,
    /// Scale of the squared bearing beyond the dead zone in the facing factor of the
    /// manipulation regularisation ([`regularisation_face`]), rad^2 (default none: no facing
    /// factor; the bundled policy's fourth phase sets 1).
    pub face_bearing_sq: Option<f64>,
    /// Dead zone of the facing factor, rad (default 0.5, about 29 degrees: within it the
    /// target's bearing costs nothing).
    pub face_dead_zone_rad: f64,
    /// Scale of the squared load-share deficit in the support factor of the manipulation
    /// regularisation ([`regularisation_support`]; default none: no support factor).
    pub support_load_sq: Option<f64>,
    /// The smallest wheel's share of the mean load at and above which the support factor costs
    /// nothing (default 0.3).
    pub support_load_share: f64,
    /// Scale of the displacement in `r_dw = exp(-e_ref / dw_sigma)`, SE(3) units (default none:
    /// `sigma_s`, as the seed writes it). With `sigma_s = 0.5` a policy that lags the reference
    /// by 2 units beyond the release earns `e^-4` of it; a wider scale pays more at any lag and
    /// keeps a slope there (tried on far targets, it did not make the loco phase faster:
    /// `models/policies/README.md`).
    pub dw_sigma: Option<f64>,
    /// Weight of our pace term in the locomotion group, `r_loco = reg_l + reg_l r_dw +
    /// pace_weight reg_l r_pace - w_sa r_sa` ([`r_pace`]; default 0: the seed's group). The
    /// seed's terms pay nothing for the approach of a policy that lags the reference beyond the
    /// release, and the tracking terms that do are seconds away, past PPO's horizon (tried at
    /// 1 and 3 on far targets, beside and in place of `reg_l`, it did not make the loco phase
    /// faster: `models/policies/README.md`).
    pub pace_weight: f64,
    /// Width `sigma` of the pace term in shares of the reference's progress (default 0.5: half
    /// the reference's rate, or one and a half times it, earns `e^-1`).
    pub pace_sigma: f64,
    /// The pace term in place of the group's `reg_l` alone, `r_loco = pace_weight reg_l r_pace +
    /// reg_l r_dw - w_sa r_sa` (default false: beside it). An upright robot is then paid in the
    /// loco phase only as it keeps the reference's pace.
    pub pace_in_place: bool,
    /// Basic-term weights (the seed's table).
    pub basic: BasicWeights,
    /// Fusion or ablation (default the RFM).
    pub fusion: Fusion,
}

impl Default for RfmSettings {
    fn default() -> Self {
        Self {
            sigma_m: 0.25,
            sigma_s: 0.5,
            micro_m: 10.0,
            release_gamma: 0.3,
            a1: std::f64::consts::FRAC_1_SQRT_2,
            a2: 2.0,
            cumulative_clip: 20.0,
            potential_gamma: 0.99,
            static_arm_weight: 0.15,
            mu_arm_spans: 2.0,
            l_arm_spans: 2.0,
            reg_angular_velocity_sq: 1.0,
            reg_nominal_dev_m: 0.5,
            reg_tilt_sq: 0.05,
            hold_velocity_sq: None,
            hold_sigma_m: 0.05,
            face_bearing_sq: None,
            face_dead_zone_rad: 0.5,
            support_load_sq: None,
            support_load_share: 0.3,
            dw_sigma: None,
            pace_weight: 0.0,
            pace_sigma: 0.5,
            pace_in_place: false,
            basic: BasicWeights::default(),
            fusion: Fusion::Rfm,
        }
    }
}

impl RfmSettings {
    /// Checks every field; the message names the field and the expected range.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("sigma_m", self.sigma_m),
            ("sigma_s", self.sigma_s),
            ("cumulative_clip", self.cumulative_clip),
            ("mu_arm_spans", self.mu_arm_spans),
            ("l_arm_spans", self.l_arm_spans),
            ("reg_angular_velocity_sq", self.reg_angular_velocity_sq),
            ("reg_nominal_dev_m", self.reg_nominal_dev_m),
            ("reg_tilt_sq", self.reg_tilt_sq),
            ("hold_sigma_m", self.hold_sigma_m),
            ("hold_velocity_sq", self.hold_velocity_sq.unwrap_or(1.0)),
            ("face_bearing_sq", self.face_bearing_sq.unwrap_or(1.0)),
            ("support_load_sq", self.support_load_sq.unwrap_or(1.0)),
            ("dw_sigma", self.dw_sigma.unwrap_or(1.0)),
            ("pace_sigma", self.pace_sigma),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("rfm.{name} = {v}: expected a finite value > 0"));
            }
        }
        if !(self.micro_m.is_finite() && self.micro_m > 1.0) {
            return Err(format!("rfm.micro_m = {}: expected M > 1 (the seed's micro enhancement)", self.micro_m));
        }
        for (name, v) in [("release_gamma", self.release_gamma), ("a1", self.a1), ("a2", self.a2), ("static_arm_weight", self.static_arm_weight), ("pace_weight", self.pace_weight)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("rfm.{name} = {v}: expected a finite value >= 0"));
            }
        }
        if !(0.0..std::f64::consts::PI).contains(&self.face_dead_zone_rad) {
            return Err(format!("rfm.face_dead_zone_rad = {}: expected a value in [0, pi)", self.face_dead_zone_rad));
        }
        if !(0.0..=1.0).contains(&self.support_load_share) {
            return Err(format!("rfm.support_load_share = {}: expected a share of the mean load in [0, 1]", self.support_load_share));
        }
        if !(0.0..=1.0).contains(&self.potential_gamma) {
            return Err(format!("rfm.potential_gamma = {}: expected a value in [0, 1]", self.potential_gamma));
        }
        Ok(())
    }
}

/// What one step of the reward needs.
#[derive(Clone, Copy, Debug)]
pub struct RfmInput<'a> {
    /// EE position error `d_p`, m.
    pub d_p: f64,
    /// `||log(R* R')||_F` (the seed's `d_theta`).
    pub d_theta_frobenius: f64,
    /// `eps_ref` of the command.
    pub eps_ref: f64,
    /// Every wheel on the ground.
    pub all_wheels_contact: bool,
    /// A non-wheel body touches the ground.
    pub collision: bool,
    /// Not terminated.
    pub alive: bool,
    /// Arm joint positions and their static (stow) pose, rad.
    pub arm_q: &'a [f64],
    /// Static arm pose `q_sa`, rad.
    pub arm_q_static: &'a [f64],
    /// Policy action `a_t` (`None` for controllers without actions: no action terms).
    pub action: Option<&'a [f64]>,
    /// Joint torques, N m.
    pub tau: &'a [f64],
    /// Joint velocities, rad/s.
    pub qdot: &'a [f64],
    /// Torque limits, N m.
    pub tau_limit: &'a [f64],
    /// `|w_base|^2`, rad^2/s^2.
    pub base_angular_velocity_sq: f64,
    /// `v_x^2 + v_y^2` of the base's linear velocity in the base frame, m^2/s^2.
    pub base_linear_velocity_xy_sq: f64,
    /// `g_x^2 + g_y^2` of the projected gravity.
    pub projected_gravity_xy_sq: f64,
    /// Nominal deviation of the wheels, m.
    pub nominal_dev_m: f64,
    /// The target's bearing from the trunk's heading, rad ([`target_bearing`]; used only by the
    /// facing factor).
    pub target_bearing_rad: f64,
    /// The smallest wheel's share of the mean normal load ([`wheel_load_share`]; used only by
    /// the support factor).
    pub wheel_load_share: f64,
}

/// Every term of one step (for the training log and the comparison).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RfmTerms {
    /// `eps_t`.
    pub eps: f64,
    /// `D(eps_ref)`.
    pub d: f64,
    /// `r_ep`.
    pub r_ep: f64,
    /// `r_eo`.
    pub r_eo: f64,
    /// `r_ep*`.
    pub r_ep_star: f64,
    /// `r_eo*`.
    pub r_eo_star: f64,
    /// Cumulative error after this step.
    pub e_cb: f64,
    /// `r_cb`.
    pub r_cb: f64,
    /// `r_pb`.
    pub r_pb: f64,
    /// `r_ac`.
    pub r_ac: f64,
    /// `r_dw`.
    pub r_dw: f64,
    /// `r_pace` (computed whatever its weight).
    pub r_pace: f64,
    /// `r_sa = sum |q - q_sa|` over the arm.
    pub r_sa: f64,
    /// Manipulation regularisation.
    pub reg_mani: f64,
    /// Locomotion regularisation.
    pub reg_loco: f64,
    /// The basic terms before weighting.
    pub basic: BasicTerms,
    /// `r_mani`.
    pub r_mani: f64,
    /// `r_loco`.
    pub r_loco: f64,
    /// `r_basic`.
    pub r_basic: f64,
    /// The reward `r_t`.
    pub total: f64,
}

/// The reward of one episode, step by step (holds the cumulative error and the histories).
#[derive(Clone, Debug)]
pub struct Rfm {
    settings: RfmSettings,
    phase: PhaseVariable,
    e_cb: f64,
    eps_previous: Option<f64>,
    eps_ref_previous: Option<f64>,
    actions: [Vec<f64>; 2],
    actions_seen: usize,
    tau_previous: Vec<f64>,
}

impl Rfm {
    /// A reward for a robot of arm span `arm_span_m`.
    pub fn new(settings: RfmSettings, arm_span_m: f64) -> Result<Self, String> {
        settings.validate()?;
        let phase = PhaseVariable { mu: settings.mu_arm_spans * arm_span_m, l: settings.l_arm_spans * arm_span_m };
        Ok(Self { settings, phase, e_cb: 0.0, eps_previous: None, eps_ref_previous: None, actions: [Vec::new(), Vec::new()], actions_seen: 0, tau_previous: Vec::new() })
    }

    /// The settings.
    pub fn settings(&self) -> &RfmSettings {
        &self.settings
    }

    /// Starts a new episode (or a new target: the cumulative error restarts with it).
    pub fn reset(&mut self) {
        self.e_cb = 0.0;
        self.eps_previous = None;
        self.eps_ref_previous = None;
        self.actions_seen = 0;
        self.tau_previous.clear();
    }

    /// The cumulative error `e_cb` (the critic's privileged input).
    pub fn cumulative(&self) -> f64 {
        self.e_cb
    }

    /// The reward of one step, with every term.
    pub fn step(&mut self, x: &RfmInput<'_>) -> RfmTerms {
        let s = &self.settings;
        let mut t = RfmTerms { eps: se3_distance(x.d_theta_frobenius, x.d_p, s.a1, s.a2), d: self.phase.d(x.eps_ref), ..Default::default() };
        t.r_ep = r_ep(x.d_p, s.sigma_m);
        t.r_eo = r_eo(x.d_theta_frobenius, s.sigma_s);
        t.r_ep_star = micro_enhance(t.r_ep, s.micro_m);
        t.r_eo_star = micro_enhance(t.r_eo, s.micro_m);
        self.e_cb = cumulative_error(self.e_cb, 1.0 - t.d, t.eps, s.cumulative_clip);
        t.e_cb = self.e_cb;
        t.r_cb = r_cb(self.e_cb, s.cumulative_clip);
        t.r_pb = self.eps_previous.map_or(0.0, |e| r_pb(e, t.eps, s.potential_gamma));
        t.r_pace = match (self.eps_previous, self.eps_ref_previous) {
            (Some(e), Some(r)) => r_pace(e, t.eps, r, x.eps_ref, s.pace_sigma),
            _ => 0.0,
        };
        self.eps_previous = Some(t.eps);
        self.eps_ref_previous = Some(x.eps_ref);
        t.r_ac = f64::from(u8::from(x.all_wheels_contact));
        t.r_dw = r_dw(x.eps_ref, t.eps, s.release_gamma, s.dw_sigma.unwrap_or(s.sigma_s));
        t.r_sa = x.arm_q.iter().zip(x.arm_q_static).map(|(q, q0)| (q - q0).abs()).sum();
        t.reg_mani = regularisation_mani(x.base_angular_velocity_sq, x.nominal_dev_m, s)
            * regularisation_hold(x.d_p, x.base_linear_velocity_xy_sq, s)
            * regularisation_face(x.target_bearing_rad, s)
            * regularisation_support(x.wheel_load_share, s);
        t.reg_loco = regularisation_loco(x.projected_gravity_xy_sq, s);

        let b = &mut t.basic;
        if let Some(a) = x.action {
            if self.actions_seen >= 1 {
                b.action_rate = a.iter().zip(&self.actions[0]).map(|(x, y)| (y - x).powi(2)).sum();
            }
            if self.actions_seen >= 2 {
                b.action_smoothness = a.iter().zip(&self.actions[0]).zip(&self.actions[1]).map(|((x, y), z)| (z - 2.0 * y + x).powi(2)).sum();
            }
            self.actions.swap(0, 1);
            self.actions[0].clear();
            self.actions[0].extend_from_slice(a);
            self.actions_seen += 1;
        }
        b.collision = f64::from(u8::from(x.collision));
        b.alive = f64::from(u8::from(x.alive));
        b.power = x.tau.iter().zip(x.qdot).map(|(t, w)| (t * w).abs()).sum();
        b.torque = x.tau.iter().map(|t| t * t).sum();
        if self.tau_previous.len() == x.tau.len() {
            b.torque_rate = x.tau.iter().zip(&self.tau_previous).zip(x.tau_limit).map(|((a, b), l)| (a - b).abs() / l).sum();
        }
        self.tau_previous.clear();
        self.tau_previous.extend_from_slice(x.tau);
        t.r_basic = t.basic.weighted(&s.basic);

        let (mani, loco) = (t.reg_mani, t.reg_loco);
        t.r_loco = r_loco(loco, t.r_dw, s.static_arm_weight, t.r_sa) + s.pace_weight * loco * t.r_pace;
        if s.pace_in_place {
            t.r_loco -= loco;
        }
        t.r_mani = match &s.fusion {
            Fusion::Rfm | Fusion::NoLocoManiFusion { .. } => r_mani(mani, t.r_ep_star, t.r_ep, t.r_eo_star, t.r_pb, t.r_cb, t.r_ac),
            Fusion::NoPrioritisation { weights: w } => {
                w[0] * t.r_ep_star + w[1] * t.r_eo_star + w[2] * t.r_pb + w[3] * t.r_cb + w[4] * mani + w[5] * t.r_ac
            }
            Fusion::NoEnhancement => mani + mani * (2.0 * t.r_ep + 2.0 * t.r_ep * t.r_eo) + t.r_pb + t.r_ac,
            Fusion::NoRfm { weights: w } => w[0] * mani + w[1] * t.r_ep + w[2] * t.r_eo + w[3] * t.r_pb + w[4] * t.r_ac,
        };
        t.total = match &s.fusion {
            Fusion::NoLocoManiFusion { weights: w } => w[0] * t.r_mani + w[1] * t.r_loco + w[2] * t.r_basic,
            Fusion::NoRfm { weights: w } => w[5] * t.r_mani + w[6] * t.r_loco + w[7] * t.r_basic,
            _ => fuse(t.d, t.r_mani, t.r_loco, t.r_basic),
        };
        t
    }
}

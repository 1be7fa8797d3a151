//! The controller interface shared by the whole-body QP controllers and the learned policies, so
//! that the comparison drives either without knowing which.

use nalgebra::DVector;

use crate::spatial::SE3;

/// What the controller measures at a call (robot side: the state estimator's output).
#[derive(Clone, Copy, Debug)]
pub struct Measurement<'a> {
    /// Time, s.
    pub t_s: f64,
    /// Configuration, Pinocchio free-flyer layout (nq).
    pub q: &'a DVector<f64>,
    /// Velocity, Pinocchio free-flyer layout (nv).
    pub v: &'a DVector<f64>,
    /// Per wheel (wheel group order): in contact with the ground.
    pub wheel_contact: &'a [bool],
}

/// The task: a 6D EE target fixed in the world and the seed's SE(3) distance reference.
#[derive(Clone, Copy, Debug)]
pub struct EeCommand {
    /// Target pose of the EE frame in the world.
    pub world_from_target: SE3,
    /// `eps_ref = max(eps_0 - v t, 0)`, the seed's reference of the SE(3) distance.
    pub eps_ref: f64,
}

/// The seed's schedule `eps_ref(t) = max(eps_0 - v t, 0)` (Section IV).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpsRefSchedule {
    /// SE(3) distance at the start, `a1 d_theta + a2 d_p`.
    pub eps_0: f64,
    /// Reference speed `v`, 1/s.
    pub speed: f64,
}

impl EpsRefSchedule {
    /// `eps_ref` at time `t_s` since the target was set.
    pub fn at(&self, t_s: f64) -> f64 {
        (self.eps_0 - self.speed * t_s).max(0.0)
    }
}

/// How a control call went.
#[derive(Clone, Debug, PartialEq)]
pub enum ControlStatus {
    /// Torques computed normally.
    Ok,
    /// Torques from the defined fallback (held targets, damping, ...), with the reason.
    Fallback(String),
}

/// A whole-body controller: called at the physics (or control) rate, it writes 22 joint torques
/// in model joint order that are finite and within the effort limits.
pub trait Controller {
    /// A short name for tables and CSV (`hqp`, `wqp`, `rfm`, ...).
    fn name(&self) -> &str;
    /// Forgets all internal state (history, last action, warm starts) and starts from `m`.
    fn reset(&mut self, m: &Measurement<'_>);
    /// Torques for this call into `tau` (one per joint, model order).
    fn control(&mut self, m: &Measurement<'_>, command: &EeCommand, tau: &mut [f64]) -> ControlStatus;
}

/// The seed's phase variable `D(x; mu, l) = 1 / (1 + exp(-5 (x - mu) / l))` (Section IV, the
/// sigmoid of the loco-mani fusion), evaluated at `x = eps_ref`: near 1 far from the target
/// (locomotion), near 0 close to it (manipulation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseVariable {
    /// Middle value `mu` of the sigmoid (SE(3) distance units).
    pub mu: f64,
    /// Slope length `l` of the sigmoid (SE(3) distance units).
    pub l: f64,
}

impl PhaseVariable {
    /// The seed's recommendation for arm span `l_a`: `mu = 2 l_a`, `l = 2 l_a`.
    pub fn from_arm_span(arm_span_m: f64) -> Self {
        Self { mu: 2.0 * arm_span_m, l: 2.0 * arm_span_m }
    }

    /// `D(eps_ref)`, in (0, 1).
    pub fn d(&self, eps_ref: f64) -> f64 {
        1.0 / (1.0 + (-5.0 * (eps_ref - self.mu) / self.l).exp())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_variable_is_one_half_at_mu_and_follows_the_seeds_sigmoid() {
        let d = PhaseVariable::from_arm_span(0.65);
        assert_eq!(d.mu, 1.3);
        assert!((d.d(1.3) - 0.5).abs() < 1e-15);
        // D(mu + l) = 1 / (1 + e^-5)
        assert!((d.d(2.6) - 1.0 / (1.0 + (-5.0f64).exp())).abs() < 1e-15);
        assert!(d.d(0.0) < 0.01 && d.d(10.0) > 0.999);
    }

    #[test]
    fn eps_ref_decreases_at_the_reference_speed_and_stops_at_zero() {
        let s = EpsRefSchedule { eps_0: 1.0, speed: 0.5 };
        assert_eq!(s.at(0.0), 1.0);
        assert!((s.at(1.0) - 0.5).abs() < 1e-15);
        assert_eq!(s.at(3.0), 0.0);
    }
}

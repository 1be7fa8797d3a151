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

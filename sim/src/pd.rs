//! Joint PD at the physics rate, for policies and for holding poses.

use wqm_models::{Model, Robot};

/// Joint-space PD in legged_gym's convention:
/// `tau = kp (q* - q) - kd qdot` for position-controlled joints and `tau = kd (qdot* - qdot)`
/// for velocity-controlled ones (the wheels), clipped to the effort limits.
#[derive(Clone, Debug)]
pub struct JointPd {
    /// Stiffness per joint (model order), N m/rad.
    pub kp: Vec<f64>,
    /// Damping per joint (model order), N m s/rad.
    pub kd: Vec<f64>,
    /// Velocity-controlled joints (model order).
    pub velocity_mode: Vec<bool>,
    effort: Vec<f64>,
}

impl JointPd {
    /// The robot's default gains (its description's `[pd]` table); wheels in velocity mode.
    pub fn from_robot(robot: &Robot) -> Option<Self> {
        let pd = robot.spec.pd.as_ref()?;
        let (kp, kd) = pd.per_joint(&robot.model, &robot.ids);
        let mut velocity_mode = vec![false; robot.model.joints().len()];
        for &w in &robot.ids.wheel {
            velocity_mode[w] = true;
        }
        Some(Self::new(&robot.model, kp, kd, velocity_mode))
    }

    /// Gains given per joint in model order.
    pub fn new(model: &Model, kp: Vec<f64>, kd: Vec<f64>, velocity_mode: Vec<bool>) -> Self {
        let effort = model.joints().iter().map(|j| j.limits.effort).collect();
        Self { kp, kd, velocity_mode, effort }
    }

    /// Torques into `tau` for joint positions `q_j` and rates `qd_j` (model joint order), position
    /// targets `q_target` (ignored for velocity-mode joints) and velocity targets `qd_target`.
    pub fn torques(&self, q_j: &[f64], qd_j: &[f64], q_target: &[f64], qd_target: &[f64], tau: &mut [f64]) {
        for k in 0..tau.len() {
            let t = if self.velocity_mode[k] {
                self.kd[k] * (qd_target[k] - qd_j[k])
            } else {
                self.kp[k] * (q_target[k] - q_j[k]) + self.kd[k] * (qd_target[k] - qd_j[k])
            };
            tau[k] = if t.is_finite() { t.clamp(-self.effort[k], self.effort[k]) } else { 0.0 };
        }
    }
}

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

    /// Holds the wheels at their target angles with stiffness `kp` (N m/rad) instead of
    /// damping their speed: a parking brake for standing still. With velocity-mode wheels the
    /// robot creeps (measured 1.5 mm/s on flat ground: Rapier's contact leaves a residual
    /// tangential force of order 0.1 N that the wheel damping turns into a steady roll).
    pub fn hold_wheels(&mut self, robot: &Robot, kp: f64) {
        for &w in &robot.ids.wheel {
            self.velocity_mode[w] = false;
            self.kp[w] = kp;
        }
    }

    /// Gains given per joint in model order.
    pub fn new(model: &Model, kp: Vec<f64>, kd: Vec<f64>, velocity_mode: Vec<bool>) -> Self {
        let effort = model.joints().iter().map(|j| j.limits.effort).collect();
        Self { kp, kd, velocity_mode, effort }
    }

    /// Torques into `tau` for joint positions `q_j` and rates `qd_j` (model joint order), position
    /// targets `q_target` (ignored for velocity-mode joints) and velocity targets `qd_target`.
    /// `tau_ff` (model joint order) is added before clipping, e.g. [`standing_feedforward`].
    pub fn torques(&self, q_j: &[f64], qd_j: &[f64], q_target: &[f64], qd_target: &[f64], tau_ff: Option<&[f64]>, tau: &mut [f64]) {
        for k in 0..tau.len() {
            let ff = tau_ff.map_or(0.0, |f| f[k]);
            let t = ff + if self.velocity_mode[k] {
                self.kd[k] * (qd_target[k] - qd_j[k])
            } else {
                self.kp[k] * (q_target[k] - q_j[k]) + self.kd[k] * (qd_target[k] - qd_j[k])
            };
            tau[k] = if t.is_finite() { t.clamp(-self.effort[k], self.effort[k]) } else { 0.0 };
        }
    }
}

/// Joint torques that hold configuration `q` in static equilibrium on all wheels (model joint
/// order, N m): vertical wheel contact forces `f` (at the contact points one wheel radius below
/// the wheel centres) that balance gravity on the base in the least-squares, minimum-norm sense,
/// `J_b' f = g_b`, then `tau = g_j - J_j' f`. Vertical forces need no traction, so the wheels are
/// not asked to hold the robot against rolling. Added to a PD, it removes the sag that stiffness
/// alone leaves under the robot's weight.
pub fn standing_feedforward(robot: &Robot, q: &nalgebra::DVector<f64>) -> Result<Vec<f64>, wqm_models::ModelError> {
    use nalgebra::{DMatrix, Matrix6xX, Vector3};
    use wqm_models::{compute_all_terms, frame_jacobian, Data, ReferenceFrame};
    let model = &robot.model;
    let nv = model.nv();
    let mut data = Data::new(model);
    compute_all_terms(model, &mut data, q, &nalgebra::DVector::zeros(nv))?;
    let wheels = &robot.ids.wheel_centers;
    let mut jz = DMatrix::zeros(wheels.len(), nv);
    let mut j6 = Matrix6xX::zeros(nv);
    let down = Vector3::new(0.0, 0.0, -robot.spec.wheel_radius_m);
    for (k, &f) in wheels.iter().enumerate() {
        frame_jacobian(model, &data, f, ReferenceFrame::LocalWorldAligned, &mut j6)?;
        // Vertical velocity of the contact point: z row of v_centre + w x (p - c).
        for c in 0..nv {
            let w = Vector3::new(j6[(3, c)], j6[(4, c)], j6[(5, c)]);
            jz[(k, c)] = j6[(2, c)] + w.cross(&down).z;
        }
    }
    let jb_t = jz.columns(0, 6).transpose();
    let gb = data.gravity.rows(0, 6).into_owned();
    let f = jb_t
        .svd(true, true)
        .solve(&gb, 1e-9)
        .map_err(|e| wqm_models::ModelError::InvalidConfiguration(format!("static equilibrium: {e}")))?;
    let tau = &data.gravity - jz.transpose() * f;
    Ok(model.joints().iter().map(|j| tau[j.idx_v]).collect())
}

/// Holds a named pose: a [`JointPd`] towards the pose, the static feedforward of the pose
/// ([`standing_feedforward`]), and by default the wheels braked at their angle. The pose-holding
/// controller of `wqm sim run`, the tests and the benchmarks.
#[derive(Clone, Debug)]
pub struct PoseHold {
    /// The PD in use.
    pub pd: JointPd,
    q_target: Vec<f64>,
    qd_target: Vec<f64>,
    ff: Vec<f64>,
    qj: Vec<f64>,
    vj: Vec<f64>,
}

/// Wheel brake stiffness of [`PoseHold::new`], N m/rad.
pub const WHEEL_BRAKE_KP: f64 = 20.0;

impl PoseHold {
    /// Holds `pose` with the robot's default gains, wheels braked.
    pub fn new(robot: &Robot, pose: &str) -> Result<Self, wqm_models::ModelError> {
        let mut pd = JointPd::from_robot(robot).ok_or_else(|| wqm_models::ModelError::Spec {
            file: "robot description".to_string(),
            message: "no [pd] gains to hold a pose with".to_string(),
        })?;
        pd.hold_wheels(robot, WHEEL_BRAKE_KP);
        Self::with_pd(robot, pose, pd)
    }

    /// Holds `pose` with the given PD (e.g. velocity-mode wheels to drive).
    pub fn with_pd(robot: &Robot, pose: &str, pd: JointPd) -> Result<Self, wqm_models::ModelError> {
        let target = robot.pose_q(pose)?;
        let n = robot.model.joints().len();
        Ok(Self {
            pd,
            q_target: robot.model.joints().iter().map(|j| target[j.idx_q]).collect(),
            qd_target: vec![0.0; n],
            ff: standing_feedforward(robot, &target)?,
            qj: vec![0.0; n],
            vj: vec![0.0; n],
        })
    }

    /// Sets the wheel velocity targets (wheel group order), rad/s.
    pub fn set_wheel_velocity(&mut self, robot: &Robot, rad_s: &[f64]) {
        for (&w, &x) in robot.ids.wheel.iter().zip(rad_s) {
            self.qd_target[w] = x;
        }
    }

    /// Torques for the measured `(q, v)` (model conventions) into `tau`.
    pub fn torques(&mut self, model: &Model, q: &nalgebra::DVector<f64>, v: &nalgebra::DVector<f64>, tau: &mut [f64]) {
        for (k, j) in model.joints().iter().enumerate() {
            self.qj[k] = q[j.idx_q];
            self.vj[k] = v[j.idx_v];
        }
        self.pd.torques(&self.qj, &self.vj, &self.q_target, &self.qd_target, Some(&self.ff), tau);
    }
}

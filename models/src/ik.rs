//! Arm inverse kinematics with the `k` crate's Jacobian IK solver.
//!
//! `k` is built on an older nalgebra than the rest of the workspace: every conversion between
//! the two lives in this module ([`to_k`], [`from_k`]), through plain arrays.

use k::InverseKinematicsSolver;

use crate::error::{ModelError, Result};
use crate::robot::Robot;
use crate::spatial::{log3, quaternion_from_matrix, SE3};

/// Our placement as k's isometry.
pub fn to_k(m: &SE3) -> k::Isometry3<f64> {
    let q = quaternion_from_matrix(&m.rotation);
    let t = m.translation;
    k::Isometry3::from_parts(
        k::Translation3::new(t.x, t.y, t.z),
        k::UnitQuaternion::from_quaternion(k::nalgebra::Quaternion::new(q.w, q.i, q.j, q.k)),
    )
}

/// k's isometry as our placement.
pub fn from_k(iso: &k::Isometry3<f64>) -> SE3 {
    let r = iso.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = iso.translation.vector;
    SE3::new(
        nalgebra::Matrix3::new(m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(2, 0)], m[(2, 1)], m[(2, 2)]),
        nalgebra::Vector3::new(t.x, t.y, t.z),
    )
}

/// Settings of the arm IK.
#[derive(Clone, Debug)]
pub struct IkSettings {
    /// Accepted EE position error, m (default 1e-4).
    pub position_tolerance_m: f64,
    /// Accepted EE orientation error, rad (default 1e-3).
    pub orientation_tolerance_rad: f64,
    /// Newton iterations per attempt (default 100).
    pub max_iterations: usize,
    /// Attempts: the seed, then deterministic quasi-random restarts within the limits (default 24).
    pub attempts: usize,
    /// Step multiplier of the Jacobian update (default 0.5).
    pub step: f64,
}

impl Default for IkSettings {
    fn default() -> Self {
        Self { position_tolerance_m: 1e-4, orientation_tolerance_rad: 1e-3, max_iterations: 100, attempts: 24, step: 0.5 }
    }
}

/// Inverse kinematics of the arm chain, from the base (trunk) frame to the EE frame.
pub struct ArmIk {
    chain: k::SerialChain<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// Settings used by [`ArmIk::solve`].
    pub settings: IkSettings,
}

impl std::fmt::Debug for ArmIk {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArmIk").field("dof", &self.lower.len()).field("settings", &self.settings).finish()
    }
}

impl ArmIk {
    /// Builds the k chain of the robot's arm group from the model (not from a second URDF read):
    /// the arm joints must form a serial chain from the root body to the EE frame.
    pub fn new(robot: &Robot) -> Result<Self> {
        let model = &robot.model;
        let chain_err = |message: String| ModelError::Spec { file: "robot description".to_string(), message };
        let mut nodes: Vec<k::Node<f64>> = Vec::new();
        let mut expected_parent = 0usize;
        let (mut lower, mut upper) = (Vec::new(), Vec::new());
        for &j in &robot.ids.arm {
            let joint = &model.joints()[j];
            let body = &model.bodies()[joint.body];
            if body.parent != Some(expected_parent) {
                return Err(chain_err(format!(
                    "arm joint '{}' does not continue a serial chain from the base (its parent body is '{}')",
                    joint.name,
                    body.parent.map_or("world".to_string(), |p| model.bodies()[p].name.clone())
                )));
            }
            let axis = k::Vector3::new(joint.axis.x, joint.axis.y, joint.axis.z);
            let joint_type = match joint.kind {
                crate::model::JointKind::Prismatic => k::JointType::Linear { axis: k::nalgebra::Unit::new_normalize(axis) },
                _ => k::JointType::Rotational { axis: k::nalgebra::Unit::new_normalize(axis) },
            };
            let node = k::NodeBuilder::new()
                .name(&joint.name)
                .origin(to_k(&body.placement))
                .joint_type(joint_type)
                .limits(Some(k::joint::Range::new(joint.limits.lower, joint.limits.upper)))
                .into_node();
            if let Some(prev) = nodes.last() {
                node.set_parent(prev);
            }
            nodes.push(node);
            lower.push(joint.limits.lower);
            upper.push(joint.limits.upper);
            expected_parent = joint.body;
        }
        let ee = &model.frames()[robot.ids.ee_frame];
        if ee.body != expected_parent || nodes.is_empty() {
            return Err(chain_err(format!("the EE frame '{}' is not on the last arm body", ee.name)));
        }
        let tool = k::NodeBuilder::new().name(&ee.name).origin(to_k(&ee.placement)).joint_type(k::JointType::Fixed).into_node();
        if let Some(last) = nodes.last() {
            tool.set_parent(last);
        }
        let chain = k::SerialChain::from_end(&tool);
        Ok(Self { chain, lower, upper, settings: IkSettings::default() })
    }

    /// Number of arm joints.
    pub fn dof(&self) -> usize {
        self.lower.len()
    }

    /// Placement of the EE in the base frame for arm joint positions `arm_q` (k's forward kinematics).
    pub fn forward(&self, arm_q: &[f64]) -> Result<SE3> {
        self.chain.set_joint_positions_unchecked(&self.checked(arm_q)?);
        self.chain.update_transforms();
        Ok(from_k(&self.chain.end_transform()))
    }

    fn checked(&self, arm_q: &[f64]) -> Result<Vec<f64>> {
        if arm_q.len() != self.dof() {
            return Err(ModelError::Dimension {
                what: "arm joint positions",
                expected: self.dof(),
                got: arm_q.len(),
                layout: "arm group order".to_string(),
            });
        }
        Ok(arm_q.to_vec())
    }

    /// Arm joint positions that place the EE at `base_from_ee` (pose in the base frame), starting
    /// from `seed` and then from deterministic restarts. The result is within the joint limits.
    pub fn solve(&self, base_from_ee: &SE3, seed: &[f64]) -> Result<Vec<f64>> {
        let seed = self.checked(seed)?;
        let s = &self.settings;
        let solver = k::JacobianIkSolver::new(s.position_tolerance_m, s.orientation_tolerance_rad, s.step, s.max_iterations);
        let target = to_k(base_from_ee);
        let mut best = (f64::INFINITY, f64::INFINITY);
        for attempt in 0..s.attempts.max(1) {
            let start: Vec<f64> = if attempt == 0 {
                seed.iter().zip(self.lower.iter().zip(&self.upper)).map(|(x, (lo, hi))| x.clamp(*lo, *hi)).collect()
            } else {
                self.restart(attempt)
            };
            self.chain.set_joint_positions_unchecked(&start);
            let solved = solver.solve(&self.chain, &target).is_ok();
            self.chain.update_transforms();
            let reached = from_k(&self.chain.end_transform());
            let pos_err = (reached.translation - base_from_ee.translation).norm();
            let rot_err = log3(&(reached.rotation.transpose() * base_from_ee.rotation)).norm();
            if solved || (pos_err < s.position_tolerance_m && rot_err < s.orientation_tolerance_rad) {
                return Ok(self.chain.joint_positions());
            }
            if pos_err + rot_err < best.0 + best.1 {
                best = (pos_err, rot_err);
            }
        }
        Err(ModelError::IkNotConverged { position_error_m: best.0, orientation_error_rad: best.1, attempts: s.attempts })
    }

    /// The `n`-th point of a Halton sequence mapped into the joint ranges (wide ranges cut to +-pi).
    fn restart(&self, n: usize) -> Vec<f64> {
        const PRIMES: [usize; 8] = [2, 3, 5, 7, 11, 13, 17, 19];
        (0..self.dof())
            .map(|i| {
                let (mut f, mut r, mut k) = (1.0, 0.0, n);
                let b = PRIMES[i % PRIMES.len()];
                while k > 0 {
                    f /= b as f64;
                    r += f * (k % b) as f64;
                    k /= b;
                }
                let lo = self.lower[i].max(-std::f64::consts::PI);
                let hi = self.upper[i].min(std::f64::consts::PI);
                lo + r * (hi - lo)
            })
            .collect()
    }
}

//! A robot = a [`Model`] plus what URDF cannot say: joint groups, the EE frame, the wheels,
//! named poses and the arm span of the seed's phase variable. The default wqm robot is embedded.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::algorithms::{forward_kinematics, update_frame_placements};
use crate::data::Data;
use crate::error::{ModelError, Result};
use crate::model::Model;

/// The embedded URDF of the default robot.
pub const WQM_URDF: &str = include_str!("../robots/wqm/wqm.urdf");
/// The embedded description TOML of the default robot.
pub const WQM_TOML: &str = include_str!("../robots/wqm/wqm.toml");

/// The description TOML beside a URDF (`deny_unknown_fields` everywhere).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Frame tracked by the controllers.
    pub ee_frame: String,
    /// Trunk frame (must be the root body's frame).
    pub base_frame: String,
    /// IMU frame on the trunk.
    pub imu_frame: String,
    /// Wheel radius, m.
    pub wheel_radius_m: f64,
    /// Arm span `l_a` used by the seed's phase variable, m.
    pub arm_span_m: f64,
    /// Joint groups by name.
    pub groups: Groups,
    /// Wheel frames.
    pub wheels: Wheels,
    /// Named configurations.
    #[serde(default)]
    pub poses: BTreeMap<String, Pose>,
    /// Joint PD gains (absent: the robot has no default gains).
    #[serde(default)]
    pub pd: Option<PdGains>,
}

/// Joint PD gains by group: `tau = kp (q* - q) - kd qdot` for legs and arm,
/// `tau = kd (qdot* - qdot)` for wheels (legged_gym's convention for wheeled quadrupeds).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PdGains {
    /// Leg stiffness, N m/rad (every leg joint).
    pub leg_kp: f64,
    /// Leg damping, N m s/rad.
    pub leg_kd: f64,
    /// Wheel velocity gain, N m s/rad.
    pub wheel_kd: f64,
    /// Arm stiffness per arm joint (group order), N m/rad.
    pub arm_kp: Vec<f64>,
    /// Arm damping per arm joint (group order), N m s/rad.
    pub arm_kd: Vec<f64>,
}

impl PdGains {
    /// Per-joint `(kp, kd)` in model joint order (wheels have kp = 0).
    pub fn per_joint(&self, model: &Model, ids: &RobotIndices) -> (Vec<f64>, Vec<f64>) {
        let n = model.joints().len();
        let (mut kp, mut kd) = (vec![0.0; n], vec![0.0; n]);
        for &j in &ids.leg {
            kp[j] = self.leg_kp;
            kd[j] = self.leg_kd;
        }
        for &j in &ids.wheel {
            kd[j] = self.wheel_kd;
        }
        for (k, &j) in ids.arm.iter().enumerate() {
            kp[j] = self.arm_kp[k];
            kd[j] = self.arm_kd[k];
        }
        (kp, kd)
    }
}

/// Joint groups; together they list every joint of the model exactly once.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Groups {
    /// Leg joints (hip abduction, hip flexion, knee), position-controlled by policies.
    pub leg: Vec<String>,
    /// Wheel joints (continuous), velocity-controlled by policies.
    pub wheel: Vec<String>,
    /// Arm joints.
    pub arm: Vec<String>,
}

/// Wheel frames.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Wheels {
    /// Non-spinning frame at each wheel centre, in the order of `groups.wheel`.
    pub center_frames: Vec<String>,
}

/// A named configuration of the joints.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// What the pose is for.
    #[serde(default)]
    pub description: String,
    /// Joint positions by name, rad (or m); wheels may be omitted.
    pub joints: BTreeMap<String, f64>,
}

/// Model indices resolved from a [`RobotSpec`] once at load.
#[derive(Clone, Debug)]
pub struct RobotIndices {
    /// Frame id of the EE.
    pub ee_frame: usize,
    /// Frame id of the base.
    pub base_frame: usize,
    /// Frame id of the IMU.
    pub imu_frame: usize,
    /// Joint ids of the leg group, in group order.
    pub leg: Vec<usize>,
    /// Joint ids of the wheel group, in group order.
    pub wheel: Vec<usize>,
    /// Joint ids of the arm group, in group order.
    pub arm: Vec<usize>,
    /// Frame ids of the wheel centres, in wheel order.
    pub wheel_centers: Vec<usize>,
    /// Joint ids of all non-wheel joints, in model order.
    pub non_wheel: Vec<usize>,
}

/// A robot: model, description and resolved indices.
#[derive(Clone, Debug)]
pub struct Robot {
    /// The kinematic and inertial model.
    pub model: Model,
    /// The description.
    pub spec: RobotSpec,
    /// Indices resolved from the description.
    pub ids: RobotIndices,
}

impl Robot {
    /// The embedded default wheeled-quadrupedal manipulator.
    pub fn wqm() -> Result<Self> {
        Self::from_strs(WQM_URDF, WQM_TOML, "<embedded wqm.toml>")
    }

    /// A robot from a URDF file and the TOML beside it (same stem, `.toml`).
    pub fn from_urdf_file(urdf: impl AsRef<Path>) -> Result<Self> {
        let urdf = urdf.as_ref();
        let toml_path = urdf.with_extension("toml");
        let read = |p: &Path| std::fs::read_to_string(p).map_err(|source| ModelError::Io { path: p.to_path_buf(), source });
        Self::from_strs(&read(urdf)?, &read(&toml_path)?, &toml_path.display().to_string())
    }

    /// A robot from URDF and TOML text; `toml_name` names the TOML in errors.
    pub fn from_strs(urdf: &str, toml_text: &str, toml_name: &str) -> Result<Self> {
        let model = Model::from_urdf_str(urdf)?;
        let spec: RobotSpec = toml::from_str(toml_text)
            .map_err(|e| ModelError::Spec { file: toml_name.to_string(), message: e.to_string() })?;
        let ids = resolve(&model, &spec, toml_name)?;
        Ok(Self { model, spec, ids })
    }

    /// Full configuration of a named pose, with the base upright above the origin and lowered so
    /// that the lowest wheel touches the ground plane z = 0.
    pub fn pose_q(&self, name: &str) -> Result<DVector<f64>> {
        let pose = self.spec.poses.get(name).ok_or_else(|| ModelError::Spec {
            file: "robot description".to_string(),
            message: format!(
                "unknown pose '{name}'; valid poses: {}",
                self.spec.poses.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })?;
        let mut q = self.model.neutral();
        for (joint, value) in &pose.joints {
            q[self.model.joint(joint)?.idx_q] = *value;
        }
        q[2] = self.ground_clearance_height(&q);
        Ok(q)
    }

    /// Base height at which the lowest wheel of configuration `q` (base x, y and orientation
    /// kept) touches the ground plane z = 0.
    pub fn ground_clearance_height(&self, q: &DVector<f64>) -> f64 {
        let mut q0 = q.clone();
        q0[2] = 0.0;
        let mut data = Data::new(&self.model);
        if forward_kinematics(&self.model, &mut data, &q0).is_err() {
            return q[2];
        }
        update_frame_placements(&self.model, &mut data);
        let r = self.spec.wheel_radius_m;
        let lowest = self
            .ids
            .wheel
            .iter()
            .map(|&j| {
                let joint = &self.model.joints()[j];
                let o = &data.o_m_i[joint.body];
                let axis = o.rotation * joint.axis;
                // Lowest point of a disc of radius r with this axis.
                o.translation.z - r * (1.0 - axis.z * axis.z).max(0.0).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        -lowest
    }

    /// Forward kinematics and frame placements at `q` into `data`, then the wheel centres' xy in
    /// the base frame (wheel order) into `out`: what the seed's nominal-deviation metric compares
    /// with the stand pose's. `false` (and `out` empty) when `q` is not a valid configuration.
    pub fn wheel_xy_in_base(&self, data: &mut Data, q: &DVector<f64>, out: &mut Vec<nalgebra::Vector2<f64>>) -> bool {
        out.clear();
        if forward_kinematics(&self.model, data, q).is_err() {
            return false;
        }
        update_frame_placements(&self.model, data);
        let base_inv = data.o_m_f[self.ids.base_frame].inverse();
        for &f in &self.ids.wheel_centers {
            let p = base_inv.act_point(&data.o_m_f[f].translation);
            out.push(nalgebra::Vector2::new(p.x, p.y));
        }
        true
    }
}

fn resolve(model: &Model, spec: &RobotSpec, file: &str) -> Result<RobotIndices> {
    let err = |message: String| ModelError::Spec { file: file.to_string(), message };
    let frame = |name: &str, key: &str| {
        model.frame_id(name).map_err(|e| err(format!("{key}: {e}")))
    };
    let joints = |names: &[String], key: &str| -> Result<Vec<usize>> {
        names.iter().map(|n| model.joint_id(n).map_err(|e| err(format!("groups.{key}: {e}")))).collect()
    };
    let ids = RobotIndices {
        ee_frame: frame(&spec.ee_frame, "ee_frame")?,
        base_frame: frame(&spec.base_frame, "base_frame")?,
        imu_frame: frame(&spec.imu_frame, "imu_frame")?,
        leg: joints(&spec.groups.leg, "leg")?,
        wheel: joints(&spec.groups.wheel, "wheel")?,
        arm: joints(&spec.groups.arm, "arm")?,
        wheel_centers: spec
            .wheels
            .center_frames
            .iter()
            .map(|n| frame(n, "wheels.center_frames"))
            .collect::<Result<_>>()?,
        non_wheel: Vec::new(),
    };
    if model.frames()[ids.base_frame].body != 0 {
        return Err(err(format!("base_frame '{}' is not on the root body '{}'", spec.base_frame, model.bodies()[0].name)));
    }
    // Groups partition the joints.
    let mut count = vec![0usize; model.joints().len()];
    for &j in ids.leg.iter().chain(&ids.wheel).chain(&ids.arm) {
        count[j] += 1;
    }
    for (j, c) in count.iter().enumerate() {
        let name = &model.joints()[j].name;
        if *c == 0 {
            return Err(err(format!("joint '{name}' is in no group (groups: leg, wheel, arm)")));
        }
        if *c > 1 {
            return Err(err(format!("joint '{name}' is listed {c} times across the groups")));
        }
    }
    if ids.wheel_centers.len() != ids.wheel.len() {
        return Err(err(format!(
            "wheels.center_frames has {} frames for {} wheel joints",
            ids.wheel_centers.len(),
            ids.wheel.len()
        )));
    }
    if spec.wheel_radius_m.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        || spec.arm_span_m.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
    {
        return Err(err("wheel_radius_m and arm_span_m must be positive".to_string()));
    }
    for (pose_name, pose) in &spec.poses {
        for (joint, value) in &pose.joints {
            let j = model.joint(joint).map_err(|e| err(format!("poses.{pose_name}: {e}")))?;
            if !value.is_finite() || *value < j.limits.lower || *value > j.limits.upper {
                return Err(err(format!(
                    "poses.{pose_name}.{joint} = {value} is outside the joint limits [{}, {}]",
                    j.limits.lower, j.limits.upper
                )));
            }
        }
        for j in model.joints() {
            if !ids.wheel.contains(&model.joint_id(&j.name)?) && !pose.joints.contains_key(&j.name) {
                return Err(err(format!("poses.{pose_name} does not give joint '{}' (only wheels may be omitted)", j.name)));
            }
        }
    }
    if let Some(pd) = &spec.pd {
        if pd.arm_kp.len() != ids.arm.len() || pd.arm_kd.len() != ids.arm.len() {
            return Err(err(format!(
                "pd.arm_kp and pd.arm_kd need {} entries (one per arm joint), got {} and {}",
                ids.arm.len(),
                pd.arm_kp.len(),
                pd.arm_kd.len()
            )));
        }
        let all = [pd.leg_kp, pd.leg_kd, pd.wheel_kd].into_iter().chain(pd.arm_kp.iter().copied()).chain(pd.arm_kd.iter().copied());
        if all.into_iter().any(|g| !g.is_finite() || g < 0.0) {
            return Err(err("pd gains must be finite and non-negative".to_string()));
        }
    }
    let non_wheel = (0..model.joints().len()).filter(|j| !ids.wheel.contains(j)).collect();
    Ok(RobotIndices { non_wheel, ..ids })
}

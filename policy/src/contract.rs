//! The deploy contract: what a policy observes, in which joint order, and how its actions become
//! torques. Read from a TOML beside the ONNX (`deny_unknown_fields`) and checked against the
//! model's joints (by name) and the network's shapes once, at load.

use serde::{Deserialize, Serialize};
use wqm_models::Robot;

use crate::PolicyError;

/// One observation term. Dimensions are fixed by the term; scale and clip apply after it is
/// computed: `clip(scale * term, -clip, clip)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsKind {
    /// Non-wheel joint positions minus their defaults, policy joint order (18 for the wqm).
    NonWheelJointPos,
    /// All joint velocities, policy joint order (22).
    JointVel,
    /// EE position in the base frame, m (3).
    EePosBase,
    /// EE orientation in the base frame, the rotation matrix row by row (9).
    EeRotBase,
    /// The previous raw action (22).
    LastAction,
    /// Base angular velocity in the base frame, rad/s (3).
    BaseAngVel,
    /// Gravity direction in the base frame (3).
    ProjectedGravity,
    /// The seed's SE(3) distance reference eps_ref (1).
    EpsRef,
    /// The world-fixed target in the base frame: rotation row by row, then position (12).
    Command,
    /// Base linear velocity in the base frame, m/s (3; legged_gym's `base_lin_vel`, from the
    /// robot's state estimator, as the WBC uses it; not in the seed's observation).
    BaseLinVel,
    /// The target relative to the EE, in the base frame (6): the position error
    /// `p_target - p_ee` (m), then the rotation vector of `R_target R_ee^T` (rad, angle in
    /// [0, pi]). A function of the EE and command terms, given directly so that the network need
    /// not learn the product of two rotation matrices; not in the seed's observation.
    EeTargetError,
}

impl ObsKind {
    /// Whether the term depends on the command (such terms are left out of the default history,
    /// which holds the seed's o_t only).
    pub fn uses_command(self) -> bool {
        matches!(self, ObsKind::Command | ObsKind::EeTargetError)
    }

    /// Dimension of the term for a robot with `joints` joints, `wheels` of them wheels.
    pub fn dim(self, joints: usize, wheels: usize) -> usize {
        match self {
            ObsKind::NonWheelJointPos => joints - wheels,
            ObsKind::JointVel | ObsKind::LastAction => joints,
            ObsKind::EePosBase | ObsKind::BaseAngVel | ObsKind::ProjectedGravity | ObsKind::BaseLinVel => 3,
            ObsKind::EeRotBase => 9,
            ObsKind::EpsRef => 1,
            ObsKind::Command => 12,
            ObsKind::EeTargetError => 6,
        }
    }
}

fn one() -> f64 {
    1.0
}

fn unclipped() -> f64 {
    f64::INFINITY
}

/// An observation term with its scale and clip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsTerm {
    /// Which term.
    pub name: ObsKind,
    /// Expected dimension (checked against the term's; optional).
    #[serde(default)]
    pub dim: Option<usize>,
    /// Scale (default 1).
    #[serde(default = "one")]
    pub scale: f64,
    /// Symmetric clip after scaling (default none).
    #[serde(default = "unclipped")]
    pub clip: f64,
}

/// Action scale per joint group.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionScale {
    /// Legs: rad per unit action.
    pub leg: f64,
    /// Arm: rad per unit action.
    pub arm: f64,
    /// Wheels: rad/s per unit action.
    pub wheel: f64,
}

/// Names of the network's tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TensorNames {
    /// Observation input (default `obs`).
    #[serde(default = "default_obs")]
    pub obs: String,
    /// History input of a one-graph student (absent: no history input).
    #[serde(default)]
    pub history: Option<String>,
    /// Action output (default `actions`).
    #[serde(default = "default_actions")]
    pub actions: String,
}

fn default_obs() -> String {
    "obs".to_string()
}

fn default_actions() -> String {
    "actions".to_string()
}

impl Default for TensorNames {
    fn default() -> Self {
        Self { obs: default_obs(), history: None, actions: default_actions() }
    }
}

/// The deploy file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployConfig {
    /// Physics steps per policy step (10 at 2 ms: 50 Hz).
    pub decimation: usize,
    /// The policy's joint order, by name (mapped onto the model's joints by name).
    pub joint_names: Vec<String>,
    /// Default joint positions, policy order, rad (wheels: ignored).
    pub default_joint_pos: Vec<f64>,
    /// Action scale per group.
    pub action_scale: ActionScale,
    /// Symmetric clip of the raw action (default none).
    #[serde(default = "unclipped")]
    pub action_clip: f64,
    /// Stiffness per joint, policy order, N m/rad (wheels must be 0: velocity control).
    pub kp: Vec<f64>,
    /// Damping per joint, policy order, N m s/rad (the wheels' velocity gain).
    pub kd: Vec<f64>,
    /// Torque limits per joint, policy order, N m (default: the URDF effort limits).
    #[serde(default)]
    pub torque_limits: Option<Vec<f64>>,
    /// Observation terms, in input order.
    pub observation: Vec<ObsTerm>,
    /// Frames of history fed to the student (0: none).
    #[serde(default)]
    pub history_length: usize,
    /// Terms stacked in each history frame (default: every observation term but `command`).
    #[serde(default)]
    pub history_terms: Option<Vec<ObsKind>>,
    /// Tensor names of the network.
    #[serde(default)]
    pub tensors: TensorNames,
    /// The command's horizon, m (default none): a target farther than this horizontally from
    /// the base is observed at this distance on the line to it, at its own height and
    /// orientation (a carrot on the bearing), so that a policy trained on near targets drives
    /// toward far ones instead of reading inputs it never saw. Applies to `command` and
    /// `ee_target_error`; the target itself, and so every metric and reward, is unchanged.
    #[serde(default)]
    pub command_horizon_m: Option<f64>,
}

/// A deploy contract resolved against a robot: model joint index of every policy joint.
#[derive(Clone, Debug)]
pub struct Contract {
    /// The deploy file.
    pub config: DeployConfig,
    /// Model joint id of each policy joint.
    pub joint_map: Vec<usize>,
    /// Whether each policy joint is a wheel.
    pub is_wheel: Vec<bool>,
    /// Action scale per policy joint.
    pub scale: Vec<f64>,
    /// Torque limit per policy joint.
    pub torque_limits: Vec<f64>,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Terms of one history frame.
    pub history_terms: Vec<ObsKind>,
    /// Dimension of one history frame.
    pub history_frame_dim: usize,
}

impl Contract {
    /// Parses and resolves a deploy TOML for `robot`; `name` names it in errors.
    pub fn from_toml(text: &str, name: &str, robot: &Robot) -> Result<Self, PolicyError> {
        let config: DeployConfig =
            toml::from_str(text).map_err(|e| PolicyError::Contract(format!("{name}: {e}")))?;
        Self::resolve(config, robot).map_err(|e| match e {
            PolicyError::Contract(m) => PolicyError::Contract(format!("{name}: {m}")),
            other => other,
        })
    }

    /// The contract carried by an ONNX file's metadata, when present: entries whose key is a
    /// top-level key of the deploy file and whose value is that key's TOML value (for example
    /// `decimation` = `10`, `joint_names` = `["LF_HAA", ...]`), or one entry `deploy_toml` holding
    /// the whole deploy file. `None` when the metadata carries neither.
    pub fn from_metadata(
        metadata: &std::collections::BTreeMap<String, String>,
        robot: &Robot,
    ) -> Option<Result<Self, PolicyError>> {
        if let Some(text) = metadata.get("deploy_toml") {
            return Some(Self::from_toml(text, "ONNX metadata deploy_toml", robot));
        }
        const KEYS: &[&str] = &[
            "decimation",
            "joint_names",
            "default_joint_pos",
            "action_scale",
            "action_clip",
            "kp",
            "kd",
            "torque_limits",
            "observation",
            "history_length",
            "history_terms",
            "tensors",
            "command_horizon_m",
        ];
        let entries: Vec<String> =
            metadata.iter().filter(|(k, _)| KEYS.contains(&k.as_str())).map(|(k, v)| format!("{k} = {v}")).collect();
        if entries.is_empty() {
            return None;
        }
        Some(Self::from_toml(&entries.join("\n"), "ONNX metadata", robot))
    }

    /// Resolves a deploy config against `robot`.
    pub fn resolve(config: DeployConfig, robot: &Robot) -> Result<Self, PolicyError> {
        let bad = |m: String| Err(PolicyError::Contract(m));
        let model = &robot.model;
        let n = model.joints().len();
        let mut joint_map = Vec::new();
        for name in &config.joint_names {
            let id = model.joint_id(name).map_err(|e| PolicyError::Contract(format!("joint_names: {e}")))?;
            if joint_map.contains(&id) {
                return bad(format!("joint_names lists '{name}' twice"));
            }
            joint_map.push(id);
        }
        if joint_map.len() != n {
            let missing: Vec<String> =
                model.joints().iter().enumerate().filter(|(i, _)| !joint_map.contains(i)).map(|(_, j)| j.name.clone()).collect();
            return bad(format!("joint_names has {} joints, the robot {n}; missing: {}", joint_map.len(), missing.join(", ")));
        }
        for (key, len) in [("default_joint_pos", config.default_joint_pos.len()), ("kp", config.kp.len()), ("kd", config.kd.len())] {
            if len != n {
                return bad(format!("{key} has {len} entries, expected {n} (one per joint in joint_names order)"));
            }
        }
        let is_wheel: Vec<bool> = joint_map.iter().map(|j| robot.ids.wheel.contains(j)).collect();
        for (k, &w) in is_wheel.iter().enumerate() {
            if w && config.kp[k] != 0.0 {
                return bad(format!("kp of wheel '{}' must be 0 (wheels are velocity-controlled)", config.joint_names[k]));
            }
        }
        let scale = joint_map
            .iter()
            .map(|j| {
                if robot.ids.wheel.contains(j) {
                    config.action_scale.wheel
                } else if robot.ids.arm.contains(j) {
                    config.action_scale.arm
                } else {
                    config.action_scale.leg
                }
            })
            .collect();
        let torque_limits = match &config.torque_limits {
            Some(t) if t.len() != n => return bad(format!("torque_limits has {} entries, expected {n}", t.len())),
            Some(t) => t.iter().zip(&joint_map).map(|(t, &j)| t.min(model.joints()[j].limits.effort)).collect(),
            None => joint_map.iter().map(|&j| model.joints()[j].limits.effort).collect(),
        };
        let wheels = robot.ids.wheel.len();
        let mut obs_dim = 0;
        for term in &config.observation {
            let d = term.name.dim(n, wheels);
            if let Some(given) = term.dim {
                if given != d {
                    return bad(format!("observation term {:?} has dimension {d}, the deploy file says {given}", term.name));
                }
            }
            if !(term.scale.is_finite() && term.clip > 0.0) {
                return bad(format!("observation term {:?} needs a finite scale and a positive clip", term.name));
            }
            obs_dim += d;
        }
        if config.decimation == 0 {
            return bad("decimation must be at least 1".to_string());
        }
        if let Some(r) = config.command_horizon_m {
            if !(r.is_finite() && r > 0.0) {
                return bad(format!("command_horizon_m = {r}: expected a positive distance in metres"));
            }
        }
        let history_terms = config
            .history_terms
            .clone()
            .unwrap_or_else(|| config.observation.iter().map(|t| t.name).filter(|k| !k.uses_command()).collect());
        let history_frame_dim = history_terms.iter().map(|k| k.dim(n, wheels)).sum();
        Ok(Self { config, joint_map, is_wheel, scale, torque_limits, obs_dim, history_terms, history_frame_dim })
    }

    /// The seed's contract for the wqm robot (Section III, "Input of Policy"): o_t of 81 terms
    /// plus the 12-dimensional command, 10 frames of history of o_t for the student, 18 position
    /// and 4 wheel-velocity actions, the robot's default PD gains, model joint order.
    pub fn seed_default(robot: &Robot) -> Result<Self, PolicyError> {
        let model = &robot.model;
        let stand = robot.pose_q("stand").map_err(|e| PolicyError::Contract(e.to_string()))?;
        let pd = robot.spec.pd.as_ref().ok_or_else(|| PolicyError::Contract("the robot has no [pd] gains".to_string()))?;
        let (kp, kd) = pd.per_joint(model, &robot.ids);
        let term = |name| ObsTerm { name, dim: None, scale: 1.0, clip: f64::INFINITY };
        let config = DeployConfig {
            decimation: 10,
            joint_names: model.joint_names(),
            default_joint_pos: model.joints().iter().map(|j| stand[j.idx_q]).collect(),
            action_scale: ActionScale { leg: 0.25, arm: 0.25, wheel: 10.0 },
            action_clip: 100.0,
            kp,
            kd,
            torque_limits: None,
            observation: [
                ObsKind::NonWheelJointPos,
                ObsKind::JointVel,
                ObsKind::EePosBase,
                ObsKind::EeRotBase,
                ObsKind::LastAction,
                ObsKind::BaseAngVel,
                ObsKind::ProjectedGravity,
                ObsKind::EpsRef,
                ObsKind::Command,
            ]
            .into_iter()
            .map(term)
            .collect(),
            history_length: 10,
            history_terms: None,
            tensors: TensorNames { history: Some("history".to_string()), ..TensorNames::default() },
            command_horizon_m: None,
        };
        Self::resolve(config, robot)
    }
}

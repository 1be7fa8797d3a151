//! `wqm model info` and `wqm model eval`: the robot description and the algorithms' results.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use nalgebra::{DVector, Matrix6xX};
use serde::Serialize;
use wqm_models::{
    compute_all_terms, frame_classical_acceleration, frame_jacobian, Model, ReferenceFrame, Robot,
};

/// A model with, when available, its robot description (groups, EE frame, poses).
pub struct Loaded {
    /// The model.
    pub model: Model,
    /// The description, when the URDF has a TOML beside it (always for the embedded robot).
    pub robot: Option<Robot>,
    /// Where the model came from.
    pub source: String,
}

/// Loads `urdf` (and the `.toml` beside it, if any), or the embedded wqm robot when `None`.
pub fn load(urdf: Option<&Path>) -> Result<Loaded> {
    match urdf {
        None => {
            let robot = Robot::wqm().context("loading the embedded wqm robot")?;
            Ok(Loaded { model: robot.model.clone(), robot: Some(robot), source: "embedded wqm".to_string() })
        }
        Some(path) => {
            let source = path.display().to_string();
            if path.with_extension("toml").exists() {
                let robot = Robot::from_urdf_file(path).with_context(|| format!("loading {source}"))?;
                Ok(Loaded { model: robot.model.clone(), robot: Some(robot), source })
            } else {
                let model = Model::from_urdf_file(path).with_context(|| format!("loading {source}"))?;
                Ok(Loaded { model, robot: None, source })
            }
        }
    }
}

/// One joint in `model info`.
#[derive(Debug, Serialize)]
pub struct JointInfo {
    /// Joint name.
    pub name: String,
    /// revolute, continuous or prismatic.
    pub kind: &'static str,
    /// leg, wheel, arm, or null without a description.
    pub group: Option<&'static str>,
    /// Index in q.
    pub idx_q: usize,
    /// Index in v.
    pub idx_v: usize,
    /// Lower position limit (null when unlimited).
    pub lower: Option<f64>,
    /// Upper position limit (null when unlimited).
    pub upper: Option<f64>,
    /// Effort limit, N m or N.
    pub effort: f64,
    /// Velocity limit, rad/s or m/s.
    pub velocity: f64,
    /// Viscous damping, N m s/rad.
    pub damping: f64,
    /// Coulomb friction, N m.
    pub friction: f64,
}

/// One frame in `model info`.
#[derive(Debug, Serialize)]
pub struct FrameInfo {
    /// Frame (link) name.
    pub name: String,
    /// The body carrying it.
    pub body: String,
    /// body or fixed.
    pub kind: wqm_models::FrameKind,
}

/// The output of `wqm model info`.
#[derive(Debug, Serialize)]
pub struct ModelInfo {
    /// Robot name.
    pub name: String,
    /// Where the model came from.
    pub source: String,
    /// Configuration dimension.
    pub nq: usize,
    /// Velocity dimension.
    pub nv: usize,
    /// Joint names in model order.
    pub joint_names: Vec<String>,
    /// Joint groups by name (empty without a description).
    pub joint_groups: BTreeMap<String, Vec<String>>,
    /// Total mass, kg.
    pub total_mass_kg: f64,
    /// The EE frame, when described.
    pub ee_frame: Option<String>,
    /// Named poses as full configurations q (base lowered onto flat ground), when described.
    pub poses: BTreeMap<String, Vec<f64>>,
    /// Joints with limits.
    pub joints: Vec<JointInfo>,
    /// All frames.
    pub frames: Vec<FrameInfo>,
}

/// Collects `wqm model info`.
pub fn info(loaded: &Loaded) -> ModelInfo {
    let model = &loaded.model;
    let group_of = |j: usize| -> Option<&'static str> {
        let r = loaded.robot.as_ref()?;
        if r.ids.leg.contains(&j) {
            Some("leg")
        } else if r.ids.wheel.contains(&j) {
            Some("wheel")
        } else if r.ids.arm.contains(&j) {
            Some("arm")
        } else {
            None
        }
    };
    let finite = |x: f64| x.is_finite().then_some(x);
    let mut joint_groups = BTreeMap::new();
    if let Some(r) = &loaded.robot {
        joint_groups.insert("leg".to_string(), r.spec.groups.leg.clone());
        joint_groups.insert("wheel".to_string(), r.spec.groups.wheel.clone());
        joint_groups.insert("arm".to_string(), r.spec.groups.arm.clone());
    }
    ModelInfo {
        name: model.name.clone(),
        source: loaded.source.clone(),
        nq: model.nq(),
        nv: model.nv(),
        joint_names: model.joint_names(),
        joint_groups,
        total_mass_kg: model.total_mass(),
        ee_frame: loaded.robot.as_ref().map(|r| r.spec.ee_frame.clone()),
        poses: loaded
            .robot
            .as_ref()
            .map(|r| {
                r.spec
                    .poses
                    .keys()
                    .filter_map(|name| Some((name.clone(), r.pose_q(name).ok()?.iter().copied().collect())))
                    .collect()
            })
            .unwrap_or_default(),
        joints: model
            .joints()
            .iter()
            .enumerate()
            .map(|(i, j)| JointInfo {
                name: j.name.clone(),
                kind: j.kind.as_str(),
                group: group_of(i),
                idx_q: j.idx_q,
                idx_v: j.idx_v,
                lower: finite(j.limits.lower),
                upper: finite(j.limits.upper),
                effort: j.limits.effort,
                velocity: j.limits.velocity,
                damping: j.damping,
                friction: j.friction,
            })
            .collect(),
        frames: model
            .frames()
            .iter()
            .map(|f| FrameInfo { name: f.name.clone(), body: model.bodies()[f.body].name.clone(), kind: f.kind })
            .collect(),
    }
}

/// Human-readable `wqm model info`.
pub fn info_table(info: &ModelInfo) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "robot        {} ({})", info.name, info.source);
    let _ = writeln!(s, "nq, nv       {}, {}  (q = [x y z qx qy qz qw, joints], v = [v_base, w_base in base frame, joints])", info.nq, info.nv);
    let _ = writeln!(s, "total mass   {:.4} kg", info.total_mass_kg);
    if let Some(ee) = &info.ee_frame {
        let _ = writeln!(s, "EE frame     {ee}");
    }
    for (name, q) in &info.poses {
        let q: Vec<String> = q.iter().map(|x| format!("{x}")).collect();
        let _ = writeln!(s, "pose {name:<7} --q={}", q.join(","));
    }
    let _ = writeln!(s, "\n{:>3} {:<14} {:<10} {:<6} {:>9} {:>9} {:>8} {:>8}", "v", "joint", "kind", "group", "lower", "upper", "effort", "vel");
    let fmt = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.4}"));
    for j in &info.joints {
        let _ = writeln!(
            s,
            "{:>3} {:<14} {:<10} {:<6} {:>9} {:>9} {:>8.1} {:>8.1}",
            j.idx_v,
            j.name,
            j.kind,
            j.group.unwrap_or("-"),
            fmt(j.lower),
            fmt(j.upper),
            j.effort,
            j.velocity
        );
    }
    let _ = writeln!(s, "\nframes ({}):", info.frames.len());
    for f in &info.frames {
        let _ = writeln!(s, "  {:<18} on {:<12} ({:?})", f.name, f.body, f.kind);
    }
    s
}

/// Parses a comma-separated list of floats; `what` names it in errors.
pub fn parse_list(text: &str, what: &str) -> Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, t)| {
            t.trim().parse::<f64>().with_context(|| format!("{what}[{i}] = '{}' is not a number", t.trim()))
        })
        .collect()
}

/// One frame in `model eval`.
#[derive(Debug, Serialize)]
pub struct FrameEval {
    /// World position of the frame origin, m.
    pub position: [f64; 3],
    /// World orientation, `[qx, qy, qz, qw]`.
    pub quaternion_xyzw: [f64; 4],
    /// World-aligned frame Jacobian (6 x nv rows, linear rows first).
    pub jacobian_world_aligned: Vec<Vec<f64>>,
    /// World-aligned classical acceleration at zero generalized acceleration (linear first).
    pub jdot_v_world_aligned: [f64; 6],
}

/// The output of `wqm model eval`.
#[derive(Debug, Serialize)]
pub struct Eval {
    /// Joint names in model order (the order of q[7..] and v[6..]).
    pub joint_names: Vec<String>,
    /// M(q), nv x nv rows.
    pub mass_matrix: Vec<Vec<f64>>,
    /// h(q, v) = C(q, v) v + g(q).
    pub nonlinear_effects: Vec<f64>,
    /// g(q).
    pub gravity: Vec<f64>,
    /// Frames by name.
    pub frames: BTreeMap<String, FrameEval>,
}

/// Evaluates the algorithms at `q`, `v` (zero when `None`) for the named frames (all when `None`).
pub fn eval(model: &Model, q: &[f64], v: Option<&[f64]>, frames: Option<&[String]>) -> Result<Eval> {
    model.check_configuration(q)?;
    let v = match v {
        Some(v) => {
            model.check_velocity(v, "v")?;
            DVector::from_column_slice(v)
        }
        None => DVector::zeros(model.nv()),
    };
    let q = DVector::from_column_slice(q);
    let ids: Vec<usize> = match frames {
        Some(names) => names.iter().map(|n| model.frame_id(n)).collect::<Result<_, _>>()?,
        None => (0..model.frames().len()).collect(),
    };
    if ids.is_empty() {
        bail!("--frames is empty; valid frames: {}", model.frame_names().join(", "));
    }
    let mut data = wqm_models::Data::new(model);
    compute_all_terms(model, &mut data, &q, &v)?;
    let rows = |m: &nalgebra::DMatrix<f64>| (0..m.nrows()).map(|r| m.row(r).iter().copied().collect()).collect();
    let mut jac = Matrix6xX::zeros(model.nv());
    let mut out = BTreeMap::new();
    for id in ids {
        frame_jacobian(model, &data, id, ReferenceFrame::LocalWorldAligned, &mut jac)?;
        let acc = frame_classical_acceleration(model, &data, id, ReferenceFrame::LocalWorldAligned).to_vector();
        let o_m_f = &data.o_m_f[id];
        out.insert(
            model.frames()[id].name.clone(),
            FrameEval {
                position: o_m_f.translation.into(),
                quaternion_xyzw: o_m_f.quaternion_xyzw(),
                jacobian_world_aligned: (0..6).map(|r| jac.row(r).iter().copied().collect()).collect(),
                jdot_v_world_aligned: acc.into(),
            },
        );
    }
    Ok(Eval {
        joint_names: model.joint_names(),
        mass_matrix: rows(&data.mass_matrix),
        nonlinear_effects: data.nle.iter().copied().collect(),
        gravity: data.gravity.iter().copied().collect(),
        frames: out,
    })
}

/// Human-readable `wqm model eval`: per-dof h and g, M's diagonal, frame poses.
pub fn eval_table(model: &Model, e: &Eval) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let mut names: Vec<String> = ["vx", "vy", "vz", "wx", "wy", "wz"].iter().map(|x| format!("base {x}")).collect();
    names.extend(model.joint_names());
    let _ = writeln!(s, "{:>3} {:<14} {:>12} {:>12} {:>12}", "v", "dof", "M_ii", "h", "g");
    for (i, n) in names.iter().enumerate() {
        let _ = writeln!(s, "{i:>3} {n:<14} {:>12.6} {:>12.6} {:>12.6}", e.mass_matrix[i][i], e.nonlinear_effects[i], e.gravity[i]);
    }
    let _ = writeln!(s, "\n{:<18} {:>28} {:>40}", "frame", "position (m)", "quaternion [qx qy qz qw]");
    for (name, f) in &e.frames {
        let p = f.position;
        let q = f.quaternion_xyzw;
        let _ = writeln!(
            s,
            "{name:<18} [{:>8.4} {:>8.4} {:>8.4}] [{:>8.5} {:>8.5} {:>8.5} {:>8.5}]",
            p[0], p[1], p[2], q[0], q[1], q[2], q[3]
        );
    }
    s
}

//! `wqm policy eval` and `wqm policy inspect`: the raw network, for users checking their export.

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use wqm_policy::Network;

/// Reads one sample per line of comma-separated floats (no header; blank lines skipped).
pub fn read_rows(path: &Path) -> Result<Vec<Vec<f32>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| {
            l.split(',')
                .enumerate()
                .map(|(c, x)| {
                    x.trim().parse::<f32>().with_context(|| {
                        format!("{}: line {}, column {}: '{}' is not a number", path.display(), n + 1, c + 1, x.trim())
                    })
                })
                .collect()
        })
        .collect()
}

/// Evaluates `net` on the samples given per input name; writes one row per sample of the first
/// output. Every input of the network must be given, all with the same number of rows.
pub fn eval(net: &mut Network, inputs: &[(String, Vec<Vec<f32>>)], out: &mut dyn Write) -> Result<usize> {
    let mut ordered: Vec<&Vec<Vec<f32>>> = Vec::new();
    for info in &net.inputs {
        match inputs.iter().find(|(n, _)| n == &info.name) {
            Some((_, rows)) => ordered.push(rows),
            None => bail!(
                "no --input for '{}'; the network's inputs are {}",
                info.name,
                net.inputs.iter().map(|i| format!("{} ({} features)", i.name, i.features)).collect::<Vec<_>>().join(", ")
            ),
        }
    }
    for (name, _) in inputs {
        net.input_index(name)?;
    }
    let n = ordered[0].len();
    for (info, rows) in net.inputs.iter().zip(&ordered) {
        if rows.len() != n {
            bail!("input '{}' has {} rows, '{}' has {n}: give one row per sample", info.name, rows.len(), net.inputs[0].name);
        }
        if let Some((r, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != info.features) {
            bail!("input '{}', row {}: {} values, the network expects {}", info.name, r + 1, row.len(), info.features);
        }
    }
    for s in 0..n {
        let sample: Vec<&[f32]> = ordered.iter().map(|rows| rows[s].as_slice()).collect();
        let y = net.run(&sample)?.swap_remove(0);
        let line: Vec<String> = y.iter().map(|x| x.to_string()).collect();
        writeln!(out, "{}", line.join(","))?;
    }
    Ok(n)
}

/// Human-readable `wqm policy inspect`.
pub fn inspect(net: &Network) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "opset        {}", net.opset);
    let _ = writeln!(s, "producer     {}", if net.producer.is_empty() { "-" } else { &net.producer });
    let _ = writeln!(s, "operators    {}", net.operators.join(", "));
    for (kind, list) in [("input", &net.inputs), ("output", &net.outputs)] {
        for t in list {
            let _ = writeln!(s, "{kind:<12} {} [{}] ({} features per sample)", t.name, t.dims.join(", "), t.features);
        }
    }
    if net.metadata.is_empty() {
        let _ = writeln!(s, "metadata     -");
    }
    for (k, v) in &net.metadata {
        let _ = writeln!(s, "metadata     {k} = {v}");
    }
    s
}

/// One joint of the resolved contract, for `wqm policy inspect --deploy`.
#[derive(Debug, serde::Serialize)]
pub struct MappedJoint {
    /// Index in the policy's joint order.
    pub policy_index: usize,
    /// Joint name.
    pub name: String,
    /// Index in the model's joint order.
    pub model_index: usize,
    /// leg, wheel or arm.
    pub group: &'static str,
    /// Default position, rad.
    pub default_pos: f64,
    /// Action scale.
    pub action_scale: f64,
    /// Stiffness, N m/rad.
    pub kp: f64,
    /// Damping, N m s/rad.
    pub kd: f64,
    /// Torque limit, N m.
    pub torque_limit: f64,
}

/// The contract's joints mapped by name onto the model.
pub fn mapped_joints(robot: &wqm_models::Robot, c: &wqm_policy::Contract) -> Vec<MappedJoint> {
    c.joint_map
        .iter()
        .enumerate()
        .map(|(k, &j)| MappedJoint {
            policy_index: k,
            name: robot.model.joints()[j].name.clone(),
            model_index: j,
            group: if robot.ids.wheel.contains(&j) {
                "wheel"
            } else if robot.ids.arm.contains(&j) {
                "arm"
            } else {
                "leg"
            },
            default_pos: c.config.default_joint_pos[k],
            action_scale: c.scale[k],
            kp: c.config.kp[k],
            kd: c.config.kd[k],
            torque_limit: c.torque_limits[k],
        })
        .collect()
}

/// Human-readable resolved contract.
pub fn contract_table(robot: &wqm_models::Robot, c: &wqm_policy::Contract) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "\ncontract     decimation {}, observation {} ({}), history {} x {}",
        c.config.decimation,
        c.obs_dim,
        c.config.observation.iter().map(|t| format!("{:?}", t.name)).collect::<Vec<_>>().join(" "),
        c.config.history_length,
        c.history_frame_dim);
    let _ = writeln!(s, "{:>4} {:<10} {:>5} {:<6} {:>8} {:>7} {:>7} {:>6} {:>7}", "pol", "joint", "model", "group", "default", "scale", "kp", "kd", "limit");
    for m in mapped_joints(robot, c) {
        let _ = writeln!(s, "{:>4} {:<10} {:>5} {:<6} {:>8.3} {:>7.3} {:>7.1} {:>6.2} {:>7.1}",
            m.policy_index, m.name, m.model_index, m.group, m.default_pos, m.action_scale, m.kp, m.kd, m.torque_limit);
    }
    s
}

//! `wqm sim run`: hold a named pose with joint PD in the shared simulator and log every step.

use std::io::Write;

use anyhow::{bail, Result};
use wqm_models::Robot;
use wqm_sim::{PoseHold, Sim, SimSettings, Terrain};

/// Arguments of `wqm sim run`.
#[derive(Clone, Debug)]
pub struct RunArgs {
    /// Simulated duration, s.
    pub seconds: f64,
    /// Named pose to hold.
    pub pose: String,
    /// `flat` or `rough`.
    pub terrain: String,
    /// Seed of the rough terrain.
    pub seed: u64,
    /// Peak height of the rough terrain, m.
    pub amplitude_m: f64,
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// Physics steps taken.
    pub steps: usize,
    /// Final base height, m.
    pub final_base_z_m: f64,
    /// Horizontal distance of the base from its start, m.
    pub drift_m: f64,
    /// Wall-clock seconds spent stepping (not counting CSV formatting).
    pub wall_s: f64,
    /// A failure condition reached, if any.
    pub failure: Option<String>,
}

/// The CSV header: `t_s`, base pose, joint positions, wheel normal forces.
pub fn header(robot: &Robot) -> Vec<String> {
    let mut h: Vec<String> = ["t_s", "base_x_m", "base_y_m", "base_z_m", "base_qx", "base_qy", "base_qz", "base_qw"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(robot.model.joints().iter().map(|j| format!("q_{}_rad", j.name)));
    h.extend(robot.ids.wheel_centers.iter().map(|&f| format!("fz_{}_n", robot.model.frames()[f].name)));
    h
}

/// Runs the simulation, writing one CSV row per physics step to `out` when given.
pub fn run(robot: &Robot, args: &RunArgs, mut out: Option<&mut dyn Write>) -> Result<RunSummary> {
    if !(args.seconds > 0.0 && args.seconds.is_finite()) {
        bail!("--seconds must be a positive number, got {}", args.seconds);
    }
    let terrain = match args.terrain.as_str() {
        "flat" => Terrain::Flat,
        "rough" => Terrain::Rough { amplitude_m: args.amplitude_m, seed: args.seed, size_m: 20.0, resolution_m: 0.1 },
        other => bail!("unknown terrain '{other}'; valid: flat, rough"),
    };
    let target = robot.pose_q(&args.pose)?;
    let mut sim = Sim::new(robot, SimSettings::default(), terrain)?;
    sim.set_state(&target, &nalgebra::DVector::zeros(robot.model.nv()))?;
    let mut hold = PoseHold::new(robot, &args.pose)?;
    let (mut q, mut v) = sim.state();
    let mut tau = vec![0.0; robot.model.joints().len()];
    if let Some(w) = out.as_deref_mut() {
        writeln!(w, "{}", header(robot).join(","))?;
    }
    let steps = (args.seconds / sim.settings().dt_s).round() as usize;
    let mut wall = std::time::Duration::ZERO;
    let mut failure = None;
    let mut row = String::new();
    for _ in 0..steps {
        let start = std::time::Instant::now();
        sim.state_into(&mut q, &mut v);
        hold.torques(&robot.model, &q, &v, &mut tau);
        sim.step(&tau)?;
        wall += start.elapsed();
        let r = sim.readout();
        if failure.is_none() {
            failure = r.failure.map(|f| format!("{f:?} at t = {:.3} s", r.t_s));
        }
        if let Some(w) = out.as_deref_mut() {
            use std::fmt::Write as _;
            row.clear();
            let _ = write!(row, "{}", r.t_s);
            for x in r.q.iter() {
                let _ = write!(row, ",{x}");
            }
            for f in &r.wheel_normal_force_n {
                let _ = write!(row, ",{}", f.z);
            }
            writeln!(w, "{row}")?;
        }
    }
    let (q, _) = sim.state();
    Ok(RunSummary {
        steps,
        final_base_z_m: q[2],
        drift_m: ((q[0] - target[0]).powi(2) + (q[1] - target[1]).powi(2)).sqrt(),
        wall_s: wall.as_secs_f64(),
        failure,
    })
}

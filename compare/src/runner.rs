//! One trial of one controller in the shared simulator: the comparison's inner loop.
//!
//! Every physics step (2 ms): read the state, add the scenario's sensor noise to what the
//! controller measures, give it the command (the target of that time and the seed's
//! `eps_ref`), check its torques, step the simulator, check the seed's failure conditions.
//! Every `log_every` physics steps (default 10: 50 Hz, legged_gym's policy rate) one row of
//! `steps.csv` is written and the same values feed the metrics, so `trials.csv` is what a
//! notebook recomputes from `steps.csv`.
//!
//! A controller error or a fallback that lasts `fallback_fail_s` ends the trial as a failure with
//! its reason; the run goes on with the next trial.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::{DVector, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wqm_models::{
    ControlStatus, Controller, Data, EeCommand, EpsRefSchedule, Measurement, PhaseVariable, Robot,
    SE3,
};
use wqm_policy::rfm::{target_bearing, wheel_load_share, Rfm, RfmInput, RfmSettings};
use wqm_policy::{Contract, Network, PolicyController};
use wqm_sim::{Sim, SimSettings};
use wqm_wbc::{Mode, WbcController, WbcSettings};

use crate::metrics::{PoseError, StepSample, TrialMetrics};
use crate::output::TrialRow;
use crate::scenario::{Scenario, Trial};

/// The controllers `wqm compare` knows, as written on the command line.
pub const CONTROLLER_CHOICES: &str = "hqp, wqp, rfm (the bundled policy), policy:FILE.onnx[+ENCODER.onnx][@DEPLOY.toml]";

/// A controller to put through the scenarios.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerSpec {
    /// The hierarchical whole-body QP.
    Hqp,
    /// The weighted whole-body QP.
    Wqp,
    /// An ONNX policy.
    Policy(PolicySpec),
    /// A policy bundled with the binary (`models/policies/`): `rfm`.
    Bundled(&'static wqm_models::policies::BundledPolicy),
}

/// An ONNX policy: the actor, an optional history encoder and the deploy contract.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicySpec {
    /// Name in tables and CSV (the actor file's stem).
    pub name: String,
    /// The actor (or one-graph student) ONNX file.
    pub actor: PathBuf,
    /// The history encoder of a two-file student.
    pub encoder: Option<PathBuf>,
    /// Deploy TOML (default: the actor's `.toml` beside it, else the ONNX metadata).
    pub deploy: Option<PathBuf>,
}

impl ControllerSpec {
    /// Parses a comma-separated list; names must be unique.
    pub fn parse_list(list: &str) -> Result<Vec<Self>> {
        let specs = list
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(Self::parse)
            .collect::<Result<Vec<_>>>()?;
        if specs.is_empty() {
            bail!("no controllers given; valid: {CONTROLLER_CHOICES}");
        }
        for (i, a) in specs.iter().enumerate() {
            if specs[..i].iter().any(|b| b.name() == a.name()) {
                bail!(
                    "controller name '{}' appears twice (a policy is named after its file's stem)",
                    a.name()
                );
            }
        }
        Ok(specs)
    }

    /// Parses one controller.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "hqp" => return Ok(Self::Hqp),
            "wqp" => return Ok(Self::Wqp),
            _ => {}
        }
        if let Some(p) = wqm_models::policies::bundled(s) {
            return Ok(Self::Bundled(p));
        }
        let Some(rest) = s.strip_prefix("policy:") else {
            bail!("unknown controller '{s}'; valid: {CONTROLLER_CHOICES}");
        };
        let (files, deploy) = match rest.split_once('@') {
            Some((f, d)) => (f, Some(PathBuf::from(d))),
            None => (rest, None),
        };
        let (actor, encoder) = match files.split_once('+') {
            Some((a, e)) => (PathBuf::from(a), Some(PathBuf::from(e))),
            None => (PathBuf::from(files), None),
        };
        if actor.extension().is_none_or(|e| e != "onnx") {
            bail!("controller '{s}': expected an .onnx file after 'policy:'; valid: {CONTROLLER_CHOICES}");
        }
        let name = actor
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self::Policy(PolicySpec {
            name,
            actor,
            encoder,
            deploy,
        }))
    }

    /// Name in tables and CSV.
    pub fn name(&self) -> &str {
        match self {
            Self::Hqp => "hqp",
            Self::Wqp => "wqp",
            Self::Policy(p) => &p.name,
            Self::Bundled(p) => p.name,
        }
    }

    /// As written on the command line.
    pub fn spec_string(&self) -> String {
        match self {
            Self::Hqp | Self::Wqp | Self::Bundled(_) => self.name().to_string(),
            Self::Policy(p) => {
                let mut s = format!("policy:{}", p.actor.display());
                if let Some(e) = &p.encoder {
                    let _ = write!(s, "+{}", e.display());
                }
                if let Some(d) = &p.deploy {
                    let _ = write!(s, "@{}", d.display());
                }
                s
            }
        }
    }

    /// The controller, ready for a trial.
    pub fn build(&self, robot: &Robot, wbc: &WbcSettings) -> Result<Ctrl> {
        Ok(match self {
            Self::Hqp => Ctrl::Wbc(Box::new(WbcController::new(
                robot,
                Mode::Hierarchical,
                wbc.clone(),
            )?)),
            Self::Wqp => Ctrl::Wbc(Box::new(WbcController::new(
                robot,
                Mode::Weighted,
                wbc.clone(),
            )?)),
            Self::Bundled(p) => {
                let origin = format!("bundled policy {} ({})", p.name, p.path);
                let actor = Network::from_bytes(p.actor).with_context(|| origin.clone())?;
                let encoder = p.encoder.map(Network::from_bytes).transpose().with_context(|| format!("{origin}: encoder"))?;
                let contract = Contract::from_toml(p.deploy, &format!("{}/deploy.toml", p.path), robot)?;
                Ctrl::Policy(Box::new(PolicyController::new(p.name, robot, contract, actor, encoder)?))
            }
            Self::Policy(p) => {
                let actor = Network::load(&p.actor)
                    .with_context(|| format!("policy {}", p.actor.display()))?;
                let encoder = p
                    .encoder
                    .as_ref()
                    .map(Network::load)
                    .transpose()
                    .context("policy encoder")?;
                let beside = p.actor.with_extension("toml");
                let deploy = p
                    .deploy
                    .clone()
                    .or_else(|| beside.exists().then_some(beside));
                let contract = match &deploy {
                    Some(path) => {
                        let text = std::fs::read_to_string(path).with_context(|| format!("reading deploy file {}", path.display()))?;
                        Contract::from_toml(&text, &path.display().to_string(), robot)?
                    }
                    None => match Contract::from_metadata(&actor.metadata, robot) {
                        Some(c) => c?,
                        None => bail!(
                            "policy {}: no deploy contract: give policy:FILE.onnx@DEPLOY.toml, put {} beside it, or carry it in the ONNX metadata",
                            p.actor.display(),
                            p.actor.with_extension("toml").display()
                        ),
                    },
                };
                Ctrl::Policy(Box::new(PolicyController::new(
                    &p.name, robot, contract, actor, encoder,
                )?))
            }
        })
    }
}

/// A built controller, with what the comparison reads besides the torques.
pub enum Ctrl {
    /// A whole-body QP controller.
    Wbc(Box<WbcController>),
    /// A learned policy.
    Policy(Box<PolicyController>),
}

impl Ctrl {
    fn as_controller(&mut self) -> &mut dyn Controller {
        match self {
            Ctrl::Wbc(c) => c.as_mut(),
            Ctrl::Policy(c) => c.as_mut(),
        }
    }

    /// `(solve time s, iterations, solver status)` of the last call, for QP controllers.
    fn solve(&self) -> Option<(f64, u32, &'static str)> {
        match self {
            Ctrl::Wbc(c) => {
                let s = c.status();
                Some((s.solve_time_s, s.iterations, s.solver_status))
            }
            Ctrl::Policy(_) => None,
        }
    }
}

/// How trials run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOptions {
    /// Physics steps per logged row and metrics sample (default 10: 50 Hz).
    pub log_every: usize,
    /// Write `steps.csv` rows (default true).
    pub steps: bool,
    /// Write `states.csv` rows: configuration, torques and wheel normal forces at every logged
    /// step, what a replay draws (default false).
    pub states: bool,
    /// Write wall-clock columns (solve times, wall seconds); off, they are empty and the files
    /// are byte-identical from run to run.
    pub timing: bool,
    /// Settings of both QP controllers.
    pub wbc: WbcSettings,
    /// Simulator settings.
    pub sim: SimSettings,
    /// A fallback lasting this long ends the trial as a failure, s (default 0.1).
    pub fallback_fail_s: f64,
    /// Physics steps per QP controller call, torques held in between (default 1: 500 Hz).
    pub wbc_decimation: usize,
    /// The RFM reward every controller is scored with (at each logged step).
    pub rfm: RfmSettings,
}

impl Default for RunOptions {
    fn default() -> Self {
        let mut wbc = WbcSettings::default();
        // The solver's wall-time limit would make results depend on the machine's load; the
        // iteration limit still bounds every solve.
        wbc.solver.time_limit_s = 1.0;
        Self {
            log_every: 10,
            steps: true,
            states: false,
            timing: true,
            wbc,
            sim: SimSettings::default(),
            fallback_fail_s: 0.1,
            wbc_decimation: 1,
            rfm: RfmSettings::default(),
        }
    }
}

/// What one trial of one controller produced.
#[derive(Clone, Debug)]
pub struct TrialOutput {
    /// Its row of `trials.csv` (wall times filled only with timing on).
    pub row: TrialRow,
    /// Its `steps.csv` rows (empty when not logged).
    pub steps_csv: String,
    /// Its `states.csv` rows (empty unless `RunOptions::states`).
    pub states_csv: String,
    /// `(t, d_p, d_theta)` at every logged step (for the plots).
    pub series: Vec<(f64, f64, f64)>,
    /// Wall time in the simulator, s.
    pub sim_wall_s: f64,
    /// Wall time in the controller, s.
    pub ctrl_wall_s: f64,
}

/// Columns of `steps.csv`.
pub const STEP_COLUMNS: &[&str] = &[
    "controller",
    "scenario",
    "trial",
    "seed",
    "t_s",
    "ee_x_m",
    "ee_y_m",
    "ee_z_m",
    "ee_qx",
    "ee_qy",
    "ee_qz",
    "ee_qw",
    "target_x_m",
    "target_y_m",
    "target_z_m",
    "target_qx",
    "target_qy",
    "target_qz",
    "target_qw",
    "ee_pos_err_m",
    "ee_rot_err_rad",
    "ee_rot_err_frob",
    "se3_dist",
    "base_x_m",
    "base_y_m",
    "base_z_m",
    "base_qx",
    "base_qy",
    "base_qz",
    "base_qw",
    "phase_d",
    "eps_ref",
    "power_w",
    "nominal_dev_m",
    "rfm_reward",
    "rfm_e_cb",
    "target_index",
    "qp_solve_time_us",
    "qp_iterations",
    "solver_status",
    "status",
];

/// Columns of `states.csv`: what a replay needs, one row per logged step.
pub fn state_columns(robot: &Robot) -> Vec<String> {
    let mut h: Vec<String> = ["controller", "scenario", "trial", "seed", "t_s", "base_x_m", "base_y_m", "base_z_m", "base_qx", "base_qy", "base_qz", "base_qw"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(robot.model.joints().iter().map(|j| format!("q_{}_rad", j.name)));
    h.extend(robot.model.joints().iter().map(|j| format!("tau_{}_nm", j.name)));
    h.extend(robot.ids.wheel_centers.iter().map(|&f| format!("fz_{}_n", robot.model.frames()[f].name)));
    h
}

/// Quaternion `[qx, qy, qz, qw]` with `qw >= 0` (one of the two signs, always the same).
fn quat(r: &SE3) -> [f64; 4] {
    let q = r.quaternion_xyzw();
    if q[3] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    }
}

/// Text of a CSV cell: no commas, quotes or line breaks.
pub fn clean_cell(s: &str) -> String {
    s.chars()
        .map(|c| {
            if matches!(c, ',' | '"' | '\n' | '\r') {
                ';'
            } else {
                c
            }
        })
        .collect()
}

/// The EE pose and the wheel-centre xy in the base frame at `q`.
struct Kin {
    data: Data,
}

impl Kin {
    fn wheel_xy(&mut self, robot: &Robot, q: &DVector<f64>, out: &mut Vec<Vector2<f64>>) {
        robot.wheel_xy_in_base(&mut self.data, q, out);
    }
}

/// Placements of the stand pose: `(world_from_base, world_from_ee, wheel xy in the base frame)`.
pub fn stand_placements(robot: &Robot) -> Result<(SE3, SE3, Vec<Vector2<f64>>)> {
    let q = robot.pose_q("stand")?;
    let mut kin = Kin {
        data: Data::new(&robot.model),
    };
    let mut xy = Vec::new();
    kin.wheel_xy(robot, &q, &mut xy);
    Ok((
        kin.data.o_m_f[robot.ids.base_frame],
        kin.data.o_m_f[robot.ids.ee_frame],
        xy,
    ))
}

fn se3_distance(a: &SE3, b: &SE3) -> f64 {
    PoseError::between(a, b).se3_distance()
}

/// Runs one controller through one trial.
pub fn run_trial(
    robot: &Robot,
    scenario: &Scenario,
    trial: &Trial,
    spec: &ControllerSpec,
    opts: &RunOptions,
) -> Result<TrialOutput> {
    let name = spec.name().to_string();
    let mut out = TrialOutput {
        row: TrialRow {
            controller: name.clone(),
            scenario: scenario.name.clone(),
            trial: trial.trial,
            seed: trial.seed,
            summary: TrialMetrics::new(0.0, vec![]).finish(),
            failure_t_s: None,
            duration_s: scenario.duration_s,
            payload_kg: trial.payload_kg,
            friction_factor: trial.friction_factor,
            pushes: trial.pushes.len(),
            sim_wall_s: None,
            ctrl_wall_s: None,
        },
        steps_csv: String::new(),
        states_csv: String::new(),
        series: Vec::new(),
        sim_wall_s: 0.0,
        ctrl_wall_s: 0.0,
    };
    let (_, _, nominal_xy) = stand_placements(robot)?;

    let mut sim = Sim::new(robot, opts.sim.clone(), trial.terrain.clone())?;
    let q0 = robot.pose_q("stand")?;
    sim.set_state(&q0, &DVector::zeros(robot.model.nv()))?;
    let start_ee = sim.readout().world_from_ee;
    let mut schedule = EpsRefSchedule {
        eps_0: se3_distance(&trial.targets.at(0.0), &start_ee),
        speed: scenario.eps_speed,
    };
    let duration_s = scenario.trial_duration_s(schedule.eps_0);
    out.row.duration_s = duration_s;
    let mut metrics = TrialMetrics::new(duration_s - scenario.hold_window_s, nominal_xy.clone());
    for p in &trial.pushes {
        sim.add_push(*p);
    }
    if trial.payload_kg > 0.0 {
        sim.set_payload(trial.payload_kg)?;
    }
    if trial.friction_factor != 1.0 {
        sim.set_ground_friction(trial.friction_factor)?;
    }

    let mut ctrl = match spec.build(robot, &opts.wbc) {
        Ok(c) => c,
        Err(e) => {
            metrics.fail(clean_cell(&format!("controller_error: {e:#}")));
            out.row.failure_t_s = Some(0.0);
            out.row.summary = metrics.finish();
            return Ok(out);
        }
    };
    let phase = PhaseVariable::from_arm_span(robot.spec.arm_span_m);
    let nj = robot.model.joints().len();
    let dt = sim.settings().dt_s;
    let steps = (duration_s / dt).round() as usize;
    // QP controllers may run every `wbc_decimation` physics steps (torques held in between);
    // policies are called every step (their PD runs at the physics rate, their network at
    // their own decimation).
    let period = match ctrl {
        Ctrl::Wbc(_) => opts.wbc_decimation.max(1),
        Ctrl::Policy(_) => 1,
    };
    let fallback_limit = (opts.fallback_fail_s / (dt * period as f64)).ceil().max(1.0) as usize;
    let mut last_solve = None;
    let mut last_status_ok = true;
    let mut rfm = Rfm::new(opts.rfm.clone(), robot.spec.arm_span_m).map_err(anyhow::Error::msg)?;
    let arm_static: Vec<f64> = {
        let stow = robot.pose_q("stow")?;
        robot.ids.arm.iter().map(|&j| stow[robot.model.joints()[j].idx_q]).collect()
    };
    let mut arm_q = vec![0.0; arm_static.len()];
    let tau_limit: Vec<f64> = robot.model.joints().iter().map(|j| j.limits.effort).collect();
    let (mut q, mut v) = sim.state();
    let (mut qm, mut vm) = (q.clone(), v.clone());
    let mut noise_rng = ChaCha8Rng::seed_from_u64(trial.noise_seed);
    let noisy = trial.noise.is_active();
    let mut tau = vec![0.0; nj];
    let mut kin = Kin {
        data: Data::new(&robot.model),
    };
    let mut wheel_xy = Vec::new();
    let mut segment = 0;
    let mut segment_start = 0.0;
    let mut consecutive_fallbacks = 0usize;
    let mut last_reason = String::new();
    {
        let (contact, _) = sim.wheel_contacts();
        ctrl.as_controller().reset(&Measurement {
            t_s: 0.0,
            q: &q,
            v: &v,
            wheel_contact: &contact,
        });
    }
    for k in 0..steps {
        let t = k as f64 * dt;
        sim.state_into(&mut q, &mut v);
        let (contact, _) = sim.wheel_contacts();
        qm.copy_from(&q);
        vm.copy_from(&v);
        if noisy {
            let n = &trial.noise;
            let mut u = |a: f64| {
                if a > 0.0 {
                    noise_rng.random_range(-a..=a)
                } else {
                    0.0
                }
            };
            for i in 7..qm.len() {
                qm[i] += u(n.joint_pos_rad);
            }
            for i in 0..vm.len() {
                vm[i] += u(match i {
                    0..=2 => n.base_lin_vel_m_s,
                    3..=5 => n.base_ang_vel_rad_s,
                    _ => n.joint_vel_rad_s,
                });
            }
        }
        let seg = trial.targets.segment(t);
        let target = trial.targets.at(t);
        if seg != segment {
            // The target moved: eps_ref restarts from the measured distance (the seed's cycle).
            segment = seg;
            segment_start = t;
            schedule.eps_0 = se3_distance(&target, &sim.readout().world_from_ee);
            metrics.start_segment(t);
            rfm.reset();
        }
        let command = EeCommand {
            world_from_target: target,
            eps_ref: schedule.at(t - segment_start),
        };
        let m = Measurement {
            t_s: t,
            q: &qm,
            v: &vm,
            wheel_contact: &contact,
        };
        if k % period == 0 {
            let c0 = Instant::now();
            let status = ctrl.as_controller().control(&m, &command, &mut tau);
            out.ctrl_wall_s += c0.elapsed().as_secs_f64();
            last_solve = ctrl.solve();
            let fallback = matches!(status, ControlStatus::Fallback(_));
            metrics.record_control(last_solve.map(|s| s.0), fallback);
            last_status_ok = !fallback;
            match status {
                ControlStatus::Ok => consecutive_fallbacks = 0,
                ControlStatus::Fallback(why) => {
                    consecutive_fallbacks += 1;
                    last_reason = why;
                }
            }
        }
        let bad_torque = tau
            .iter()
            .zip(robot.model.joints())
            .position(|(x, j)| !x.is_finite() || x.abs() > j.limits.effort + 1e-9);
        if let Some(i) = bad_torque {
            metrics.fail(format!(
                "controller_error: torque {} on {} outside its limit",
                tau[i],
                robot.model.joints()[i].name
            ));
            out.row.failure_t_s = Some(t);
            break;
        }
        if consecutive_fallbacks >= fallback_limit {
            metrics.fail(clean_cell(&format!("controller_fallback: {last_reason}")));
            out.row.failure_t_s = Some(t);
            break;
        }
        let s0 = Instant::now();
        sim.step(&tau)?;
        out.sim_wall_s += s0.elapsed().as_secs_f64();
        let failure = sim.readout().failure;
        let log = (k + 1) % opts.log_every == 0;
        if log || failure.is_some() {
            let r = sim.readout();
            // Time as k dt, rounded to the microsecond (the simulator's running sum drifts in
            // the last bits, which would show in every row).
            let t_log = ((k + 1) as f64 * dt * 1e6).round() / 1e6;
            kin.wheel_xy(robot, &r.q, &mut wheel_xy);
            let qdot = r.v.rows(6, nj);
            let sample = StepSample {
                t_s: t_log,
                tau_nm: &r.tau_nm,
                qdot: qdot.as_slice(),
                world_from_ee: r.world_from_ee,
                world_from_target: target,
                wheel_xy_base: &wheel_xy,
            };
            metrics.push(&sample);
            let e = PoseError::between(&target, &r.world_from_ee);
            out.series.push((t_log, e.position_m, e.angle_rad));
            let dev: f64 = wheel_xy.iter().zip(&nominal_xy).map(|(p, n)| (p - n).norm()).sum();
            for (a, &j) in arm_q.iter_mut().zip(&robot.ids.arm) {
                *a = r.q[robot.model.joints()[j].idx_q];
            }
            let reward = rfm.step(&RfmInput {
                d_p: e.position_m,
                d_theta_frobenius: e.frobenius,
                eps_ref: command.eps_ref,
                all_wheels_contact: r.wheel_contact.iter().all(|c| *c),
                collision: r.base_collision || r.ee_collision,
                alive: failure.is_none(),
                arm_q: &arm_q,
                arm_q_static: &arm_static,
                action: match &ctrl {
                    Ctrl::Policy(p) => Some(p.last_action()),
                    Ctrl::Wbc(_) => None,
                },
                tau: &r.tau_nm,
                qdot: qdot.as_slice(),
                tau_limit: &tau_limit,
                base_angular_velocity_sq: r.base_angular_velocity.norm_squared(),
                base_linear_velocity_xy_sq: r.v[0].powi(2) + r.v[1].powi(2),
                projected_gravity_xy_sq: r.projected_gravity.x.powi(2) + r.projected_gravity.y.powi(2),
                nominal_dev_m: dev,
                target_bearing_rad: {
                    let base = wqm_models::base_placement(&r.q);
                    target_bearing(&base.rotation, &base.translation, &target.translation)
                },
                wheel_load_share: wheel_load_share(r.wheel_normal_force_n.iter().map(|f| f.z)),
            });
            metrics.add_reward(reward.total);
            if opts.states {
                let row = &mut out.states_csv;
                let _ = write!(row, "{name},{},{},{},{t_log}", scenario.name, trial.trial, trial.seed);
                for x in r.q.iter().chain(r.tau_nm.iter()) {
                    let _ = write!(row, ",{x}");
                }
                for f in &r.wheel_normal_force_n {
                    let _ = write!(row, ",{}", f.z);
                }
                row.push('\n');
            }
            if opts.steps {
                let power: f64 = r
                    .tau_nm
                    .iter()
                    .zip(qdot.iter())
                    .map(|(a, b)| (a * b).abs())
                    .sum();
                let dev: f64 = wheel_xy
                    .iter()
                    .zip(&nominal_xy)
                    .map(|(p, n)| (p - n).norm())
                    .sum();
                let row = &mut out.steps_csv;
                let _ = write!(
                    row,
                    "{name},{},{},{},{}",
                    scenario.name, trial.trial, trial.seed, t_log
                );
                let ee = &r.world_from_ee;
                let sign = if r.q[6] < 0.0 { -1.0 } else { 1.0 };
                let base_q = [sign * r.q[3], sign * r.q[4], sign * r.q[5], sign * r.q[6]];
                for x in ee
                    .translation
                    .iter()
                    .chain(quat(ee).iter())
                    .chain(target.translation.iter())
                    .chain(quat(&target).iter())
                {
                    let _ = write!(row, ",{x}");
                }
                let _ = write!(
                    row,
                    ",{},{},{},{}",
                    e.position_m,
                    e.angle_rad,
                    e.frobenius,
                    e.se3_distance()
                );
                for x in r.q.rows(0, 3).iter().chain(base_q.iter()) {
                    let _ = write!(row, ",{x}");
                }
                let _ = write!(
                    row,
                    ",{},{},{power},{dev},{},{},{segment}",
                    phase.d(command.eps_ref),
                    command.eps_ref,
                    reward.total,
                    reward.e_cb
                );
                match last_solve {
                    Some((st, it, ss)) => {
                        if opts.timing {
                            let _ = write!(row, ",{}", st * 1e6);
                        } else {
                            row.push(',');
                        }
                        let _ = write!(row, ",{it},{ss}");
                    }
                    None => row.push_str(",,,"),
                }
                let _ = writeln!(row, ",{}", if last_status_ok { "ok" } else { "fallback" });
            }
        }
        if let Some(f) = failure {
            metrics.fail(failure_name(f));
            out.row.failure_t_s = Some(((k + 1) as f64 * dt * 1e6).round() / 1e6);
            break;
        }
    }
    out.row.summary = metrics.finish();
    if opts.timing {
        out.row.sim_wall_s = Some(out.sim_wall_s);
        out.row.ctrl_wall_s = Some(out.ctrl_wall_s);
    } else {
        out.row.summary.qp_solve_mean_us = None;
        out.row.summary.qp_solve_max_us = None;
    }
    Ok(out)
}

/// The seed's failure conditions, as written in `failure_reason`.
pub fn failure_name(f: wqm_sim::Failure) -> &'static str {
    match f {
        wqm_sim::Failure::Tipped => "tipped",
        wqm_sim::Failure::BaseTooLow => "base_too_low",
        wqm_sim::Failure::BaseCollision => "base_collision",
        wqm_sim::Failure::EeCollision => "ee_collision",
    }
}

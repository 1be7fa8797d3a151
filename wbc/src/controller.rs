//! The robot-side controller: measure -> formulate -> solve -> extract, with a defined fallback.

use std::time::Instant;

use nalgebra::DVector;
use wqm_models::{ControlStatus, Controller, EeCommand, Measurement, PhaseVariable, Robot};

use crate::error::WbcError;
use crate::formulation::{status_usable, Declined, Hqp, HqpEnd, TaskRows, Wqp};
use crate::kinematics::TickData;
use crate::layout::Layout;
use crate::plan::{Planner, References};
use crate::qp::SolveFailure;
use crate::settings::{HierarchyTurns, WbcSettings};
use crate::skid::Skid;
use crate::tasks::{fill_task, torque_row, Structure, TaskConstants, TaskInput, TaskKind, N_TASKS};

/// Weighted (one QP) or hierarchical (strict priorities).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// One QP, tasks weighted.
    Weighted,
    /// A sequence of QPs, one per level of `hqp.levels`.
    Hierarchical,
}

/// Solver outcome of a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolverOutcome {
    /// Every QP solved to full accuracy.
    Solved,
    /// At least one QP ended `AlmostSolved` (reduced accuracy), accepted by the settings.
    AlmostSolved,
    /// A level of the hierarchy below the first failed (`hqp.keep_levels_above`): its tasks
    /// were left out of the tick, the levels below solved without them, and every hard
    /// constraint holds; [`WbcStatus::truncated`] says which level failed and how.
    Truncated,

    /// A QP failed; the torques are the fallback's.
    Failed,
    /// The tick did not reach the solver (bad input); the torques are the fallback's.
    NotRun,
}

/// Everything a tick reports.
#[derive(Clone, Debug, PartialEq)]
pub struct WbcStatus {
    /// Solver outcome.
    pub outcome: SolverOutcome,
    /// Clarabel's status of the last QP run (`Debug` name), e.g. `Solved`.
    pub solver_status: &'static str,
    /// Interior-point iterations, summed over the QPs of the tick.
    pub iterations: u32,
    /// Number of QPs solved this tick.
    pub qps: usize,
    /// Of those, the QPs solved directly, no inequality binding (`solver.direct_first`).
    pub direct_qps: usize,
    /// The last QP of the tick whose direct solve was declined, and the constraint its
    /// solution broke most (`None`: every QP was solved directly, or `direct_first` is off).
    pub direct_declined: Option<Declined>,
    /// Wall time of the solves, s (formulation excluded).
    pub solve_time_s: f64,
    /// Wall time of the whole tick, s.
    pub tick_time_s: f64,
    /// The seed's phase `D(eps_ref)`.
    pub phase_d: f64,
    /// `eps_ref` of the command.
    pub eps_ref: f64,
    /// Residual `||A x - b||` of each task (order of [`TaskKind::ALL`]).
    pub residuals: [f64; N_TASKS],
    /// The wheels slide this tick (skid steering).
    pub skidding: bool,
    /// The trunk reference of the tick: world x and y (m), yaw (rad), their rates (m/s, rad/s),
    /// `[x, y, yaw, vx, vy, yaw_rate]`.
    pub trunk_reference: [f64; 6],
    /// The weight of the centre-of-mass task this tick (`com.weight`, or on the way to
    /// `com.weight_beyond` for a target beyond the arm's reach).
    pub com_weight: f64,

    /// The hierarchy levels that failed, and how, when the outcome is `Truncated`
    /// (`"QP 2: MaxIterations"`, several joined by `"; "`).
    pub truncated: Option<String>,
    /// Why the torques are the fallback's, if they are.
    pub fallback: Option<String>,
}

impl Default for WbcStatus {
    fn default() -> Self {
        Self {
            outcome: SolverOutcome::NotRun,
            solver_status: "Unsolved",
            iterations: 0,
            qps: 0,
            direct_qps: 0,
            direct_declined: None,
            solve_time_s: 0.0,
            tick_time_s: 0.0,
            phase_d: 0.0,
            eps_ref: 0.0,
            residuals: [0.0; N_TASKS],
            skidding: false,
            trunk_reference: [0.0; 6],
            com_weight: 0.0,
            truncated: None,
            fallback: None,
        }
    }
}

impl WbcStatus {
    /// Residual of the named task.
    pub fn residual(&self, kind: TaskKind) -> f64 {
        self.residuals[kind as usize]
    }
}

/// Appends one QP's failure to the tick's (`"QP 1: MaxIterations; QP 3: ..."`).
fn add_failure(failed: &mut Option<String>, what: std::fmt::Arguments<'_>) {
    use std::fmt::Write;
    let text = failed.get_or_insert_with(String::new);
    if !text.is_empty() {
        text.push_str("; ");
    }
    let _ = text.write_fmt(what);
}

fn status_name(s: clarabel::solver::SolverStatus) -> &'static str {
    use clarabel::solver::SolverStatus as S;
    match s {
        S::Unsolved => "Unsolved",
        S::Solved => "Solved",
        S::PrimalInfeasible => "PrimalInfeasible",
        S::DualInfeasible => "DualInfeasible",
        S::AlmostSolved => "AlmostSolved",
        S::AlmostPrimalInfeasible => "AlmostPrimalInfeasible",
        S::AlmostDualInfeasible => "AlmostDualInfeasible",
        S::MaxIterations => "MaxIterations",
        S::MaxTime => "MaxTime",
        S::NumericalError => "NumericalError",
        S::InsufficientProgress => "InsufficientProgress",
        S::CallbackTerminated => "CallbackTerminated",
    }
}

enum Problem {
    Weighted(Box<Wqp>),
    /// The hierarchy, and the weighted QP it solves while the wheels slide
    /// (`skid.hierarchy_turns = "weighted"`, with `skid.hierarchical`).
    Hierarchical(Box<Hqp>, Option<Box<Wqp>>),
}

/// A whole-body QP controller for the 6D EE task; implements [`Controller`].
pub struct WbcController {
    name: String,
    robot: Robot,
    settings: WbcSettings,
    tick: TickData,
    planner: Planner,
    skid: Skid,
    /// Skid steering applies to this controller (`skid.enabled`, and for the hierarchy
    /// `skid.hierarchical`).
    skid_allowed: bool,
    constants: TaskConstants,
    task_rows: TaskRows,
    problem: Problem,
    phys: Layout,
    solution: DVector<f64>,
    last_good: Vec<f64>,
    fallback_ticks: u32,
    status: WbcStatus,
    effort: Vec<f64>,
}

impl WbcController {
    /// A controller for `robot` in `mode`, with `settings` (validated here).
    pub fn new(robot: &Robot, mode: Mode, settings: WbcSettings) -> Result<Self, WbcError> {
        settings.validate().map_err(|message| WbcError::Settings { origin: "settings".to_string(), message })?;
        let model = &robot.model;
        if robot.ids.wheel.is_empty() {
            return Err(WbcError::Structure { what: "wheels", expected: "at least one wheel".to_string(), found: "none".to_string() });
        }
        let st = Structure::new(robot);
        let phys = Layout::new(model.nv(), robot.ids.wheel.len(), 0);
        let task_rows = TaskRows::new(robot, &st, &phys);
        let problem = match mode {
            Mode::Weighted => Problem::Weighted(Box::new(Wqp::new(robot, &settings, &st, &task_rows))),
            Mode::Hierarchical => Problem::Hierarchical(
                Box::new(Hqp::new(robot, &settings, &st, &task_rows)),
                (settings.skid.in_hierarchy() == Some(HierarchyTurns::Weighted)).then(|| Box::new(Wqp::new(robot, &settings, &st, &task_rows))),
            ),
        };
        let phase = PhaseVariable {
            mu: settings.phase.mu_arm_spans * robot.spec.arm_span_m,
            l: settings.phase.l_arm_spans * robot.spec.arm_span_m,
        };
        let nj = model.joints().len();
        let constants = TaskConstants::new(robot)?;
        let skid_allowed = if mode == Mode::Weighted { settings.skid.enabled } else { settings.skid.in_hierarchy().is_some() };
        let planner = Planner::new(settings.drive.clone(), settings.ee.clone(), phase).with_nominal_ee_rotation(constants.ee_in_base);
        let planner = if skid_allowed && settings.skid.drive_waits { planner.with_turn_wait() } else { planner };
        Ok(Self {
            name: match mode {
                Mode::Weighted => "wqp".to_string(),
                Mode::Hierarchical => "hqp".to_string(),
            },
            robot: robot.clone(),
            planner,
            constants,
            skid: Skid::new(robot.ids.wheel.len()),
            skid_allowed,
            tick: TickData::new(robot)?,
            task_rows,
            problem,
            phys,
            solution: DVector::zeros(phys.n()),
            last_good: vec![0.0; nj],
            fallback_ticks: 0,
            status: WbcStatus::default(),
            effort: model.joints().iter().map(|j| j.limits.effort).collect(),
            settings,
        })
    }

    /// Renames the controller (for tables).
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// The status of the last tick.
    pub fn status(&self) -> &WbcStatus {
        &self.status
    }

    /// The settings.
    pub fn settings(&self) -> &WbcSettings {
        &self.settings
    }

    /// This tick's model quantities (after a call).
    pub fn tick_data(&self) -> &TickData {
        &self.tick
    }

    /// The last QP solution over the physical layout `[vdot, f]` (after a solved tick).
    pub fn solution(&self) -> &DVector<f64> {
        &self.solution
    }

    /// The physical layout.
    pub fn layout(&self) -> &Layout {
        &self.phys
    }

    /// The stacked task rows of the last tick.
    pub fn task_rows(&self) -> &TaskRows {
        &self.task_rows
    }

    /// Skid steering of the last tick.
    pub fn skid(&self) -> &Skid {
        &self.skid
    }

    /// The planner (plan and references).
    pub fn planner(&self) -> &Planner {
        &self.planner
    }

    fn fallback(&mut self, v: &DVector<f64>, why: String, tau: &mut [f64]) -> ControlStatus {
        self.fallback_ticks = self.fallback_ticks.saturating_add(1);
        let decay = self.settings.fallback.decay.powi(self.fallback_ticks.min(100_000) as i32);
        let kd = self.settings.fallback.damping_nm_s_rad;
        for (k, j) in self.robot.model.joints().iter().enumerate() {
            let qd = v.get(j.idx_v).copied().filter(|x| x.is_finite()).unwrap_or(0.0);
            let t = decay * self.last_good[k] - kd * qd;
            tau[k] = if t.is_finite() { t.clamp(-self.effort[k], self.effort[k]) } else { 0.0 };
        }
        self.status.fallback = Some(why.clone());
        ControlStatus::Fallback(why)
    }

    fn references(&mut self, t_s: f64, command: &EeCommand) -> References {
        let (sum, count) = self.tick.contacts.iter().filter(|c| c.active).fold((0.0, 0usize), |(s, n), c| (s + c.point.z, n + 1));
        let ground = if count == 0 { None } else { Some(sum / count as f64) };
        self.planner.set_sliding(self.skid.sliding);
        self.planner.update(t_s, &self.tick.base.world_from_frame, command, ground)
    }

    fn run(&mut self, m: &Measurement<'_>, command: &EeCommand, tau: &mut [f64]) -> Result<ControlStatus, String> {
        self.status.outcome = SolverOutcome::NotRun;
        let model = &self.robot.model;
        let (nq, nv, nj) = (model.nq(), model.nv(), model.joints().len());
        if m.q.len() != nq || m.v.len() != nv || tau.len() != nj {
            return Err(format!(
                "dimension: q {} (expected {}), v {} (expected {}), tau {} (expected {})",
                m.q.len(),
                nq,
                m.v.len(),
                nv,
                tau.len(),
                nj
            ));
        }
        if m.q.iter().chain(m.v.iter()).any(|x| !x.is_finite()) {
            return Err("non-finite state".to_string());
        }
        let t = &command.world_from_target;
        if t.translation.iter().chain(t.rotation.iter()).any(|x| !x.is_finite()) || !command.eps_ref.is_finite() {
            return Err("non-finite command".to_string());
        }
        self.tick.update(&self.robot, m.q, m.v, m.wheel_contact).map_err(|e| e.to_string())?;
        let refs = self.references(m.t_s, command);
        self.status.phase_d = refs.phase_d;
        self.status.eps_ref = refs.eps_ref;
        self.status.trunk_reference = [refs.trunk_xy.x, refs.trunk_xy.y, refs.trunk_yaw, refs.trunk_velocity_xy.x, refs.trunk_velocity_xy.y, refs.trunk_yaw_rate];
        if self.skid_allowed {
            self.skid.update(&self.robot, &self.settings.skid, &self.tick, &refs, self.planner.plan());
        }
        self.status.skidding = self.skid.sliding;

        // Formulate: every task writes its rows.
        {
            let inp = TaskInput {
                robot: &self.robot,
                settings: &self.settings,
                tick: &self.tick,
                refs: &refs,
                constants: &self.constants,
                layout: &self.phys,
                skid: &self.skid,
            };
            for kind in TaskKind::ALL {
                let r0 = self.task_rows.range[kind as usize].start;
                fill_task(kind, &inp, r0, &mut self.task_rows.a, &mut self.task_rows.b);
            }
        }
        // The centre-of-mass weight depends on how far the target is (`com.weight_beyond`).
        let base_xy = self.tick.base.world_from_frame.translation.xy();
        let com_weight = self.settings.com.weight_at((command.world_from_target.translation.xy() - base_xy).norm());
        let mut weights = [0.0; N_TASKS];
        let mut active = [true; N_TASKS];
        for kind in TaskKind::ALL {
            let scale = kind.phase_scale(&refs, self.settings.hqp.activation_min);
            let weight = if kind == TaskKind::Com { com_weight } else { kind.weight(&self.settings) };
            weights[kind as usize] = weight * scale;
            active[kind as usize] = scale > 0.0;
        }
        self.status.com_weight = weights[TaskKind::Com as usize];

        // Solve.
        let mut iterations = 0;
        let mut qps = 0;
        let mut direct_qps = 0;
        let mut solve_time = 0.0;
        let mut last_status = clarabel::solver::SolverStatus::Unsolved;
        let mut almost = false;
        let mut failed: Option<String> = None;
        let mut truncated: Option<String> = None;
        let settings = &self.settings;
        // `retried`: a speculative solve whose failure only means the full path runs.
        let mut note = |level: usize, r: &Result<crate::qp::SolveReport, SolveFailure>, retried: bool| match r {
            Ok(rep) => {
                iterations += rep.iterations;
                qps += 1;
                direct_qps += usize::from(rep.direct);
                solve_time += rep.time_s;
                last_status = rep.status;
                if rep.status == clarabel::solver::SolverStatus::AlmostSolved {
                    almost = true;
                }
                if !status_usable(rep.status, settings) && !retried {
                    add_failure(&mut failed, format_args!("QP {level}: {}", status_name(rep.status)));
                }
            }
            Err(_) if retried => {}
            Err(e) => add_failure(&mut failed, format_args!("QP {level}: {e:?}")),
        };
        let n = self.phys.n();
        // The weighted QP: the weighted controller's, or the hierarchy's while the wheels slide.
        let (weighted, hierarchy) = match &mut self.problem {
            Problem::Weighted(w) => (Some(w), None),
            Problem::Hierarchical(_, Some(w)) if self.skid.sliding => (Some(w), None),
            Problem::Hierarchical(h, _) => (None, Some(h)),
        };
        if let Some(w) = weighted {
            let r = w.solve(&self.robot, settings, &self.tick, &self.skid, &self.task_rows, &weights);
            note(0, &r, false);
            if failed.is_none() {
                self.solution.as_mut_slice().copy_from_slice(&w.qp.solution()[..n]);
            }
        } else if let Some(h) = hierarchy {
            let end = h.solve(&self.robot, settings, &self.tick, &self.skid, &self.task_rows, &weights, &active, &mut note);
            match end {
                HqpEnd::Complete => {}
                HqpEnd::Truncated(_) => truncated = failed.take(),
                HqpEnd::Failed => {
                    failed.get_or_insert_with(|| "hierarchy failed".to_string());
                }
            }
            if failed.is_none() {
                self.solution.copy_from(h.solution());
            }
        }
        self.status.iterations = iterations;
        self.status.qps = qps;
        self.status.direct_qps = direct_qps;
        self.status.direct_declined = match &self.problem {
            Problem::Weighted(w) => w.declined,
            Problem::Hierarchical(_, Some(w)) if self.skid.sliding => w.declined,
            Problem::Hierarchical(h, _) => h.declined,
        };
        self.status.solve_time_s = solve_time;
        self.status.solver_status = status_name(last_status);
        if let Some(why) = failed {
            self.status.outcome = SolverOutcome::Failed;
            return Err(why);
        }
        self.status.outcome = if truncated.is_some() {
            SolverOutcome::Truncated
        } else if almost {
            SolverOutcome::AlmostSolved
        } else {
            SolverOutcome::Solved
        };
        self.status.truncated = truncated;

        // Extract: tau = M_j vdot + h_j - J_c,j' f.
        for (k, j) in self.robot.model.joints().iter().enumerate() {
            let mut t = 0.0;
            let x = &self.solution;
            let h = torque_row(&self.tick, &self.phys, j.idx_v, |c, v| t += v * x[c]);
            let t = t + h;
            if !t.is_finite() {
                return Err(format!("non-finite torque at joint '{}'", j.name));
            }
            if t.abs() > 1.05 * self.effort[k] {
                return Err(format!("torque {t:.3} N m at joint '{}' beyond its limit {}", j.name, self.effort[k]));
            }
            tau[k] = t.clamp(-self.effort[k], self.effort[k]);
        }
        for kind in TaskKind::ALL {
            let mut sq = 0.0;
            for r in self.task_rows.range[kind as usize].clone() {
                let mut ax = 0.0;
                for c in 0..n {
                    ax += self.task_rows.a[(r, c)] * self.solution[c];
                }
                sq += (ax - self.task_rows.b[r]).powi(2);
            }
            self.status.residuals[kind as usize] = sq.sqrt();
        }
        Ok(ControlStatus::Ok)
    }
}

impl Controller for WbcController {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, m: &Measurement<'_>) {
        self.planner.reset();
        self.skid.reset();
        self.fallback_ticks = 0;
        self.status = WbcStatus::default();
        self.last_good.fill(0.0);
        // Warm the model buffers with the measured state (the solvers are built on the first
        // tick, from real data); the first
        // fallback, if any, then holds zero torques plus damping.
        let _ = self.tick.update(&self.robot, m.q, m.v, m.wheel_contact);
    }

    fn control(&mut self, m: &Measurement<'_>, command: &EeCommand, tau: &mut [f64]) -> ControlStatus {
        let start = Instant::now();
        self.status.fallback = None;
        self.status.truncated = None;
        let out = match self.run(m, command, tau) {
            Ok(s) => {
                self.fallback_ticks = 0;
                self.last_good.copy_from_slice(tau);
                s
            }
            Err(why) => {
                if matches!(self.status.outcome, SolverOutcome::Solved | SolverOutcome::AlmostSolved | SolverOutcome::Truncated) {
                    self.status.outcome = SolverOutcome::Failed;
                }
                if tau.len() == self.last_good.len() {
                    self.fallback(m.v, why, tau)
                } else {
                    self.status.fallback = Some(why.clone());
                    ControlStatus::Fallback(why)
                }
            }
        };
        self.status.tick_time_s = start.elapsed().as_secs_f64();
        out
    }
}

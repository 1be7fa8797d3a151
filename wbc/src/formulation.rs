//! Stage 3 of a tick, "formulate and solve": the physics constraints shared by every problem,
//! the weighted QP and the hierarchy of QPs.
//!
//! Rows of every problem, in cone order:
//!
//! ```text
//! zero:    M_b vdot - J_cb' f = -h_b                      floating-base equations of motion (6)
//!          J_ci vdot = -Jdot_ci v - k v_ci                rolling without slip, wheel i in contact (3)
//!          [f_ix, f_iy] = c_i f_iz, n' J_ci vdot = ...    sliding wheel i (skid steering: Coulomb
//!                                                         friction c_i = -mu u/|u|, same 3 rows)
//!          f_i = 0                                        wheel i out of contact (same 3 rows)
//! nonneg:  |A_t x - A_t x*| <= eps_k                      (HQP) tasks of the levels above
//!          -f_iz <= -f_min,  f_iz <= f_max                normal force bounds
//!          [pyramid rows |f_ix|, |f_iy| <= mu/sqrt2 f_iz]
//!          +-(M_j vdot - J_cj' f) <= tau_max,j -+ h_j     torque limits of all actuators
//!          +-qdd_j - w_j <= +-bound_j                     joint position/velocity limits (slack w,
//!                                                         minimised; never negative at the optimum)
//! soc:     ||(f_ix, f_iy)|| <= mu f_iz                    exact friction cones
//! ```
//!
//! Contacts switch through values only (a wheel out of contact gets `f_i = 0` and relaxed
//! bounds), so the sparsity pattern never changes.

use nalgebra::{DMatrix, DVector};
use wqm_models::Robot;

use crate::kinematics::TickData;
use crate::layout::Layout;
use crate::qp::{ConeRows, DirectDecline, FixedQp, SolveFailure, SolveReport};
use crate::settings::{ConeKind, HierarchyTurns, WbcSettings};
use crate::skid::Skid;
use crate::tasks::{task_columns, torque_row, Structure, TaskKind, N_TASKS};

/// Row ranges of the physics constraints inside a problem.
#[derive(Clone, Copy, Debug)]
pub struct PhysicsRows {
    /// First equation-of-motion row.
    pub eom: usize,
    /// First rolling row.
    pub rolling: usize,
    /// First carried task row (HQP, two rows per task row: a band) and how many task rows.
    pub carried: (usize, usize),
    /// First normal-force bound row.
    pub force_bounds: usize,
    /// First pyramid row (if pyramid).
    pub pyramid: usize,
    /// First torque-limit row.
    pub torque: usize,
    /// First joint-limit row.
    pub joint_limits: usize,
    /// First cone row.
    pub cones: usize,
    /// Cone row counts.
    pub counts: ConeRows,
}

/// The groups of rows of a problem, to say which constraint a solution breaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowGroup {
    /// Floating-base equations of motion (index: row 0..6).
    EquationsOfMotion,
    /// Rolling, sliding or zero-force rows (index: wheel).
    Contact,
    /// A task row of the levels above (index: carried row).
    Carried,
    /// Normal force bounds (index: wheel).
    NormalForce,
    /// Friction pyramid (index: wheel).
    Pyramid,
    /// Torque limit (index: joint, model order).
    TorqueLimit,
    /// Joint position and velocity limits (index: joint, model order).
    JointLimit,
    /// Friction cone (index: wheel).
    FrictionCone,
}

/// Why a QP's direct solve was declined this tick (see `solver.direct_first`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Declined {
    /// The QP: 0 for the weighted one, the level in the hierarchy.
    pub level: usize,
    /// The most violated group of rows and the index in it (`None`: the direct method failed,
    /// or the data is bad).
    pub row: Option<(RowGroup, usize)>,
}

impl PhysicsRows {
    /// The group of `row` and the index in it.
    pub fn group(&self, row: usize) -> (RowGroup, usize) {
        let list = [
            (self.eom, RowGroup::EquationsOfMotion, 1),
            (self.rolling, RowGroup::Contact, 3),
            (self.carried.0, RowGroup::Carried, 2),
            (self.force_bounds, RowGroup::NormalForce, 2),
            (self.pyramid, RowGroup::Pyramid, 4),
            (self.torque, RowGroup::TorqueLimit, 2),
            (self.joint_limits, RowGroup::JointLimit, 2),
            (self.cones, RowGroup::FrictionCone, 3),
        ];
        // The last group starting at or before `row` (empty groups share their start).
        let mut found = (RowGroup::EquationsOfMotion, row);
        for (start, g, per) in list {
            if row >= start {
                found = (g, (row - start) / per);
            }
        }
        found
    }

    /// [`Declined`] for a QP's decline.
    fn declined(&self, level: usize, why: Option<DirectDecline>) -> Declined {
        let row = match why {
            Some(DirectDecline::Row { row, .. }) => Some(self.group(row)),
            _ => None,
        };
        Declined { level, row }
    }

    /// Rows for `layout` with `carried` task rows of the levels above (each a two-sided band).
    pub fn new(layout: &Layout, robot: &Robot, cone: ConeKind, carried: usize) -> Self {
        let nc = layout.n_contacts();
        let nj = robot.model.joints().len();
        let eom = 0;
        let rolling = 6;
        let zero = rolling + 3 * nc;
        let carried_start = zero;
        let force_bounds = carried_start + 2 * carried;
        let pyramid = force_bounds + 2 * nc;
        let torque = pyramid + if cone == ConeKind::Pyramid { 4 * nc } else { 0 };
        let joint_limits = torque + 2 * nj;
        // No sign rows for the slacks: a slack widens both bounds of its joint, so a negative
        // one would only tighten them, and minimising its square never picks one.
        let cones = joint_limits + 2 * nj;
        let counts = ConeRows {
            zero,
            nonneg: cones - zero,
            soc3: if cone == ConeKind::Soc { nc } else { 0 },
        };
        Self { eom, rolling, carried: (carried_start, carried), force_bounds, pyramid, torque, joint_limits, cones, counts }
    }
}

/// The structural pattern of the physics rows (row-major `m x n`), carried rows taken from
/// `carried_cols` (one column mask per carried row).
pub fn physics_pattern(
    robot: &Robot,
    st: &Structure,
    layout: &Layout,
    rows: &PhysicsRows,
    cone: ConeKind,
    carried_cols: &[Vec<bool>],
    sliding: bool,
) -> Vec<bool> {
    let n = layout.n();
    let m = rows.counts.m();
    let mut mask = vec![false; m * n];
    let mut set = |r: usize, c: usize| mask[r * n + c] = true;
    let nc = layout.n_contacts();
    let model = &robot.model;
    for k in 0..6 {
        let cols = st.torque_row_columns(&layout.without_slacks(), k);
        for (c, &on) in cols.iter().enumerate() {
            if on {
                set(rows.eom + k, c);
            }
        }
    }
    for i in 0..nc {
        let body = model.joints()[robot.ids.wheel[i]].body;
        let cols = st.frame_columns(&layout.without_slacks(), body);
        for axis in 0..3 {
            for (c, &on) in cols.iter().enumerate() {
                if on {
                    set(rows.rolling + 3 * i + axis, c);
                }
            }
            set(rows.rolling + 3 * i + axis, layout.force(i).start + axis);
            // A sliding wheel's tangential rows tie its tangential force to its normal force
            // (only where the controller skid-steers: the entries cost solve time).
            if sliding && axis < 2 {
                set(rows.rolling + 3 * i + axis, layout.force(i).start + 2);
            }
        }
    }
    for (k, cols) in carried_cols.iter().enumerate() {
        for (c, &on) in cols.iter().enumerate() {
            if on {
                set(rows.carried.0 + 2 * k, c);
                set(rows.carried.0 + 2 * k + 1, c);
            }
        }
    }
    for i in 0..nc {
        let fz = layout.force(i).start + 2;
        set(rows.force_bounds + 2 * i, fz);
        set(rows.force_bounds + 2 * i + 1, fz);
        if cone == ConeKind::Pyramid {
            for k in 0..4 {
                set(rows.pyramid + 4 * i + k, fz);
                set(rows.pyramid + 4 * i + k, layout.force(i).start + k / 2);
            }
        } else {
            set(rows.cones + 3 * i, fz);
            set(rows.cones + 3 * i + 1, layout.force(i).start);
            set(rows.cones + 3 * i + 2, layout.force(i).start + 1);
        }
    }
    for (k, j) in model.joints().iter().enumerate() {
        let cols = st.torque_row_columns(&layout.without_slacks(), j.idx_v);
        for (c, &on) in cols.iter().enumerate() {
            if on {
                set(rows.torque + 2 * k, c);
                set(rows.torque + 2 * k + 1, c);
            }
        }
        set(rows.joint_limits + 2 * k, j.idx_v);
        set(rows.joint_limits + 2 * k + 1, j.idx_v);
        if layout.n_slack() > 0 {
            set(rows.joint_limits + 2 * k, layout.slack(k));
            set(rows.joint_limits + 2 * k + 1, layout.slack(k));
        }
    }
    mask
}

/// Acceleration bounds `(lower, upper)` of joint `k` (model order) from its position and
/// velocity limits over the horizon.
pub fn joint_acceleration_bounds(robot: &Robot, s: &WbcSettings, tick: &TickData, k: usize) -> (f64, f64) {
    let j = &robot.model.joints()[k];
    let q = tick.q[j.idx_q];
    let qd = tick.v[j.idx_v];
    let h = s.limits.horizon_s;
    let amax = s.limits.joint_acc_max_rad_s2;
    let vmax = j.limits.velocity * s.limits.velocity_fraction;
    let mut lo = ((-vmax - qd) / h).max(-amax);
    let mut hi = ((vmax - qd) / h).min(amax);
    if j.limits.upper.is_finite() {
        hi = hi.min(2.0 * (j.limits.upper - q - qd * h) / (h * h));
    }
    if j.limits.lower.is_finite() {
        lo = lo.max(2.0 * (j.limits.lower - q - qd * h) / (h * h));
    }
    (lo, hi)
}

/// Writes the physics rows' values into `qp.a`, `qp.b`. `slack_values` widens the joint-limit
/// rows when the problem carries no slack variables (the HQP below level 0).
#[allow(clippy::too_many_arguments)]
pub fn fill_physics(
    robot: &Robot,
    s: &WbcSettings,
    tick: &TickData,
    skid: &Skid,
    layout: &Layout,
    rows: &PhysicsRows,
    slack_values: Option<&[f64]>,
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
) {
    let phys = layout.without_slacks();
    let nc = layout.n_contacts();
    let model = &robot.model;
    // Equations of motion, base rows.
    for k in 0..6 {
        let row = rows.eom + k;
        let h = torque_row(tick, &phys, k, |c, v| a[(row, c)] = v);
        b[row] = -h;
    }
    // Rolling, sliding (skid steering: Coulomb friction in the tangential rows, rolling in the
    // normal one), or zero force out of contact.
    for (i, c) in tick.contacts.iter().enumerate() {
        let slides = c.active && skid.slides[i];
        let fz = layout.force(i).start + 2;
        for axis in 0..3 {
            let row = rows.rolling + 3 * i + axis;
            let kinematic = c.active && !(slides && axis < 2);
            for col in phys.vdot() {
                a[(row, col)] = if kinematic { c.jacobian[(axis, col)] } else { 0.0 };
            }
            if axis < 2 {
                a[(row, fz)] = if slides { -skid.friction_per_normal[i][axis] } else { 0.0 };
            }
            a[(row, layout.force(i).start + axis)] = if kinematic { 0.0 } else { 1.0 };
            b[row] = if kinematic { -c.bias[axis] - s.contact.slip_velocity_gain * c.velocity[axis] } else { 0.0 };
        }
    }
    // Normal force bounds, pyramids and cones.
    for (i, c) in tick.contacts.iter().enumerate() {
        let f = layout.force(i).start;
        let fz = f + 2;
        // A sliding wheel's force lies on the sliding-friction cone: widen its cone around it.
        let sliding_mu = if c.active && skid.slides[i] { SLIDING_CONE_MARGIN * skid.friction_per_normal[i].norm() } else { 0.0 };
        let mu = s.contact.friction.max(sliding_mu);
        a[(rows.force_bounds + 2 * i, fz)] = -1.0;
        b[rows.force_bounds + 2 * i] = if c.active { -s.contact.normal_force_min_n } else { 1.0 };
        a[(rows.force_bounds + 2 * i + 1, fz)] = 1.0;
        b[rows.force_bounds + 2 * i + 1] = s.contact.normal_force_max_n;
        match s.contact.cone {
            ConeKind::Pyramid => {
                let c_max = skid.friction_per_normal[i].x.abs().max(skid.friction_per_normal[i].y.abs());
                let sliding_p = if sliding_mu > 0.0 { SLIDING_CONE_MARGIN * c_max } else { 0.0 };
                let mu_p = (s.contact.friction / std::f64::consts::SQRT_2).max(sliding_p);
                for k in 0..4 {
                    let row = rows.pyramid + 4 * i + k;
                    a[(row, f + k / 2)] = if k % 2 == 0 { 1.0 } else { -1.0 };
                    a[(row, fz)] = -mu_p;
                    b[row] = if c.active { 0.0 } else { 1.0 };
                }
            }
            ConeKind::Soc => {
                let row = rows.cones + 3 * i;
                a[(row, fz)] = -mu;
                a[(row + 1, f)] = -1.0;
                a[(row + 2, f + 1)] = -1.0;
                b[row] = if c.active { 0.0 } else { 1.0 };
                b[row + 1] = 0.0;
                b[row + 2] = 0.0;
            }
        }
    }
    debug_assert_eq!(nc, tick.contacts.len());
    // Torque limits and joint limits.
    for (k, j) in model.joints().iter().enumerate() {
        let (r_up, r_lo) = (rows.torque + 2 * k, rows.torque + 2 * k + 1);
        let h = torque_row(tick, &phys, j.idx_v, |c, v| {
            a[(r_up, c)] = v;
            a[(r_lo, c)] = -v;
        });
        let limit = j.limits.effort * s.torque.limit_fraction;
        b[r_up] = limit - h;
        b[r_lo] = limit + h;
        let (lo, hi) = joint_acceleration_bounds(robot, s, tick, k);
        let (j_up, j_lo) = (rows.joint_limits + 2 * k, rows.joint_limits + 2 * k + 1);
        a[(j_up, j.idx_v)] = 1.0;
        a[(j_lo, j.idx_v)] = -1.0;
        let widen = slack_values.map_or(0.0, |w| w[k]);
        b[j_up] = hi + widen;
        b[j_lo] = -lo + widen;
        if layout.n_slack() > 0 {
            a[(j_up, layout.slack(k))] = -1.0;
            a[(j_lo, layout.slack(k))] = -1.0;
        }
    }
}

/// The stacked rows of all tasks for one tick (physical columns).
pub struct TaskRows {
    /// Rows of all tasks.
    pub a: DMatrix<f64>,
    /// Right-hand sides.
    pub b: DVector<f64>,
    /// Row range of each task (indexed by `TaskKind as usize`).
    pub range: Vec<std::ops::Range<usize>>,
    /// Column masks of each row.
    pub cols: Vec<Vec<bool>>,
}

impl TaskRows {
    /// Buffers for all tasks of `robot`.
    pub fn new(robot: &Robot, st: &Structure, phys: &Layout) -> Self {
        let mut range = Vec::new();
        let mut cols = Vec::new();
        let mut r = 0;
        for kind in TaskKind::ALL {
            let d = kind.dim(robot);
            range.push(r..r + d);
            cols.extend(task_columns(kind, robot, st, phys));
            r += d;
        }
        Self { a: DMatrix::zeros(r, phys.n()), b: DVector::zeros(r), range, cols }
    }
}

/// Adds `2 w A'A` and `-2 w A'b` of a task's rows to `p` and `q` (physical block).
pub fn add_objective(rows: &TaskRows, kind: TaskKind, weight: f64, p: &mut DMatrix<f64>, q: &mut DVector<f64>) {
    if weight <= 0.0 {
        return;
    }
    let range = rows.range[kind as usize].clone();
    let n = rows.a.ncols();
    for r in range {
        let cols = &rows.cols[r];
        let br = rows.b[r];
        for i in 0..n {
            if !cols[i] {
                continue;
            }
            let ai = rows.a[(r, i)];
            if ai == 0.0 {
                continue;
            }
            q[i] -= 2.0 * weight * ai * br;
            for j in i..n {
                if cols[j] {
                    p[(i, j)] += 2.0 * weight * ai * rows.a[(r, j)];
                }
            }
        }
    }
}

/// `P` pattern of an objective made of the given tasks' rows (row-major `n x n`, physical
/// block in the top-left corner of an `n`-variable problem).
pub fn objective_pattern(rows: &TaskRows, kinds: &[TaskKind], n: usize) -> Vec<bool> {
    let mut mask = vec![false; n * n];
    for &kind in kinds {
        for r in rows.range[kind as usize].clone() {
            let cols = &rows.cols[r];
            for i in 0..cols.len() {
                if !cols[i] {
                    continue;
                }
                for j in i..cols.len() {
                    if cols[j] {
                        mask[i * n + j] = true;
                    }
                }
            }
        }
    }
    mask
}

/// The outcome of one problem (WQP) or one level (HQP).
pub type LevelResult = Result<SolveReport, SolveFailure>;

/// One weighted QP over all tasks, with the joint-limit slacks.
pub struct Wqp {
    layout: Layout,
    rows: PhysicsRows,
    centre: DVector<f64>,
    /// The QP.
    pub qp: FixedQp,
    /// Why this tick's direct solve was declined, if it was.
    pub declined: Option<Declined>,
}

impl Wqp {
    /// The weighted problem for `robot`.
    pub fn new(robot: &Robot, s: &WbcSettings, st: &Structure, task_rows: &TaskRows) -> Self {
        let nj = robot.model.joints().len();
        let layout = Layout::new(robot.model.nv(), robot.ids.wheel.len(), nj);
        let rows = PhysicsRows::new(&layout, robot, s.contact.cone, 0);
        let a_mask = physics_pattern(robot, st, &layout, &rows, s.contact.cone, &[], s.skid.enabled);
        let kinds: Vec<TaskKind> = TaskKind::ALL.into_iter().filter(|k| s.skid.enabled || *k != TaskKind::WheelSpin).collect();
        let p_mask = objective_pattern(task_rows, &kinds, layout.n());
        let qp = FixedQp::new(layout.n(), rows.counts, p_mask, a_mask, &s.solver);
        Self { layout, rows, centre: DVector::zeros(layout.without_slacks().n()), qp, declined: None }
    }

    /// The layout (with slacks).
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Formulates and solves; the physical part of the solution is `qp.solution()[..40]`.
    pub fn solve(
        &mut self,
        robot: &Robot,
        s: &WbcSettings,
        tick: &TickData,
        skid: &Skid,
        task_rows: &TaskRows,
        weights: &[f64; N_TASKS],
    ) -> LevelResult {
        let qp = &mut self.qp;
        qp.p.fill(0.0);
        qp.q.fill(0.0);
        for kind in TaskKind::ALL {
            add_objective(task_rows, kind, weights[kind as usize], &mut qp.p, &mut qp.q);
        }
        let n_phys = self.layout.without_slacks().n();
        regularization_centre(robot, tick, &self.layout, &mut self.centre);
        for i in 0..n_phys {
            qp.p[(i, i)] += 2.0 * s.solver.regularization;
            qp.q[i] -= 2.0 * s.solver.regularization * self.centre[i];
        }
        for k in 0..self.layout.n_slack() {
            let c = self.layout.slack(k);
            qp.p[(c, c)] += 2.0 * s.limits.slack_weight;
        }
        qp.a.fill(0.0);
        fill_physics(robot, s, tick, skid, &self.layout, &self.rows, None, &mut qp.a, &mut qp.b);
        self.declined = None;
        solve_qp(qp, s, n_phys, &[], &self.rows, 0, &mut self.declined)
    }
}

/// One level of the hierarchy.
struct Level {
    tasks: Vec<TaskKind>,
    layout: Layout,
    rows: PhysicsRows,
    /// Tasks of the levels above, kept at their optimum (row ranges in `TaskRows`).
    carried: Vec<TaskKind>,
    /// The carried rows of this tick and their values at the optimum so far, held as
    /// equalities by a direct solve (one `(row, value)` per nonzero task row).
    held: Vec<(usize, f64)>,
    qp: FixedQp,
}

/// Strict priorities as a sequence of QPs (the HoQp scheme of legged_control). The first level
/// holds the physics (equations of motion, rolling, cones, force and torque bounds, joint
/// limits) and minimises its tasks together with the joint-limit slacks; each level below
/// minimises its own tasks while keeping every level above at its optimum and the limits at
/// the slacks the first level found.
///
/// "Optimal in the null space of the levels above" is imposed by keeping every task row `t`
/// of the levels above at the optimum so far, `|A_t x - A_t x*| <= eps_k`, rather than by
/// substituting `x = x* + Z z` with a dense null-space basis `Z`: the set is the same up to
/// `eps_k`, and the row form keeps the sparse pattern of the Jacobians. The band is a pair of
/// inequalities instead of an equality because the stack of rows over-determines `x` at the
/// lowest levels and `x*` satisfies the rows above only to the solver's tolerance: pinned
/// equalities then make an interior-point method report a feasible problem as infeasible
/// (measured on the circle test), while a band of `eps_k` (relative 1e-4 per level, far below
/// any physical effect: 1e-3 m/s^2 on an EE acceleration of 10 m/s^2) keeps a strict interior.
/// The inequalities of the levels above widen by the same `eps_k`.
pub struct Hqp {
    levels: Vec<Level>,
    x_star: DVector<f64>,
    slack: Vec<f64>,
    /// Why this tick's last declined direct solve was declined, if one was.
    pub declined: Option<Declined>,
}

impl Hqp {
    /// The hierarchy of `s.hqp.levels` for `robot`.
    pub fn new(robot: &Robot, s: &WbcSettings, st: &Structure, task_rows: &TaskRows) -> Self {
        let nj = robot.model.joints().len();
        let nc = robot.ids.wheel.len();
        let with_slacks = Layout::new(robot.model.nv(), nc, nj);
        let phys = with_slacks.without_slacks();
        let mut levels = Vec::new();
        let mut above: Vec<TaskKind> = Vec::new();
        for (li, names) in s.hqp.levels.iter().enumerate() {
            let layout = if li == 0 { with_slacks } else { phys };
            // Without skid steering the wheel speed rows are always zero: leave them out. (With
            // weighted turns the controller gives sliding ticks to its weighted QP.)
            let sliding = s.skid.in_hierarchy() == Some(HierarchyTurns::Levels);
            let tasks: Vec<TaskKind> =
                names.iter().filter_map(|n| TaskKind::from_name(n)).filter(|k| sliding || *k != TaskKind::WheelSpin).collect();
            let carried_cols: Vec<Vec<bool>> = above
                .iter()
                .flat_map(|k| task_rows.range[*k as usize].clone().map(|r| pad(&task_rows.cols[r], layout.n())))
                .collect();
            let rows = PhysicsRows::new(&layout, robot, s.contact.cone, carried_cols.len());
            let a_mask = physics_pattern(robot, st, &layout, &rows, s.contact.cone, &carried_cols, sliding);
            let p_mask = objective_pattern(task_rows, &tasks, layout.n());
            let qp = FixedQp::new(layout.n(), rows.counts, p_mask, a_mask, &s.solver);
            let held = Vec::with_capacity(carried_cols.len());
            levels.push(Level { tasks: tasks.clone(), layout, rows, carried: above.clone(), held, qp });
            above.extend(tasks);
        }
        Self { levels, x_star: DVector::zeros(phys.n()), slack: vec![0.0; nj], declined: None }
    }

    /// Number of levels.
    pub fn n_levels(&self) -> usize {
        self.levels.len()
    }

    /// The optimum of the last level (physical layout).
    pub fn solution(&self) -> &DVector<f64> {
        &self.x_star
    }

    /// Joint-limit slacks found at the first level.
    pub fn slacks(&self) -> &[f64] {
        &self.slack
    }

    /// Solves every level; `active[k]` says whether task `k` takes part this tick (phase).
    /// With `hqp.speculative_first_level` it first tries without the first level's QP (see
    /// the setting). Calls `report(level, result, retried)` for each QP solved (`retried`:
    /// a speculative solve that failed, after which the levels are solved as usual). A
    /// failure of the first level ends the tick in [`HqpEnd::Failed`]. A failure below it,
    /// with `hqp.keep_levels_above` set, drops that level's tasks for the tick and goes on
    /// with the levels below, which keep the levels above the failed one at their optimum:
    /// the tick ends in [`HqpEnd::Truncated`] naming the first failed level. Without the
    /// setting it ends in [`HqpEnd::Failed`].
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        robot: &Robot,
        s: &WbcSettings,
        tick: &TickData,
        skid: &Skid,
        task_rows: &TaskRows,
        weights: &[f64; N_TASKS],
        active: &[bool; N_TASKS],
        mut report: impl FnMut(usize, &LevelResult, bool),
    ) -> HqpEnd {
        self.declined = None;
        if s.hqp.speculative_first_level && self.levels.len() > 1 {
            if let Some(end) = self.solve_levels(robot, s, tick, skid, task_rows, weights, active, true, &mut report) {
                return end;
            }
        }
        // Without speculation a pass always ends.
        self.solve_levels(robot, s, tick, skid, task_rows, weights, active, false, &mut report).unwrap_or(HqpEnd::Failed)
    }

    /// One pass over the levels (see [`Hqp::solve`]). `speculative`: skip the first level,
    /// holding its tasks' rows at their targets and the slacks at zero in the second; `None`
    /// when that second level fails (the pass is to be redone without speculation).
    /// `report`'s flag is true for a solve whose failure is no failure (the speculative one).
    #[allow(clippy::too_many_arguments)]
    fn solve_levels(
        &mut self,
        robot: &Robot,
        s: &WbcSettings,
        tick: &TickData,
        skid: &Skid,
        task_rows: &TaskRows,
        weights: &[f64; N_TASKS],
        active: &[bool; N_TASKS],
        speculative: bool,
        report: &mut impl FnMut(usize, &LevelResult, bool),
    ) -> Option<HqpEnd> {
        // Tasks of a failed level leave the tick: the levels below neither carry nor use them.
        let mut active = *active;
        let mut first_failed = None;
        for (li, level) in self.levels.iter_mut().enumerate() {
            if li == 0 && speculative {
                regularization_centre(robot, tick, &level.layout, &mut self.x_star);
                self.slack.fill(0.0);
                continue;
            }
            // A level below the first whose tasks are all out of phase (the stow level in the
            // manipulation phase) cannot change the optimum: skip its solve (not the second
            // level of a speculative pass, which holds the first level's rows).
            let holds_first = speculative && li == 1;
            if li > 0 && !holds_first && level.tasks.iter().all(|k| !active[*k as usize] || weights[*k as usize] <= 0.0) {
                continue;
            }
            let qp = &mut level.qp;
            let n_phys = level.layout.without_slacks().n();
            qp.p.fill(0.0);
            qp.q.fill(0.0);
            for &kind in &level.tasks {
                let w = if active[kind as usize] { weights[kind as usize] } else { 0.0 };
                add_objective(task_rows, kind, w, &mut qp.p, &mut qp.q);
            }
            // Scale the level's objective to unit size by its tasks (the optimum does not
            // change; weights of 1e-3 next to constraint entries of 50 would leave the
            // interior-point method an almost flat objective), then regularise around the
            // optimum so far (the first level: around zero acceleration and an even share of
            // the weight on the wheels in contact).
            let size = (0..n_phys).map(|i| qp.p[(i, i)]).fold(0.0, f64::max);
            if size > 0.0 {
                qp.p.scale_mut(1.0 / size);
                qp.q.scale_mut(1.0 / size);
            }
            if li == 0 {
                regularization_centre(robot, tick, &level.layout, &mut self.x_star);
            }
            // The first level also minimises the joint-limit slacks (HoQp: a level minimises
            // its tasks and the slacks of its inequalities together; the physics and the
            // limits are the inequalities of the first level), relative to its task scale.
            let task_scale = if size > 0.0 { 1.0 / size } else { 1.0 };
            for k in 0..level.layout.n_slack() {
                let c = level.layout.slack(k);
                qp.p[(c, c)] += 2.0 * s.limits.slack_weight * task_scale;
            }
            for i in 0..n_phys {
                qp.p[(i, i)] += 2.0 * s.solver.regularization;
                qp.q[i] -= 2.0 * s.solver.regularization * self.x_star[i];
            }
            qp.a.fill(0.0);
            if li == 0 {
                fill_physics(robot, s, tick, skid, &level.layout, &level.rows, None, &mut qp.a, &mut qp.b);
                let r = solve_qp(qp, s, n_phys, &[], &level.rows, 0, &mut self.declined);
                report(0, &r, false);
                if !r.is_ok_and(|rep| status_usable(rep.status, s)) {
                    return Some(HqpEnd::Failed);
                }
                let sol = qp.solution();
                self.x_star.as_mut_slice().copy_from_slice(&sol[..n_phys]);
                for k in 0..self.slack.len() {
                    self.slack[k] = sol[level.layout.slack(k)].max(0.0);
                }
                continue;
            }
            fill_physics(robot, s, tick, skid, &level.layout, &level.rows, Some(&self.slack), &mut qp.a, &mut qp.b);
            // The inequalities widen by one step per level, so that the optimum above, which
            // may sit on the boundary of its own widened set, is strictly inside this one.
            // (For a second-order cone only its first row, the bound `t`, widens.)
            let margin = CARRY_MARGIN * li as f64;
            let counts = level.rows.counts;
            for row in counts.zero..counts.zero + counts.nonneg {
                qp.b[row] += margin * (1.0 + qp.b[row].abs());
            }
            for k in 0..counts.soc3 {
                let row = counts.zero + counts.nonneg + 3 * k;
                qp.b[row] += margin * (1.0 + qp.b[row].abs());
            }
            // Carried rows: the band around the optimum so far. A row of zeros (an inactive
            // task, or the wheel speeds while the wheels roll) gives `0 <= 1`: a band of eps
            // would pin its slack at 1e-4, which slows the interior-point method down to
            // failures (measured: `InsufficientProgress` on the circle test).
            let n = level.layout.n();
            let mut row = level.rows.carried.0;
            level.held.clear();
            for &kind in &level.carried {
                let on = active[kind as usize];
                for tr in task_rows.range[kind as usize].clone() {
                    let mut target = 0.0;
                    let mut any = false;
                    if on {
                        for c in 0..n {
                            let v = task_rows.a[(tr, c)];
                            qp.a[(row, c)] = v;
                            qp.a[(row + 1, c)] = -v;
                            target += v * self.x_star[c];
                            any |= v != 0.0;
                        }
                        if holds_first {
                            // The first level's optimum if its tasks can be met exactly.
                            target = task_rows.b[tr];
                        }
                    }
                    if any {
                        let eps = margin * (1.0 + target.abs());
                        qp.b[row] = target + eps;
                        qp.b[row + 1] = -target + eps;
                        level.held.push((row, target));
                    } else {
                        qp.b[row] = 1.0;
                        qp.b[row + 1] = 1.0;
                    }
                    row += 2;
                }
            }
            let r = solve_qp(qp, s, n_phys, &level.held, &level.rows, li, &mut self.declined);
            let usable = r.as_ref().is_ok_and(|rep| status_usable(rep.status, s));
            report(li, &r, holds_first && !usable);
            if !usable && holds_first {
                return None;
            }
            if !usable {
                if !s.hqp.keep_levels_above {
                    return Some(HqpEnd::Failed);
                }
                // `x_star` still holds the optimum of the levels above, where the physics and
                // every hard constraint hold; the levels below start from it.
                first_failed.get_or_insert(li);
                for &kind in &level.tasks {
                    active[kind as usize] = false;
                }
                continue;
            }
            self.x_star.as_mut_slice().copy_from_slice(qp.solution());
        }
        Some(first_failed.map_or(HqpEnd::Complete, HqpEnd::Truncated))
    }
}

/// Solves `qp`: with `solver.direct_first` first directly (the first `n_free` variables, the
/// `held` rows as equalities), and with Clarabel when that is off or declined, in which case
/// `declined` says why (for QP `level`).
fn solve_qp(
    qp: &mut FixedQp,
    s: &WbcSettings,
    n_free: usize,
    held: &[(usize, f64)],
    rows: &PhysicsRows,
    level: usize,
    declined: &mut Option<Declined>,
) -> LevelResult {
    if s.solver.direct_first {
        if let Some(rep) = qp.solve_direct(n_free, held) {
            return Ok(rep);
        }
        *declined = Some(rows.declined(level, qp.direct_declined()));
    }
    qp.solve()
}

/// How far one tick's hierarchy got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HqpEnd {
    /// Every level solved.
    Complete,
    /// This level (below the first) failed, and the levels below it were solved without it.
    Truncated(usize),
    /// No usable solution.
    Failed,
}

/// The centre of the Tikhonov term: zero accelerations and an even share of the robot's weight
/// on the wheels in contact (physical layout, into `x`).
pub fn regularization_centre(robot: &Robot, tick: &TickData, layout: &Layout, x: &mut DVector<f64>) {
    x.fill(0.0);
    let active = tick.contacts.iter().filter(|c| c.active).count();
    if active == 0 {
        return;
    }
    let share = robot.model.total_mass() * robot.model.gravity.norm() / active as f64;
    for (i, c) in tick.contacts.iter().enumerate() {
        if c.active {
            x[layout.force(i).start + 2] = share;
        }
    }
}

/// A column mask widened with `false` to `n` columns.
fn pad(cols: &[bool], n: usize) -> Vec<bool> {
    let mut out = cols.to_vec();
    out.resize(n, false);
    out
}

/// A sliding wheel's cone (or pyramid) is this many times its sliding friction, so that the
/// force it is pinned to lies strictly inside.
const SLIDING_CONE_MARGIN: f64 = 1.25;

/// Relative widening of the inequalities below the first level (see [`Hqp::solve`]).
const CARRY_MARGIN: f64 = 1e-4;

/// Whether a Clarabel status gives torques we may use.
pub fn status_usable(status: clarabel::solver::SolverStatus, s: &WbcSettings) -> bool {
    use clarabel::solver::SolverStatus as S;
    matches!(status, S::Solved) || (s.solver.accept_almost_solved && matches!(status, S::AlmostSolved))
}

//! A QP with a sparsity pattern fixed at construction and values updated each tick, solved with
//! Clarabel: `minimize 1/2 x'Px + q'x  s.t.  Ax + s = b,  s in K` with `K` = zero cone x
//! nonnegative orthant x second-order cones (in that row order).
//!
//! Values are written into dense buffers (`p`, `q`, `a`, `b`); `solve` copies the pattern's
//! entries into the CSC value arrays and updates Clarabel's data in place (presolve off,
//! structural zeros kept), building the solver only on the first solve so that its
//! equilibration sees real data. A nonzero outside the pattern is a bug in the formulation and
//! is reported as a failed solve, never silently dropped.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

use crate::direct::{DirectFailure, EqualityQp};
use crate::settings::SolverSettings;

/// Row counts of the three cone blocks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConeRows {
    /// Equality rows (zero cone).
    pub zero: usize,
    /// Inequality rows (nonnegative cone).
    pub nonneg: usize,
    /// Number of 3-dimensional second-order cones (3 rows each).
    pub soc3: usize,
}

impl ConeRows {
    /// Total rows.
    pub fn m(&self) -> usize {
        self.zero + self.nonneg + 3 * self.soc3
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Wall time of the solve, s (our clock, data copy and update included; for Clarabel's
    /// solve after a declined direct one, the direct one's time too).
    pub time_s: f64,
    /// Solved by [`FixedQp::solve_direct`] (no inequality binds; `iterations` is 0).
    pub direct: bool,
}

/// Why [`FixedQp::solve_direct`] kept no solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DirectDecline {
    /// Bad data (a value outside the pattern, non-finite): Clarabel's path reports it.
    Data,
    /// The direct method itself failed.
    Method(DirectFailure),
    /// The solution breaks this row of the full problem, by `violation` (its excess over the
    /// tolerance, in the row's units); for a second-order cone, its first row.
    Row {
        /// Row of `A`.
        row: usize,
        /// How far outside.
        violation: f64,
    },
}

/// Why a solve gave no usable solution.
#[derive(Clone, Debug, PartialEq)]
pub enum SolveFailure {
    /// A value outside the fixed pattern (a formulation bug).
    OutsidePattern {
        /// `P` or `A`.
        matrix: &'static str,
        /// Row.
        row: usize,
        /// Column.
        col: usize,
    },
    /// Non-finite problem data.
    NonFiniteData,
    /// Clarabel refused to build or update.
    Setup(String),
}

/// A fixed-pattern QP and its Clarabel solver.
pub struct FixedQp {
    n: usize,
    rows: ConeRows,
    /// Objective Hessian (dense, only the upper triangle in the pattern is read).
    pub p: DMatrix<f64>,
    /// Objective gradient.
    pub q: DVector<f64>,
    /// Constraint matrix (dense, only the pattern is read).
    pub a: DMatrix<f64>,
    /// Constraint right-hand side.
    pub b: DVector<f64>,
    p_mask: Vec<bool>,
    a_mask: Vec<bool>,
    p_entries: Vec<(usize, usize)>,
    a_entries: Vec<(usize, usize)>,
    p_csc: CscMatrix<f64>,
    a_csc: CscMatrix<f64>,
    cones: Vec<SupportedConeT<f64>>,
    settings: DefaultSettings<f64>,
    rebuild: bool,
    solver: Option<DefaultSolver<f64>>,
    solution: Vec<f64>,
    direct: EqualityQp,
    residual: Vec<f64>,
    declined: Option<DirectDecline>,
    /// Time of a declined direct solve, s, counted in the next [`FixedQp::solve`]'s report.
    declined_s: f64,
}

/// Feasibility tolerance of a direct solution, relative to `1 + |b_i|` per row.
const DIRECT_FEASIBILITY_TOL: f64 = 1e-9;

fn csc_from_mask(rows: usize, cols: usize, mask: &[bool], upper_only: bool) -> (CscMatrix<f64>, Vec<(usize, usize)>) {
    let mut colptr = Vec::with_capacity(cols + 1);
    let mut rowval = Vec::new();
    let mut entries = Vec::new();
    colptr.push(0);
    for c in 0..cols {
        for r in 0..rows {
            if upper_only && r > c {
                break;
            }
            if mask[r * cols + c] {
                rowval.push(r);
                entries.push((r, c));
            }
        }
        colptr.push(rowval.len());
    }
    let nz = vec![0.0; rowval.len()];
    (CscMatrix::new(rows, cols, colptr, rowval, nz), entries)
}

impl FixedQp {
    /// A QP with `n` variables, the given cone rows, and the structural patterns of `P` (upper
    /// triangle read, row-major `n x n` mask) and `A` (row-major `m x n` mask).
    pub fn new(n: usize, rows: ConeRows, p_mask: Vec<bool>, a_mask: Vec<bool>, s: &SolverSettings) -> Self {
        let m = rows.m();
        let mut p_mask = p_mask;
        // Always keep the diagonal: the Tikhonov term lives there.
        for i in 0..n {
            p_mask[i * n + i] = true;
        }
        let (p_csc, p_entries) = csc_from_mask(n, n, &p_mask, true);
        let (a_csc, a_entries) = csc_from_mask(m, n, &a_mask, false);
        let mut cones = Vec::new();
        if rows.zero > 0 {
            cones.push(SupportedConeT::ZeroConeT(rows.zero));
        }
        if rows.nonneg > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(rows.nonneg));
        }
        for _ in 0..rows.soc3 {
            cones.push(SupportedConeT::SecondOrderConeT(3));
        }
        let settings = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            max_iter: s.max_iter,
            time_limit: s.time_limit_s,
            tol_gap_abs: s.tolerance,
            tol_gap_rel: s.tolerance,
            tol_feas: s.tolerance,
            iterative_refinement_enable: s.iterative_refinement,
            ..DefaultSettings::default()
        };
        Self {
            n,
            rows,
            p: DMatrix::zeros(n, n),
            q: DVector::zeros(n),
            a: DMatrix::zeros(m, n),
            b: DVector::zeros(m),
            p_mask,
            a_mask,
            p_entries,
            a_entries,
            p_csc,
            a_csc,
            cones,
            settings,
            rebuild: s.rebuild_each_tick,
            solver: None,
            solution: vec![0.0; n],
            // The equalities of a direct solve: the zero-cone rows and held inequality rows
            // (at most one per nonnegative row).
            direct: EqualityQp::new(n, rows.zero + rows.nonneg),
            residual: vec![0.0; m],
            declined: None,
            declined_s: 0.0,
        }
    }

    /// Why the last [`FixedQp::solve_direct`] kept no solution (`None` after one that did).
    pub fn direct_declined(&self) -> Option<DirectDecline> {
        self.declined
    }

    /// Number of variables.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The cone rows.
    pub fn rows(&self) -> ConeRows {
        self.rows
    }

    /// Number of structural nonzeros of `P` (upper triangle) and `A`.
    pub fn nnz(&self) -> (usize, usize) {
        (self.p_entries.len(), self.a_entries.len())
    }

    /// The last solution (valid after a solve that returned a report).
    pub fn solution(&self) -> &[f64] {
        &self.solution
    }

    fn check(&self) -> Result<(), SolveFailure> {
        let n = self.n;
        for r in 0..n {
            for c in r..n {
                let v = self.p[(r, c)];
                if !v.is_finite() {
                    return Err(SolveFailure::NonFiniteData);
                }
                if v != 0.0 && !self.p_mask[r * n + c] {
                    return Err(SolveFailure::OutsidePattern { matrix: "P", row: r, col: c });
                }
            }
        }
        for c in 0..n {
            for r in 0..self.a.nrows() {
                let v = self.a[(r, c)];
                if !v.is_finite() {
                    return Err(SolveFailure::NonFiniteData);
                }
                if v != 0.0 && !self.a_mask[r * n + c] {
                    return Err(SolveFailure::OutsidePattern { matrix: "A", row: r, col: c });
                }
            }
        }
        if self.q.iter().chain(self.b.iter()).any(|v| !v.is_finite()) {
            return Err(SolveFailure::NonFiniteData);
        }
        Ok(())
    }

    /// Solves with the current values.
    pub fn solve(&mut self) -> Result<SolveReport, SolveFailure> {
        let start = Instant::now();
        let before = std::mem::take(&mut self.declined_s);
        self.check()?;
        for (k, &(r, c)) in self.p_entries.iter().enumerate() {
            self.p_csc.nzval[k] = self.p[(r, c)];
        }
        for (k, &(r, c)) in self.a_entries.iter().enumerate() {
            self.a_csc.nzval[k] = self.a[(r, c)];
        }
        let q = self.q.data.as_vec();
        let b = self.b.data.as_vec();
        match (&mut self.solver, self.rebuild) {
            (Some(solver), false) => {
                solver.update_P(&self.p_csc.nzval).map_err(|e| SolveFailure::Setup(e.to_string()))?;
                solver.update_A(&self.a_csc.nzval).map_err(|e| SolveFailure::Setup(e.to_string()))?;
                solver.update_q(q).map_err(|e| SolveFailure::Setup(e.to_string()))?;
                solver.update_b(b).map_err(|e| SolveFailure::Setup(e.to_string()))?;
            }
            _ => {
                let solver = DefaultSolver::new(&self.p_csc, q, &self.a_csc, b, &self.cones, self.settings.clone())
                    .map_err(|e| SolveFailure::Setup(e.to_string()))?;
                self.solver = Some(solver);
            }
        }
        let Some(solver) = self.solver.as_mut() else {
            return Err(SolveFailure::Setup("no solver".to_string()));
        };
        solver.solve();
        let sol = &solver.solution;
        self.solution.copy_from_slice(&sol.x);
        let time_s = before + start.elapsed().as_secs_f64();
        Ok(SolveReport { status: sol.status, iterations: sol.iterations, time_s, direct: false })
    }

    /// Solves the QP with its inequalities left out, over the first `n_free` variables (the
    /// others at zero), with the zero-cone rows and the nonnegative rows `held` (row, value:
    /// `A_row x = value`) as equalities (see [`crate::direct`]). Keeps the solution and returns
    /// a report only when it satisfies every row of the full problem, the cones included, to
    /// `1e-9 (1 + |b_i|)`: then no inequality binds and it is the optimum of the full QP when
    /// the fixed variables are zero there and the held rows sit at the given values. `None`
    /// otherwise (the caller runs [`FixedQp::solve`], which also reports bad data).
    pub fn solve_direct(&mut self, n_free: usize, held: &[(usize, f64)]) -> Option<SolveReport> {
        let start = Instant::now();
        let report = self.try_direct(n_free, held);
        if report.is_none() {
            self.declined_s = start.elapsed().as_secs_f64();
        }
        report.map(|()| SolveReport { status: SolverStatus::Solved, iterations: 0, time_s: start.elapsed().as_secs_f64(), direct: true })
    }

    /// [`FixedQp::solve_direct`] without the clock.
    fn try_direct(&mut self, n_free: usize, held: &[(usize, f64)]) -> Option<()> {
        self.declined = Some(DirectDecline::Data);
        self.check().ok()?;
        let n = self.n;
        let n_free = n_free.min(n);
        self.direct.clear(n_free);
        let a = &self.a;
        let rows = (0..self.rows.zero).map(|r| (r, self.b[r])).chain(held.iter().copied());
        for (r, value) in rows {
            if let Err(e) = self.direct.push_row((0..n_free).map(|c| a[(r, c)]), value) {
                self.declined = Some(DirectDecline::Method(e));
                return None;
            }
        }
        let p = &self.p;
        let x = match self.direct.solve(|i, j| if i <= j { p[(i, j)] } else { p[(j, i)] }, &self.q.as_slice()[..n_free]) {
            Ok(x) => x,
            Err(e) => {
                self.declined = Some(DirectDecline::Method(e));
                return None;
            }
        };
        self.residual.copy_from_slice(self.b.as_slice());
        for (c, &xc) in x.iter().enumerate() {
            if xc != 0.0 {
                for (s, ar) in self.residual.iter_mut().zip(self.a.column(c).iter()) {
                    *s -= ar * xc;
                }
            }
        }
        // The largest excess over the tolerance of any row (the cones by their first row).
        let tol = |r: usize| DIRECT_FEASIBILITY_TOL * (1.0 + self.b[r].abs());
        let s = &self.residual;
        let zero = self.rows.zero;
        let nonneg_end = zero + self.rows.nonneg;
        let mut worst = (0, 0.0);
        let mut note = |r: usize, excess: f64| {
            // A NaN is the worst (and stays: nothing compares above it).
            if excess.is_nan() || (excess > 0.0 && excess > worst.1) {
                worst = (r, excess);
            }
        };
        for (r, sr) in s.iter().enumerate().take(zero) {
            note(r, sr.abs() - tol(r));
        }
        for (r, sr) in s.iter().enumerate().take(nonneg_end).skip(zero) {
            note(r, -sr - tol(r));
        }
        for k in 0..self.rows.soc3 {
            let r = nonneg_end + 3 * k;
            note(r, (s[r + 1] * s[r + 1] + s[r + 2] * s[r + 2]).sqrt() - s[r] - tol(r));
        }
        if worst.1 > 0.0 || worst.1.is_nan() {
            self.declined = Some(DirectDecline::Row { row: worst.0, violation: worst.1 });
            return None;
        }
        self.declined = None;
        self.solution[..n_free].copy_from_slice(x);
        self.solution[n_free..].fill(0.0);
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(rebuild: bool) -> FixedQp {
        // minimize (x0 - 1)^2 + (x1 - 2)^2  s.t.  x0 + x1 = 1,  x0 <= -0.2 (active: the free optimum on the line is (0, 1)).
        let n = 2;
        let rows = ConeRows { zero: 1, nonneg: 1, soc3: 0 };
        let s = SolverSettings { rebuild_each_tick: rebuild, ..SolverSettings::default() };
        let mut qp = FixedQp::new(n, rows, vec![true, false, false, true], vec![true, true, true, false], &s);
        qp.p[(0, 0)] = 2.0;
        qp.p[(1, 1)] = 2.0;
        qp.q[0] = -2.0;
        qp.q[1] = -4.0;
        qp.a[(0, 0)] = 1.0;
        qp.a[(0, 1)] = 1.0;
        qp.b[0] = 1.0;
        qp.a[(1, 0)] = 1.0;
        qp.b[1] = -0.2;
        qp
    }

    #[test]
    fn an_equality_and_an_active_bound_give_the_closed_form_optimum() {
        for rebuild in [false, true] {
            let mut qp = small(rebuild);
            let r = qp.solve().unwrap();
            assert_eq!(r.status, SolverStatus::Solved);
            assert!((qp.solution()[0] + 0.2).abs() < 1e-7 && (qp.solution()[1] - 1.2).abs() < 1e-7);
            // Update the values: move the bound, same pattern.
            qp.b[1] = -0.5;
            let r = qp.solve().unwrap();
            assert_eq!(r.status, SolverStatus::Solved);
            assert!((qp.solution()[0] + 0.5).abs() < 1e-7 && (qp.solution()[1] - 1.5).abs() < 1e-7, "rebuild {rebuild}: {:?}", qp.solution());
        }
    }

    #[test]
    fn a_value_outside_the_pattern_is_a_reported_failure() {
        let mut qp = small(false);
        qp.a[(1, 1)] = 1.0;
        assert_eq!(qp.solve().unwrap_err(), SolveFailure::OutsidePattern { matrix: "A", row: 1, col: 1 });
        let mut qp = small(false);
        qp.q[0] = f64::NAN;
        assert_eq!(qp.solve().unwrap_err(), SolveFailure::NonFiniteData);
    }

    #[test]
    fn an_all_zero_equality_row_is_harmless() {
        let n = 2;
        let rows = ConeRows { zero: 2, nonneg: 0, soc3: 0 };
        let mut qp = FixedQp::new(n, rows, vec![true, false, false, true], vec![true; 4], &SolverSettings::default());
        qp.p[(0, 0)] = 2.0;
        qp.p[(1, 1)] = 2.0;
        qp.q[0] = -2.0;
        qp.a[(0, 1)] = 1.0;
        qp.b[0] = 3.0;
        // Row 1 stays 0 = 0 (a contact switched off, an inactive task).
        let r = qp.solve().unwrap();
        assert_eq!(r.status, SolverStatus::Solved);
        assert!((qp.solution()[0] - 1.0).abs() < 1e-7 && (qp.solution()[1] - 3.0).abs() < 1e-7);
    }
}

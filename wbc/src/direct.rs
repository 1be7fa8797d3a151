//! The equality-constrained QP, solved directly: `minimize 1/2 x'Px + q'x  s.t.  E x = e`.
//!
//! When no inequality of a QP binds at its optimum, that optimum is the optimum of the QP with
//! its inequalities left out, which a dense null-space method finds in one pass instead of an
//! interior-point method's ten or more factorisations. [`crate::qp::FixedQp::solve_direct`]
//! uses it first and keeps its solution only when it satisfies every row of the full problem.
//!
//! The method: the rows of `E` scaled to unit norm, a Householder QR with column pivoting of
//! `E' = Q [R; 0] Pi'` (the rank `r` from `R`'s diagonal, so dependent rows, such as task rows
//! of several levels that over-determine `x`, are fine when consistent), a particular solution
//! `x0 = Q1 y` from the first `r` pivoted equations, the null-space basis `Z = Q2`, and the
//! reduced problem `(Z'PZ) z = -Z'(P x0 + q)` by Cholesky. Every buffer is sized at
//! construction: no allocation per solve.

/// Why a direct solve gave no solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DirectFailure {
    /// More equality rows than the buffers were sized for.
    TooManyRows,
    /// A zero row with a nonzero right-hand side.
    Inconsistent,
    /// The reduced Hessian is not positive definite.
    NotConvex,
    /// Non-finite data or result.
    NonFinite,
}

/// Rank threshold on the pivots of `R` (rows are unit-normed, so this is relative).
const RANK_TOL: f64 = 1e-10;

/// Workspace of the direct solve for at most `n_max` variables and `m_max` equality rows.
pub struct EqualityQp {
    n: usize,
    n_max: usize,
    m_max: usize,
    /// `E'` column-major, `n x m_max` (column `j` = equality row `j`); Householder vectors and
    /// `R` after the factorisation.
    et: Vec<f64>,
    rhs: Vec<f64>,
    m: usize,
    perm: Vec<usize>,
    beta: Vec<f64>,
    rdiag: Vec<f64>,
    /// Null-space basis, column-major `n x k`.
    z: Vec<f64>,
    /// `P Z`, then the Cholesky factor of `Z'PZ` in its first `k x k` block.
    pz: Vec<f64>,
    h: Vec<f64>,
    x: Vec<f64>,
    g: Vec<f64>,
    w: Vec<f64>,
}

impl EqualityQp {
    /// Buffers for at most `n` variables and `m_max` equality rows.
    pub fn new(n: usize, m_max: usize) -> Self {
        Self {
            n,
            n_max: n,
            m_max,
            et: vec![0.0; n * m_max],
            rhs: vec![0.0; m_max],
            m: 0,
            perm: vec![0; m_max],
            beta: vec![0.0; n.min(m_max)],
            rdiag: vec![0.0; n.min(m_max)],
            z: vec![0.0; n * n],
            pz: vec![0.0; n * n],
            h: vec![0.0; n * n],
            x: vec![0.0; n],
            g: vec![0.0; n],
            w: vec![0.0; n],
        }
    }

    /// Starts a new problem in the first `n` variables (at most the `n` of [`EqualityQp::new`]).
    pub fn clear(&mut self, n: usize) {
        self.n = n.min(self.n_max);
        self.m = 0;
    }

    /// Adds the row `coeffs' x = rhs` (`coeffs.len() == n`).
    pub fn push_row(&mut self, coeffs: impl Iterator<Item = f64>, rhs: f64) -> Result<(), DirectFailure> {
        if self.m == self.m_max {
            return Err(DirectFailure::TooManyRows);
        }
        let col = &mut self.et[self.m * self.n..(self.m + 1) * self.n];
        for (dst, v) in col.iter_mut().zip(coeffs) {
            *dst = v;
        }
        self.rhs[self.m] = rhs;
        self.m += 1;
        Ok(())
    }

    /// The solution of the last successful [`EqualityQp::solve`].
    pub fn solution(&self) -> &[f64] {
        &self.x[..self.n]
    }

    /// Solves with the rows pushed since [`EqualityQp::clear`]; `p(i, j)` reads the symmetric
    /// Hessian (any `i`, `j` below `n`), `q` the gradient.
    pub fn solve(&mut self, p: impl Fn(usize, usize) -> f64, q: &[f64]) -> Result<&[f64], DirectFailure> {
        let n = self.n;
        // Unit rows; a zero row must have a zero right-hand side, and then says nothing.
        let mut m = 0;
        for j in 0..self.m {
            let col = &self.et[j * n..(j + 1) * n];
            let norm = col.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !norm.is_finite() || !self.rhs[j].is_finite() {
                return Err(DirectFailure::NonFinite);
            }
            if norm <= 1e-300 {
                if self.rhs[j].abs() > 1e-12 {
                    return Err(DirectFailure::Inconsistent);
                }
                continue;
            }
            let inv = 1.0 / norm;
            let rhs = self.rhs[j] * inv;
            self.et.copy_within(j * n..(j + 1) * n, m * n);
            for v in &mut self.et[m * n..(m + 1) * n] {
                *v *= inv;
            }
            self.rhs[m] = rhs;
            m += 1;
        }
        for (j, p) in self.perm.iter_mut().enumerate().take(m) {
            *p = j;
        }
        // Householder QR with column pivoting of E' (n x m).
        let mut r = 0;
        for k in 0..n.min(m) {
            let mut best = k;
            let mut best_norm = -1.0;
            for j in k..m {
                let s: f64 = self.et[j * n + k..(j + 1) * n].iter().map(|v| v * v).sum();
                if s > best_norm {
                    best_norm = s;
                    best = j;
                }
            }
            if best_norm.sqrt() <= RANK_TOL {
                break;
            }
            if best != k {
                for i in 0..n {
                    self.et.swap(k * n + i, best * n + i);
                }
                self.perm.swap(k, best);
            }
            let col = &mut self.et[k * n..(k + 1) * n];
            let norm = best_norm.sqrt();
            let alpha = if col[k] > 0.0 { -norm } else { norm };
            col[k] -= alpha;
            let vv: f64 = col[k..].iter().map(|v| v * v).sum();
            let beta = if vv > 0.0 { 2.0 / vv } else { 0.0 };
            self.beta[k] = beta;
            self.rdiag[k] = alpha;
            let (head, tail) = self.et.split_at_mut((k + 1) * n);
            let v = &head[k * n + k..(k + 1) * n];
            for j in 0..m - k - 1 {
                let c = &mut tail[j * n + k..(j + 1) * n];
                let d: f64 = v.iter().zip(c.iter()).map(|(a, b)| a * b).sum::<f64>() * beta;
                for (ci, vi) in c.iter_mut().zip(v) {
                    *ci -= d * vi;
                }
            }
            r = k + 1;
        }
        // Particular solution: R11' y = (Pi' e)[..r], x0 = Q [y; 0].
        let w = &mut self.w[..n];
        w.fill(0.0);
        for j in 0..r {
            let mut s = self.rhs[self.perm[j]];
            for (i, wi) in w.iter().enumerate().take(j) {
                s -= self.et[j * n + i] * wi;
            }
            w[j] = s / self.rdiag[j];
        }
        apply_q(&self.et, &self.beta, n, r, w);
        self.x[..n].copy_from_slice(w);
        // Null-space basis Z = Q [0; I].
        let k = n - r;
        for c in 0..k {
            let zc = &mut self.z[c * n..(c + 1) * n];
            zc.fill(0.0);
            zc[r + c] = 1.0;
            apply_q(&self.et, &self.beta, n, r, zc);
        }
        // g = P x0 + q; PZ; H = Z'PZ; rhs = -Z'g.
        for (i, (g, qi)) in self.g.iter_mut().zip(q).take(n).enumerate() {
            *g = qi + (0..n).map(|j| p(i, j) * self.x[j]).sum::<f64>();
        }
        for c in 0..k {
            for i in 0..n {
                self.pz[c * n + i] = (0..n).map(|j| p(i, j) * self.z[c * n + j]).sum();
            }
        }
        for a in 0..k {
            for b in 0..=a {
                let za = &self.z[a * n..(a + 1) * n];
                let pzb = &self.pz[b * n..(b + 1) * n];
                self.h[a * k + b] = za.iter().zip(pzb).map(|(x, y)| x * y).sum();
            }
            let za = &self.z[a * n..(a + 1) * n];
            self.w[a] = -za.iter().zip(&self.g[..n]).map(|(x, y)| x * y).sum::<f64>();
        }
        // Cholesky H = L L' (lower triangle, row-major k x k), then L L' z = rhs.
        for a in 0..k {
            for b in 0..=a {
                let mut s = self.h[a * k + b];
                for c in 0..b {
                    s -= self.h[a * k + c] * self.h[b * k + c];
                }
                if a == b {
                    if s <= 0.0 || !s.is_finite() {
                        return Err(DirectFailure::NotConvex);
                    }
                    self.h[a * k + a] = s.sqrt();
                } else {
                    self.h[a * k + b] = s / self.h[b * k + b];
                }
            }
        }
        for a in 0..k {
            let mut s = self.w[a];
            for c in 0..a {
                s -= self.h[a * k + c] * self.w[c];
            }
            self.w[a] = s / self.h[a * k + a];
        }
        for a in (0..k).rev() {
            let mut s = self.w[a];
            for c in a + 1..k {
                s -= self.h[c * k + a] * self.w[c];
            }
            self.w[a] = s / self.h[a * k + a];
        }
        for c in 0..k {
            let zc = &self.z[c * n..(c + 1) * n];
            let zc_w = self.w[c];
            for (xi, zi) in self.x[..n].iter_mut().zip(zc) {
                *xi += zc_w * zi;
            }
        }
        if self.x[..n].iter().any(|v| !v.is_finite()) {
            return Err(DirectFailure::NonFinite);
        }
        Ok(&self.x[..n])
    }
}

/// `w = H_0 H_1 ... H_{r-1} w`: the Householder vectors are stored below (and on) the diagonal
/// of the first `r` columns of `et`.
fn apply_q(et: &[f64], beta: &[f64], n: usize, r: usize, w: &mut [f64]) {
    for k in (0..r).rev() {
        let v = &et[k * n + k..(k + 1) * n];
        let d: f64 = v.iter().zip(&w[k..]).map(|(a, b)| a * b).sum::<f64>() * beta[k];
        for (wi, vi) in w[k..].iter_mut().zip(v) {
            *wi -= d * vi;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small problem with a closed form: minimise |x - c|^2 on a plane and a line.
    #[test]
    fn projection_onto_an_affine_set_is_the_closed_form() {
        // minimise (x-c)'(x-c) s.t. x0 + x1 + x2 = 1 (and the same row again, consistent).
        let c = [1.0, 2.0, 3.0];
        let mut e = EqualityQp::new(3, 4);
        e.push_row([1.0, 1.0, 1.0].into_iter(), 1.0).unwrap();
        e.push_row([2.0, 2.0, 2.0].into_iter(), 2.0).unwrap();
        let q: Vec<f64> = c.iter().map(|v| -2.0 * v).collect();
        let x = e.solve(|i, j| if i == j { 2.0 } else { 0.0 }, &q).unwrap().to_vec();
        // x = c - (sum c - 1)/3 * 1.
        for i in 0..3 {
            assert!((x[i] - (c[i] - 5.0 / 3.0)).abs() < 1e-12, "{x:?}");
        }
        // A zero row with a nonzero right-hand side is refused. (A dependent row that
        // contradicts the others is not detected here: the solution meets the independent
        // rows, and the caller's check of every row finds the violated one.)
        e.clear(3);
        e.push_row([0.0, 0.0, 0.0].into_iter(), 1.0).unwrap();
        assert_eq!(e.solve(|i, j| if i == j { 2.0 } else { 0.0 }, &q).unwrap_err(), DirectFailure::Inconsistent);
    }

    #[test]
    fn a_random_problem_meets_its_optimality_conditions() {
        // P = B'B + I (dense), E random 3 x 6: check E x = e and P x + q in range(E').
        let n = 6;
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let b: Vec<f64> = (0..n * n).map(|_| rnd()).collect();
        let mut p = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                p[i * n + j] = (0..n).map(|k| b[k * n + i] * b[k * n + j]).sum::<f64>() + if i == j { 1.0 } else { 0.0 };
            }
        }
        let q: Vec<f64> = (0..n).map(|_| rnd()).collect();
        let rows: Vec<Vec<f64>> = (0..3).map(|_| (0..n).map(|_| rnd()).collect()).collect();
        let rhs: Vec<f64> = (0..3).map(|_| rnd()).collect();
        let mut e = EqualityQp::new(n, 3);
        for (row, r) in rows.iter().zip(&rhs) {
            e.push_row(row.iter().copied(), *r).unwrap();
        }
        let x = e.solve(|i, j| p[i * n + j], &q).unwrap().to_vec();
        for (row, r) in rows.iter().zip(&rhs) {
            let ax: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
            assert!((ax - r).abs() < 1e-12);
        }
        // The gradient is a combination of the rows: least squares on the 3 rows leaves no residual.
        let g: Vec<f64> = (0..n).map(|i| q[i] + (0..n).map(|j| p[i * n + j] * x[j]).sum::<f64>()).collect();
        let gram: Vec<f64> = (0..9).map(|k| rows[k / 3].iter().zip(&rows[k % 3]).map(|(a, b)| a * b).sum()).collect();
        let gr: Vec<f64> = rows.iter().map(|r| r.iter().zip(&g).map(|(a, b)| a * b).sum()).collect();
        let lam = nalgebra::Matrix3::from_row_slice(&gram).try_inverse().unwrap() * nalgebra::Vector3::from_row_slice(&gr);
        for i in 0..n {
            let res = g[i] - (0..3).map(|k| lam[k] * rows[k][i]).sum::<f64>();
            assert!(res.abs() < 1e-10, "residual {res}");
        }
    }
}

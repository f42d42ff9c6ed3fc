//! The inverse of the stacked task matrix `T = [A; J_s]` of Lemma 3 (eq 35) and of its run-time
//! form `T_o` (eqs 42-43), allocation-free, for square and tall `T`.

use crate::error::{LinalgError, Result};

/// `T⁻¹ = [E_b  E_s]` for `T = [Â; J_s]` (eq 35), where `Â` (`r x n`) has orthonormal rows (the
/// primary constraint after Note 1) and `J_s` (`m x n`) stacks the secondary tasks (`J^z`,
/// `J^η` of §4.2, so `E_s = [E_κ  E_γ]`).
///
/// Computed in task-priority form, with `N = I - ÂᵀÂ` and `M = J_s N`:
///
/// ```text
/// E_s = Mᵀ (M Mᵀ + λ² I)⁻¹        E_b = Âᵀ - E_s J_s Âᵀ
/// ```
///
/// * When `T` is square and invertible and `λ = 0`, this *is* `T⁻¹` (`T E = I`), as in the paper.
/// * When `T` is tall (more secondary rows than free directions; e.g. three η joints with
///   `J^z` on a 7-DoF arm, 3 + 2 + 3 = 8 rows), it is the prioritised least-squares inverse: the
///   primary rows still hold exactly (`Â E_b = I`, `Â E_s = 0`, so Lemma 3's `N π = π` keeps
///   holding) and the secondary tasks are met in the least-squares sense.
/// * With `λ > 0` it is the damped least-squares inverse used near singularities at run time.
///
/// All buffers are sized at construction ([`new`](Self::new)); [`compute`](Self::compute) does
/// not allocate, so it runs per sample when fitting and per control step when executing.
#[derive(Debug, Clone)]
pub struct PriorityInverse {
    n: usize,
    r_max: usize,
    m: usize,
    r: usize,
    /// `M = J_s N`, then `G⁻¹ M`, `m x n`.
    mm: Vec<f64>,
    /// `J_s Âᵀ`, `m x r_max`.
    jsa: Vec<f64>,
    /// Cholesky factor of `G = M Mᵀ + λ² I`, `m x m`, or of `KᵀK + λ² I`, `(n - r)²` (lower
    /// triangle).
    gram: Vec<f64>,
    /// Orthonormal basis `Z` of the null space of `Â`, `n x (n - r)` column-major by basis
    /// vector (tall branch).
    z: Vec<f64>,
    /// `K = J_s Z`, `m x (n - r)` (tall branch), then `C⁻¹ Kᵀ` stored `(n - r) x m`.
    kz: Vec<f64>,
    e_b: Vec<f64>,
    e_s: Vec<f64>,
    min_pivot: f64,
}

/// The damping schedule of [`PriorityInverse::compute_scheduled`]: no damping while `T` is well
/// conditioned, then `λ = λ_max sqrt(1 - pivot / pivot_0)` as the relative pivot (see
/// [`PriorityInverse::compute`]) falls below `pivot_0`, reaching `λ_max` at an exactly
/// singular `T`. Near a singularity of `T = [A; J^z; J^η]` the exact inverse (and so eq 37's
/// `π`) grows without bound; the schedule bounds it, and it is the same in the policy fit,
/// the policy's evaluation and the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampingSchedule {
    /// `pivot_0`: relative pivot below which damping starts. Default 1e-4.
    pub singular_pivot: f64,
    /// `λ_max`: damping at an exactly singular `T`. Default 0.02.
    pub max_damping: f64,
}

impl Default for DampingSchedule {
    fn default() -> Self {
        Self {
            singular_pivot: 1e-4,
            max_damping: 0.02,
        }
    }
}

impl DampingSchedule {
    /// No damping ever: the exact (or least-squares) inverse, failing at singular `T`.
    pub const NONE: Self = Self {
        singular_pivot: 0.0,
        max_damping: 0.0,
    };

    /// `λ` for a relative pivot.
    pub fn damping(&self, pivot: f64) -> f64 {
        if pivot < self.singular_pivot {
            self.max_damping * (1.0 - pivot / self.singular_pivot).max(0.0).sqrt()
        } else {
            0.0
        }
    }
}

impl PriorityInverse {
    /// Buffers for up to `r_max` primary rows, `m` secondary rows and `n` columns.
    pub fn new(r_max: usize, m: usize, n: usize) -> Self {
        Self {
            n,
            r_max,
            m,
            r: 0,
            mm: vec![0.0; m * n],
            jsa: vec![0.0; m * r_max],
            gram: vec![0.0; m.max(n) * m.max(n)],
            z: vec![0.0; n * n],
            kz: vec![0.0; m * n],
            e_b: vec![0.0; n * r_max],
            e_s: vec![0.0; n * m],
            min_pivot: 0.0,
        }
    }

    /// Computes `E_b` and `E_s` for the first `r` rows of `a_hat` (`r x n` row-major, rows
    /// orthonormal; further rows ignored) and `j_s` (`m x n` row-major), with damping `λ ≥ 0`.
    ///
    /// Returns the smallest squared Cholesky pivot of `M Mᵀ + λ² I` relative to its largest
    /// diagonal entry: a cheap conditioning indicator (0 for singular, 1 for perfectly
    /// conditioned) on which callers base a damping schedule.
    ///
    /// # Errors
    /// [`LinalgError::DimensionMismatch`] for wrong buffer lengths or `r > r_max`,
    /// [`LinalgError::NonFinite`] for a NaN or infinite input, [`LinalgError::InvalidOption`] for
    /// a negative or non-finite `λ`, [`LinalgError::Singular`] when a secondary row has no
    /// direction left in the null space of `Â` (relative pivot below `n · ε`, only possible
    /// with `λ = 0`). On error the outputs are zero.
    pub fn compute(&mut self, a_hat: &[f64], r: usize, j_s: &[f64], damping: f64) -> Result<f64> {
        let res = self.compute_inner(a_hat, r, j_s, damping);
        if res.is_err() {
            self.e_b.fill(0.0);
            self.e_s.fill(0.0);
            self.min_pivot = 0.0;
        }
        res
    }

    /// [`compute`](Self::compute) with the damping of `schedule`: undamped first, then, when
    /// the relative pivot is below the schedule's threshold (or `T` is singular), again with
    /// the scheduled `λ`. Returns the `λ` used.
    ///
    /// # Errors
    /// As [`compute`](Self::compute); [`LinalgError::Singular`] only for a schedule without
    /// damping.
    pub fn compute_scheduled(
        &mut self,
        a_hat: &[f64],
        r: usize,
        j_s: &[f64],
        schedule: DampingSchedule,
    ) -> Result<f64> {
        let pivot = match self.compute(a_hat, r, j_s, 0.0) {
            Ok(p) => p,
            Err(LinalgError::Singular { .. }) if schedule.max_damping > 0.0 => 0.0,
            Err(e) => return Err(e),
        };
        let lambda = schedule.damping(pivot);
        if lambda > 0.0 {
            self.compute(a_hat, r, j_s, lambda)?;
        }
        Ok(lambda)
    }

    fn compute_inner(&mut self, a_hat: &[f64], r: usize, j_s: &[f64], lambda: f64) -> Result<f64> {
        let (n, m) = (self.n, self.m);
        if r > self.r_max || a_hat.len() < r * n {
            return Err(LinalgError::DimensionMismatch {
                what: "Â (primary rows of T)",
                expected_rows: r.min(self.r_max),
                expected_cols: n,
                found_rows: a_hat.len() / n.max(1),
                found_cols: n,
            });
        }
        if j_s.len() != m * n {
            return Err(LinalgError::DimensionMismatch {
                what: "J_s (secondary rows of T)",
                expected_rows: m,
                expected_cols: n,
                found_rows: j_s.len() / n.max(1),
                found_cols: n,
            });
        }
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(LinalgError::InvalidOption {
                name: "damping",
                value: lambda,
                hint: "the damping λ must be finite and non-negative",
            });
        }
        for (what, v, cols) in [("Â", &a_hat[..r * n], n), ("J_s", j_s, n)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(LinalgError::NonFinite {
                    what,
                    row: i / cols,
                    col: i % cols,
                    value: v[i],
                });
            }
        }
        self.r = r;
        let a = &a_hat[..r * n];
        // J_s Âᵀ (m x r) and M = J_s - (J_s Âᵀ) Â.
        for i in 0..m {
            let js = &j_s[i * n..(i + 1) * n];
            for k in 0..r {
                self.jsa[i * r + k] = dot(js, &a[k * n..(k + 1) * n]);
            }
            let row = &mut self.mm[i * n..(i + 1) * n];
            row.copy_from_slice(js);
            for k in 0..r {
                let c = self.jsa[i * r + k];
                for (d, q) in row.iter_mut().zip(&a[k * n..(k + 1) * n]) {
                    *d -= c * q;
                }
            }
        }
        let min_pivot = if m <= n - r.min(n) {
            self.row_space(lambda)?
        } else {
            self.null_space_basis(a, lambda)?
        };
        // E_b = Âᵀ - E_s (J_s Âᵀ) (n x r).
        for c in 0..n {
            for k in 0..r {
                let mut v = a[k * n + c];
                for i in 0..m {
                    v -= self.e_s[c * m + i] * self.jsa[i * r + k];
                }
                self.e_b[c * r + k] = v;
            }
        }
        self.min_pivot = min_pivot;
        Ok(min_pivot)
    }

    /// `m ≤ n - r`: `E_s = Mᵀ (M Mᵀ + λ² I)⁻¹` through an `m x m` Cholesky factorisation.
    fn row_space(&mut self, lambda: f64) -> Result<f64> {
        let (n, m) = (self.n, self.m);
        let l2 = lambda * lambda;
        for i in 0..m {
            for j in 0..=i {
                let v = dot(&self.mm[i * n..(i + 1) * n], &self.mm[j * n..(j + 1) * n]);
                self.gram[i * m + j] = if i == j { v + l2 } else { v };
            }
        }
        let min_pivot = cholesky(&mut self.gram, m, n)?;
        // X = G⁻¹ M column by column; E_s = Xᵀ.
        for c in 0..n {
            for i in 0..m {
                self.e_s[c * m + i] = self.mm[i * n + c];
            }
            cholesky_solve(&self.gram, m, &mut self.e_s[c * m..(c + 1) * m]);
        }
        Ok(min_pivot)
    }

    /// `m > n - r` (tall `T`): with `Z` an orthonormal basis of the null space of `Â` and
    /// `K = J_s Z`, `E_s = Z (KᵀK + λ² I)⁻¹ Kᵀ` (the same matrix as the row-space form whenever
    /// both exist, by the push-through identity).
    fn null_space_basis(&mut self, a: &[f64], lambda: f64) -> Result<f64> {
        let (n, m, r) = (self.n, self.m, self.r);
        let f = n - r;
        // Z by pivoted Gram-Schmidt of the unit vectors against Â's rows and the kept columns.
        let mut kept = 0;
        while kept < f {
            let mut best = (0, -1.0f64);
            for j in 0..n {
                let (done, rest) = self.z.split_at_mut(kept * n);
                let v = &mut rest[..n];
                v.fill(0.0);
                v[j] = 1.0;
                orthogonalise(v, a, r, n);
                orthogonalise(v, done, kept, n);
                let norm = dot(v, v);
                if norm > best.1 {
                    best = (j, norm);
                }
            }
            {
                let (done, rest) = self.z.split_at_mut(kept * n);
                let v = &mut rest[..n];
                v.fill(0.0);
                v[best.0] = 1.0;
                for _ in 0..2 {
                    orthogonalise(v, a, r, n);
                    orthogonalise(v, done, kept, n);
                }
            }
            let v = &mut self.z[kept * n..(kept + 1) * n];
            let norm = dot(v, v).sqrt();
            v.iter_mut().for_each(|x| *x /= norm);
            kept += 1;
        }
        // K = J_s Z (m x f), stored row-major in kz.
        for i in 0..m {
            for k in 0..f {
                self.kz[i * f + k] = dot(&self.mm[i * n..(i + 1) * n], &self.z[k * n..(k + 1) * n]);
            }
        }
        // C = KᵀK + λ² I (f x f).
        let l2 = lambda * lambda;
        for i in 0..f {
            for j in 0..=i {
                let v: f64 = (0..m)
                    .map(|k| self.kz[k * f + i] * self.kz[k * f + j])
                    .sum();
                self.gram[i * f + j] = if i == j { v + l2 } else { v };
            }
        }
        let min_pivot = cholesky(&mut self.gram, f, n)?;
        // E_s = Z C⁻¹ Kᵀ: for each secondary row i, y = C⁻¹ K[i, :]ᵀ, column i of E_s = Z y.
        for i in 0..m {
            let y = &mut self.mm[i * n..i * n + f];
            y.copy_from_slice(&self.kz[i * f..(i + 1) * f]);
            cholesky_solve(&self.gram, f, y);
            for c in 0..n {
                self.e_s[c * m + i] = (0..f).map(|k| self.z[k * n + c] * y[k]).sum();
            }
        }
        Ok(min_pivot)
    }

    /// `E_b` (`n x r`, row-major, `r` from the last [`compute`](Self::compute)).
    pub fn e_b(&self) -> &[f64] {
        &self.e_b[..self.n * self.r]
    }

    /// `E_s = [E_κ  E_γ]` (`n x m`, row-major).
    pub fn e_s(&self) -> &[f64] {
        &self.e_s
    }

    /// Primary rows `r` of the last computation.
    pub fn primary_rows(&self) -> usize {
        self.r
    }

    /// Secondary rows `m`.
    pub fn secondary_rows(&self) -> usize {
        self.m
    }

    /// Columns `n`.
    pub fn cols(&self) -> usize {
        self.n
    }

    /// The conditioning indicator returned by the last [`compute`](Self::compute).
    pub fn min_pivot(&self) -> f64 {
        self.min_pivot
    }

    /// `out = E_s y` for a secondary-task vector `y` (length `m`; e.g. `[κ; γ]`).
    ///
    /// # Panics
    /// When `y.len() != m` or `out.len() != n`.
    pub fn apply_secondary(&self, y: &[f64], out: &mut [f64]) {
        let m = self.m;
        assert!(
            y.len() == m && out.len() == self.n,
            "secondary vector length"
        );
        for (c, o) in out.iter_mut().enumerate() {
            *o = dot(&self.e_s[c * m..(c + 1) * m], y);
        }
    }
}

/// Subtracts from `v` its components along the first `k` rows of `basis` (orthonormal).
fn orthogonalise(v: &mut [f64], basis: &[f64], k: usize, n: usize) {
    for q in basis[..k * n].chunks_exact(n) {
        let c = dot(q, v);
        for (vi, qi) in v.iter_mut().zip(q) {
            *vi -= c * qi;
        }
    }
}

/// In-place Cholesky factorisation of the `dim x dim` matrix whose lower triangle is in `g`
/// (row-major, stride `dim`). Returns the smallest pivot relative to the largest diagonal entry.
fn cholesky(g: &mut [f64], dim: usize, n: usize) -> Result<f64> {
    let max_diag = (0..dim).map(|i| g[i * dim + i]).fold(0.0f64, f64::max);
    let thr = (n.max(1) as f64) * f64::EPSILON * max_diag;
    let mut min_pivot = 1.0f64;
    for j in 0..dim {
        let mut d = g[j * dim + j];
        for k in 0..j {
            d -= g[j * dim + k] * g[j * dim + k];
        }
        if d <= thr || max_diag == 0.0 || !d.is_finite() {
            return Err(LinalgError::Singular {
                what: "T = [A; J_s] (eq 35)",
                row: j,
                pivot: d,
            });
        }
        min_pivot = min_pivot.min(d / max_diag);
        let ljj = d.sqrt();
        g[j * dim + j] = ljj;
        for i in j + 1..dim {
            let mut v = g[i * dim + j];
            for k in 0..j {
                v -= g[i * dim + k] * g[j * dim + k];
            }
            g[i * dim + j] = v / ljj;
        }
    }
    Ok(min_pivot)
}

/// Solves `L Lᵀ y = y` in place with the factor from [`cholesky`].
fn cholesky_solve(l: &[f64], dim: usize, y: &mut [f64]) {
    for i in 0..dim {
        let mut v = y[i];
        for k in 0..i {
            v -= l[i * dim + k] * y[k];
        }
        y[i] = v / l[i * dim + i];
    }
    for i in (0..dim).rev() {
        let mut v = y[i];
        for k in i + 1..dim {
            v -= l[k * dim + i] * y[k];
        }
        y[i] = v / l[i * dim + i];
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

//! Sufficient statistics of the constraint-learning problem (eqs 18-21), in streaming form.
//!
//! Estimating `w = [w_A w_b]` only needs two Gram matrices of the data:
//!
//! * `R = (1/N) Σ_t h(t) h(t)ᵀ` with `h(t) = [Φ_A(t) u(t); -Φ_b(t)]`, the columns of `H` in
//!   eq 21 (so `R = H Hᵀ / N`, eq 18), and
//! * `Q_a = (1/N) Σ_t Φ_A(t) Φ_A(t)ᵀ`, the averaged unit-norm constraint (eq 20).
//!
//! [`ConstraintStatistics`] keeps the two sums and the sample count: `O(d²)` memory whatever the
//! number of samples, with `d = w_A + w_b`. Two accumulators over disjoint data merge into the
//! accumulator of the concatenated data ([`ConstraintStatistics::merge`]), so chunks, files and
//! threads combine.
//!
//! # Summation accuracy
//!
//! Every entry is summed with Neumaier's compensated (Kahan-Babuška) summation, using Knuth's
//! branch-free TwoSum for the rounding error of each addition: each entry keeps a running sum and
//! a running compensation, and a merge adds both. The error of an entry after `N` samples is
//! bounded by `2ε |Σx| + O(N ε²) Σ|x|` (ε = 2^-53) instead of the `O(N ε) Σ|x|` of naive
//! summation, so 10⁸ samples lose no more accuracy than a handful, and a merged accumulator
//! agrees with the sequential one to within a few ulps of the sum, independent of how the data
//! was split.

use faer::{Mat, MatRef};

use crate::check::{ensure_finite_slice, ensure_shape};
use crate::error::{LinalgError, Result};

/// One compensated running sum per entry of a packed symmetric matrix (upper triangle, column
/// by column: entry `(i, j)`, `i <= j`, lives at `j (j + 1) / 2 + i`).
#[derive(Debug, Clone, PartialEq)]
struct CompensatedSym {
    dim: usize,
    sum: Vec<f64>,
    comp: Vec<f64>,
}

/// Compensated addition: Knuth's branch-free TwoSum gives the exact rounding error of `s + x`,
/// which is accumulated in `comp` (Neumaier/Kahan-Babuška summation).
#[inline(always)]
fn neumaier(sum: &mut f64, comp: &mut f64, x: f64) {
    let s = *sum;
    let t = s + x;
    let bp = t - s;
    let ap = t - bp;
    *comp += (s - ap) + (x - bp);
    *sum = t;
}

impl CompensatedSym {
    fn new(dim: usize) -> Self {
        let len = dim * (dim + 1) / 2;
        Self {
            dim,
            sum: vec![0.0; len],
            comp: vec![0.0; len],
        }
    }

    /// Adds a packed contribution (same layout as the sums).
    #[inline]
    fn add_packed(&mut self, x: &[f64]) {
        for ((s, c), &x) in self.sum.iter_mut().zip(self.comp.iter_mut()).zip(x) {
            neumaier(s, c, x);
        }
    }

    fn merge(&mut self, other: &Self) {
        for k in 0..self.sum.len() {
            neumaier(&mut self.sum[k], &mut self.comp[k], other.sum[k]);
            self.comp[k] += other.comp[k];
        }
    }

    /// The full symmetric matrix `scale · Σ`.
    fn to_mat(&self, scale: f64) -> Mat<f64> {
        let mut m = Mat::zeros(self.dim, self.dim);
        let mut k = 0;
        for j in 0..self.dim {
            for i in 0..=j {
                let v = (self.sum[k] + self.comp[k]) * scale;
                m[(i, j)] = v;
                m[(j, i)] = v;
                k += 1;
            }
        }
        m
    }
}

/// Streaming accumulator of `Σ h hᵀ` and `Σ Φ_A Φ_Aᵀ` (eqs 18, 20, 21).
///
/// Create it with the regressor sizes `w_A` (rows of `Φ_A`) and `w_b` (length of `Φ_b`, 0 when
/// the task is `b = 0`), push samples, merge partial accumulators, then read the means
/// [`r_mean`](Self::r_mean) and [`q_a_mean`](Self::q_a_mean) or solve directly with
/// [`crate::constraint_gevp`].
///
/// Pushing a sample does not allocate (after the first sample sized the `Φ_A` scratch).
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintStatistics {
    w_a: usize,
    w_b: usize,
    r: CompensatedSym,
    q_a: CompensatedSym,
    samples: u64,
    /// Scratch for `h = [Φ_A u; -Φ_b]`, sized `w_A + w_b` once.
    h: Vec<f64>,
    /// Scratch for the packed `h hᵀ` of one sample.
    hh: Vec<f64>,
    /// Scratch for the packed `Φ_A Φ_Aᵀ` of one sample.
    gram: Vec<f64>,
    /// Scratch copy of `Φ_A`, row-major; grows to `w_A x n` on the first sample, then reused.
    phi_rows: Vec<f64>,
}

/// Writes the packed upper triangle of `v vᵀ`.
#[inline]
fn packed_outer(v: &[f64], out: &mut [f64]) {
    let mut k = 0;
    for j in 0..v.len() {
        let vj = v[j];
        for &vi in &v[..=j] {
            out[k] = vi * vj;
            k += 1;
        }
    }
}

/// Copies `M` (`rows x n`) into `rows` contiguous rows of `buf` (row-major), so that the hot
/// loops below run over slices without strides or bounds checks.
#[inline]
fn copy_rows(m: MatRef<'_, f64>, buf: &mut Vec<f64>) {
    let (rows, n) = (m.nrows(), m.ncols());
    buf.resize(rows * n, 0.0);
    for j in 0..n {
        let col = m.col(j);
        match col.try_as_col_major() {
            Some(c) => {
                for (i, &v) in c.as_slice().iter().enumerate() {
                    buf[i * n + j] = v;
                }
            }
            None => {
                for i in 0..rows {
                    buf[i * n + j] = col[i];
                }
            }
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Writes the packed upper triangle of `M Mᵀ` for `M` stored row-major with rows of length `n`.
#[inline]
fn packed_gram(rows: &[f64], n: usize, out: &mut [f64]) {
    let mut k = 0;
    for (j, rj) in rows.chunks_exact(n).enumerate() {
        for ri in rows.chunks_exact(n).take(j + 1) {
            out[k] = dot(ri, rj);
            k += 1;
        }
    }
}

/// `true` when every entry is finite (one multiply-add per entry, no branch).
#[inline]
fn all_finite(v: &[f64]) -> bool {
    v.iter().fold(0.0, |acc, &x| acc + x * 0.0) == 0.0
}

impl ConstraintStatistics {
    /// An empty accumulator for `w_a` rows of `Φ_A` and `w_b` entries of `Φ_b`.
    ///
    /// # Errors
    /// [`LinalgError::InvalidOption`] when `w_a` is zero: without `Φ_A` there is no constraint.
    pub fn new(w_a: usize, w_b: usize) -> Result<Self> {
        if w_a == 0 {
            return Err(LinalgError::InvalidOption {
                name: "w_a",
                value: 0.0,
                hint: "the constraint regressor Φ_A needs at least one row",
            });
        }
        let d = w_a + w_b;
        Ok(Self {
            w_a,
            w_b,
            r: CompensatedSym::new(d),
            q_a: CompensatedSym::new(w_a),
            samples: 0,
            h: vec![0.0; d],
            hh: vec![0.0; d * (d + 1) / 2],
            gram: vec![0.0; w_a * (w_a + 1) / 2],
            phi_rows: Vec::new(),
        })
    }

    /// Rows of `Φ_A` (`w_A`).
    pub fn w_a(&self) -> usize {
        self.w_a
    }

    /// Length of `Φ_b` (`w_b`).
    pub fn w_b(&self) -> usize {
        self.w_b
    }

    /// `d = w_A + w_b`, the length of `h` and of each parameter vector `θ`.
    pub fn dim(&self) -> usize {
        self.w_a + self.w_b
    }

    /// Number of samples accumulated.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Adds one sample from the paper's quantities: `Φ_A(t)` (`w_A x n`), `u(t)` (`n`) and
    /// `Φ_b(t)` (`w_b`). Forms `h = [Φ_A u; -Φ_b]` (eq 17) and adds `h hᵀ` and `Φ_A Φ_Aᵀ`.
    ///
    /// # Errors
    /// [`LinalgError::DimensionMismatch`] for wrong sizes, [`LinalgError::NonFinite`] (with the
    /// sample index as column) for NaN or infinite input. A rejected sample changes nothing.
    pub fn push_sample(&mut self, phi_a: MatRef<'_, f64>, u: &[f64], phi_b: &[f64]) -> Result<()> {
        let n = u.len();
        ensure_shape("Φ_A", phi_a, self.w_a, n)?;
        self.ensure_len("Φ_b", phi_b.len(), self.w_b)?;
        copy_rows(phi_a, &mut self.phi_rows);
        if n > 0 {
            for (hi, row) in self.h.iter_mut().zip(self.phi_rows.chunks_exact(n)) {
                *hi = dot(row, u);
            }
        } else {
            self.h[..self.w_a].fill(0.0);
        }
        for (dst, &p) in self.h[self.w_a..].iter_mut().zip(phi_b) {
            *dst = -p;
        }
        packed_outer(&self.h, &mut self.hh);
        if n > 0 {
            packed_gram(&self.phi_rows, n, &mut self.gram);
        } else {
            self.gram.fill(0.0);
        }
        // A non-finite input makes some product non-finite (∞·0 = NaN, ∞² = ∞); only then scan
        // the inputs to name the culprit.
        if !(all_finite(&self.hh) && all_finite(&self.gram)) {
            let col = self.samples as usize;
            ensure_finite_slice("u", u, col)?;
            ensure_finite_slice("Φ_b", phi_b, col)?;
            ensure_phi_a_finite(phi_a, col)?;
            return Err(LinalgError::Overflow {
                what: "sample outer products (entries beyond 1e154)",
            });
        }
        self.r.add_packed(&self.hh);
        self.q_a.add_packed(&self.gram);
        self.samples += 1;
        Ok(())
    }

    /// Adds one sample given `h = [Φ_A u; -Φ_b]` (one column of `H`, eq 21) and `Φ_A`
    /// (`w_A x n`, any `n`), for callers that form `h` themselves.
    ///
    /// # Errors
    /// As [`push_sample`](Self::push_sample).
    pub fn push(&mut self, h: &[f64], phi_a: MatRef<'_, f64>) -> Result<()> {
        self.ensure_len("h", h.len(), self.dim())?;
        if phi_a.nrows() != self.w_a {
            return Err(LinalgError::DimensionMismatch {
                what: "Φ_A",
                expected_rows: self.w_a,
                expected_cols: phi_a.ncols(),
                found_rows: phi_a.nrows(),
                found_cols: phi_a.ncols(),
            });
        }
        packed_outer(h, &mut self.hh);
        let n = phi_a.ncols();
        copy_rows(phi_a, &mut self.phi_rows);
        if n > 0 {
            packed_gram(&self.phi_rows, n, &mut self.gram);
        } else {
            self.gram.fill(0.0);
        }
        if !(all_finite(&self.hh) && all_finite(&self.gram)) {
            let col = self.samples as usize;
            ensure_finite_slice("h", h, col)?;
            ensure_phi_a_finite(phi_a, col)?;
            return Err(LinalgError::Overflow {
                what: "sample outer products (entries beyond 1e154)",
            });
        }
        self.r.add_packed(&self.hh);
        self.q_a.add_packed(&self.gram);
        self.samples += 1;
        Ok(())
    }

    /// Adds the statistics of `other` (disjoint data) to `self`: afterwards `self` holds the
    /// statistics of the concatenated data, to the accuracy described in the module docs.
    ///
    /// # Errors
    /// [`LinalgError::DimensionMismatch`] when the regressor sizes differ.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        if self.w_a != other.w_a || self.w_b != other.w_b {
            return Err(LinalgError::DimensionMismatch {
                what: "merged ConstraintStatistics (w_A x w_b)",
                expected_rows: self.w_a,
                expected_cols: self.w_b,
                found_rows: other.w_a,
                found_cols: other.w_b,
            });
        }
        self.r.merge(&other.r);
        self.q_a.merge(&other.q_a);
        self.samples += other.samples;
        Ok(())
    }

    /// `Σ h hᵀ` (`d x d`), unnormalised.
    pub fn r_sum(&self) -> Mat<f64> {
        self.r.to_mat(1.0)
    }

    /// `R = (1/N) Σ h hᵀ` (`d x d`), the integral of eq 18 as a sample mean.
    ///
    /// # Errors
    /// [`LinalgError::TooFewSamples`] when no sample was pushed.
    pub fn r_mean(&self) -> Result<Mat<f64>> {
        Ok(self.r.to_mat(self.inv_count()?))
    }

    /// `Q_a = (1/N) Σ Φ_A Φ_Aᵀ` (`w_A x w_A`), the block of eq 20.
    ///
    /// # Errors
    /// [`LinalgError::TooFewSamples`] when no sample was pushed.
    pub fn q_a_mean(&self) -> Result<Mat<f64>> {
        Ok(self.q_a.to_mat(self.inv_count()?))
    }

    fn inv_count(&self) -> Result<f64> {
        if self.samples == 0 {
            return Err(LinalgError::TooFewSamples {
                what: "constraint statistics",
                samples: 0,
                unknowns: self.dim(),
            });
        }
        Ok(1.0 / self.samples as f64)
    }

    fn ensure_len(&self, what: &'static str, found: usize, expected: usize) -> Result<()> {
        if found == expected {
            Ok(())
        } else {
            Err(LinalgError::DimensionMismatch {
                what,
                expected_rows: expected,
                expected_cols: 1,
                found_rows: found,
                found_cols: 1,
            })
        }
    }
}

fn ensure_phi_a_finite(phi_a: MatRef<'_, f64>, col: usize) -> Result<()> {
    for j in 0..phi_a.ncols() {
        for i in 0..phi_a.nrows() {
            let value = phi_a[(i, j)];
            if !value.is_finite() {
                return Err(LinalgError::NonFinite {
                    what: "Φ_A",
                    row: i,
                    col,
                    value,
                });
            }
        }
    }
    Ok(())
}

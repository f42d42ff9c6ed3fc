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
//! Samples are summed plainly in blocks of 64, and every block sum is added to the running
//! total with Neumaier's compensated (Kahan-Babuška) summation, using Knuth's branch-free TwoSum
//! for the rounding error of each addition. The error of an entry after `N` samples is then
//! bounded by `(64 + 2) ε Σ|x| + O(N ε²) Σ|x|` (ε = 2^-53), independent of `N` to first order,
//! instead of the `O(N ε) Σ|x|` of naive summation: 10⁸ samples lose no more accuracy than a
//! block, and a merged accumulator agrees with the sequential one to that accuracy whatever the
//! split. Blocking makes a sample cost one multiply-add per entry instead of a TwoSum.
//!
//! [`ConstraintStatistics::block_push`] forms the same block sums as matrix products
//! (`H Hᵀ` and `[Φ_A(1) … Φ_A(64)] [Φ_A(1) … Φ_A(64)]ᵀ`, faer's SIMD kernels) through a
//! reusable [`BlockWorkspace`]: the per-sample loop of demonstrations with state-dependent
//! regressors (e.g. 19 x 19 and 9 x 9 sums of a 7-DoF planar surface).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::check::{ensure_finite_slice, ensure_shape};
use crate::error::{LinalgError, Result};

/// One compensated running sum per entry of a packed symmetric matrix (upper triangle, column
/// by column: entry `(i, j)`, `i <= j`, lives at `j (j + 1) / 2 + i`), fed through a plain
/// `pending` block sum that is added, compensated, every [`BLOCK`] samples.
#[derive(Debug, Clone, PartialEq)]
struct CompensatedSym {
    dim: usize,
    sum: Vec<f64>,
    comp: Vec<f64>,
    pending: Vec<f64>,
}

/// Samples summed plainly before one compensated addition: the in-block rounding error is that
/// of a 64-term sum (at most `64 ε Σ|x|`, typically `8 ε Σ|x|`), independent of the total count.
const BLOCK: u64 = 64;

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
            pending: vec![0.0; len],
        }
    }

    /// `pending += v vᵀ` (packed).
    #[inline]
    fn add_outer(&mut self, v: &[f64]) {
        let mut k = 0;
        for j in 0..v.len() {
            let vj = v[j];
            for (p, &vi) in self.pending[k..=k + j].iter_mut().zip(&v[..=j]) {
                *p += vi * vj;
            }
            k += j + 1;
        }
    }

    /// `pending += M Mᵀ` for `M` stored row-major with rows of length `n`.
    #[inline]
    fn add_gram(&mut self, rows: &[f64], n: usize) {
        if n == 0 {
            return;
        }
        let mut k = 0;
        for (j, rj) in rows.chunks_exact(n).enumerate() {
            for ri in rows.chunks_exact(n).take(j + 1) {
                self.pending[k] += dot(ri, rj);
                k += 1;
            }
        }
    }

    /// `pending += c · x` (packed).
    #[inline]
    fn add_scaled(&mut self, x: &[f64], c: f64) {
        for (p, &x) in self.pending.iter_mut().zip(x) {
            *p += c * x;
        }
    }

    /// Adds the pending block to the compensated sums.
    fn flush(&mut self) {
        for ((s, c), p) in self
            .sum
            .iter_mut()
            .zip(self.comp.iter_mut())
            .zip(self.pending.iter_mut())
        {
            neumaier(s, c, *p);
            *p = 0.0;
        }
    }

    /// `pending += upper triangle of the symmetric `m`` (packed).
    #[inline]
    fn add_upper(&mut self, m: &Mat<f64>) {
        let mut k = 0;
        for j in 0..self.dim {
            for (i, p) in self.pending[k..=k + j].iter_mut().enumerate() {
                *p += m[(i, j)];
            }
            k += j + 1;
        }
    }

    fn merge(&mut self, other: &Self) {
        for k in 0..self.sum.len() {
            neumaier(&mut self.sum[k], &mut self.comp[k], other.sum[k]);
            neumaier(&mut self.sum[k], &mut self.comp[k], other.pending[k]);
            self.comp[k] += other.comp[k];
        }
    }

    /// The full symmetric matrix `scale · Σ`.
    fn to_mat(&self, scale: f64) -> Mat<f64> {
        let mut m = Mat::zeros(self.dim, self.dim);
        let mut k = 0;
        for j in 0..self.dim {
            for i in 0..=j {
                let v = (self.sum[k] + (self.comp[k] + self.pending[k])) * scale;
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
    /// Samples in the pending (plainly summed) block.
    pending: u64,
    /// Scratch for `h = [Φ_A u; -Φ_b]`, sized `w_A + w_b` once.
    h: Vec<f64>,
    /// Scratch for the packed `Φ_A Φ_Aᵀ` of a fixed `Φ_A`.
    gram: Vec<f64>,
    /// Scratch copy of `Φ_A`, row-major; grows to `w_A x n` on the first sample, then reused.
    phi_rows: Vec<f64>,
    /// Scratch for a strided action column.
    u_scratch: Vec<f64>,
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

/// Largest magnitude accepted in `h` and `Φ_A`: products and sums of entries below it cannot
/// overflow for any realistic size and sample count.
const MAX_ENTRY: f64 = 1e100;

/// `true` when every entry is finite and below [`MAX_ENTRY`] in magnitude.
#[inline]
fn bounded(v: &[f64]) -> bool {
    // Without early exit (`&`, not `&&`): a branch-free loop that vectorises; NaN fails `<`.
    v.iter().fold(true, |ok, x| ok & (x.abs() < MAX_ENTRY))
}

/// A [`ConstraintStatistics`] as plain numbers: the regressor sizes, the sample counts and,
/// for `Σ h hᵀ` (`r`) and `Σ Φ_A Φ_Aᵀ` (`q_a`), the packed upper triangles of the compensated
/// sum, its compensation and the pending block.
#[derive(Debug, Clone, PartialEq)]
pub struct StatisticsParts {
    /// Rows of `Φ_A`.
    pub w_a: usize,
    /// Length of `Φ_b`.
    pub w_b: usize,
    /// Samples accumulated.
    pub samples: u64,
    /// Samples in the pending block.
    pub pending: u64,
    /// `Σ h hᵀ`: sum, compensation, pending block.
    pub r: [Vec<f64>; 3],
    /// `Σ Φ_A Φ_Aᵀ`: sum, compensation, pending block.
    pub q_a: [Vec<f64>; 3],
}

/// Reusable buffers for adding samples to a [`ConstraintStatistics`] a block at a time
/// ([`ConstraintStatistics::block_push`]): up to 64 samples' `h` (the columns of
/// `H`, eq 21) and `Φ_A` side by side, whose sums `H Hᵀ` and `Σ Φ_A Φ_Aᵀ` are then two matrix
/// products (faer's SIMD kernels) instead of one packed outer product and `w_A (w_A + 1) / 2`
/// dot products per sample — the same block sums as [`push_sample`](ConstraintStatistics::push_sample),
/// up to rounding.
///
/// Sized once for `w_A`, `w_b` and the action length `n` (e.g. one per thread, as pinocchio
/// separates `Model` from `Data`); pushing through it does not allocate (faer's matrix-product
/// kernel sizes a per-thread packing buffer once, on its first call in a thread).
#[derive(Debug, Clone)]
pub struct BlockWorkspace {
    w_a: usize,
    w_b: usize,
    n: usize,
    /// Samples buffered.
    len: usize,
    /// `h` of each buffered sample: `d x BLOCK`, column-major.
    h: Vec<f64>,
    /// `Φ_A` of each buffered sample, side by side: `w_A x (n · BLOCK)`, column-major.
    phi: Vec<f64>,
    /// `H Hᵀ` of a block (`d x d`).
    r: Mat<f64>,
    /// `Σ Φ_A Φ_Aᵀ` of a block (`w_A x w_A`).
    q: Mat<f64>,
}

/// Empty buffers, for no statistics (`w_A = 0`); e.g. as the placeholder of `std::mem::take`.
impl Default for BlockWorkspace {
    fn default() -> Self {
        Self::new(0, 0, 0)
    }
}

impl BlockWorkspace {
    /// Whether these buffers were made for `w_a`, `w_b` and `n`.
    pub fn fits(&self, w_a: usize, w_b: usize, n: usize) -> bool {
        (self.w_a, self.w_b, self.n) == (w_a, w_b, n)
    }

    /// Buffers for `w_a` rows of `Φ_A`, `w_b` entries of `Φ_b` and actions of length `n`.
    pub fn new(w_a: usize, w_b: usize, n: usize) -> Self {
        let d = w_a + w_b;
        let block = BLOCK as usize;
        Self {
            w_a,
            w_b,
            n,
            len: 0,
            h: vec![0.0; d * block],
            phi: vec![0.0; w_a * n * block],
            r: Mat::zeros(d, d),
            q: Mat::zeros(w_a, w_a),
        }
    }
}

/// Samples being added to a [`ConstraintStatistics`] through a [`BlockWorkspace`]
/// ([`ConstraintStatistics::block_push`]). Every full block is added as it fills; the last,
/// partial one when this guard is [`finish`](Self::finish)ed or dropped, so no sample is lost
/// (including on an early return after an error).
#[derive(Debug)]
pub struct BlockPush<'a> {
    stats: &'a mut ConstraintStatistics,
    ws: &'a mut BlockWorkspace,
}

impl BlockPush<'_> {
    /// Adds one sample, as [`ConstraintStatistics::push_sample`]: `Φ_A(t)` (`w_A x n`), `u(t)`
    /// (`n`) and `Φ_b(t)` (`w_b`).
    ///
    /// # Errors
    /// As [`ConstraintStatistics::push_sample`] (the column of a non-finite entry is the
    /// sample's index in the accumulator). A rejected sample changes nothing.
    pub fn push_sample(&mut self, phi_a: MatRef<'_, f64>, u: &[f64], phi_b: &[f64]) -> Result<()> {
        let ws = &mut *self.ws;
        let (w_a, n) = (ws.w_a, ws.n);
        let d = w_a + ws.w_b;
        ensure_shape("Φ_A", phi_a, w_a, n)?;
        self.stats.ensure_len("u", u.len(), n)?;
        self.stats.ensure_len("Φ_b", phi_b.len(), ws.w_b)?;
        let t = ws.len;
        let h = &mut ws.h[t * d..(t + 1) * d];
        let phi = &mut ws.phi[t * w_a * n..(t + 1) * w_a * n];
        // h = Φ_A u column by column (an axpy per column of Φ_A), Φ_A copied alongside.
        let (ha, hb) = h.split_at_mut(w_a);
        // Up to FIXED_ROWS rows, `h` accumulates in registers (same order of operations).
        if let Some(ok) = fixed_rows(w_a, phi_a, u, phi, ha) {
            for (dst, &p) in hb.iter_mut().zip(phi_b) {
                *dst = -p;
            }
            let ok = ok && bounded(hb);
            return self.keep_sample(ok, phi_a, u, phi_b);
        }
        ha.fill(0.0);
        for ((j, &uj), dst) in u.iter().enumerate().zip(phi.chunks_exact_mut(w_a.max(1))) {
            let col = phi_a.col(j);
            // One pass reading the source (reading `dst` right after a `memcpy` into it
            // stalls on store forwarding).
            match col.try_as_col_major() {
                Some(c) => {
                    for ((v, hi), &a) in dst.iter_mut().zip(ha.iter_mut()).zip(c.as_slice()) {
                        *v = a;
                        *hi += a * uj;
                    }
                }
                None => {
                    for (i, (v, hi)) in dst.iter_mut().zip(ha.iter_mut()).enumerate() {
                        let a = col[i];
                        *v = a;
                        *hi += a * uj;
                    }
                }
            }
        }
        for (dst, &p) in hb.iter_mut().zip(phi_b) {
            *dst = -p;
        }
        let ok = bounded(h) && bounded(phi);
        self.keep_sample(ok, phi_a, u, phi_b)
    }

    /// Keeps the sample just written at slot `len` when its entries are all `ok` (finite and
    /// below 1e100), else names the first bad one.
    fn keep_sample(
        &mut self,
        ok: bool,
        phi_a: MatRef<'_, f64>,
        u: &[f64],
        phi_b: &[f64],
    ) -> Result<()> {
        let ws = &mut *self.ws;
        let t = ws.len;
        if !ok {
            let col = (self.stats.samples + t as u64) as usize;
            ensure_finite_slice("u", u, col)?;
            ensure_finite_slice("Φ_b", phi_b, col)?;
            ensure_phi_a_finite(phi_a, col)?;
            return Err(LinalgError::Overflow {
                what: "sample entries (h or Φ_A beyond 1e100)",
            });
        }
        ws.len += 1;
        if ws.len as u64 == BLOCK {
            self.stats.add_block(ws);
        }
        Ok(())
    }

    /// Adds the buffered samples now (what dropping the guard does).
    pub fn finish(self) {}
}

/// Largest `w_A` with a fixed-size path in [`BlockPush::push_sample`].
const FIXED_ROWS: usize = 12;

/// [`fixed_rows_axpy`] at the run-time size `w_a`; `None` above [`FIXED_ROWS`] or when the
/// layout does not fit.
fn fixed_rows(
    w_a: usize,
    phi_a: MatRef<'_, f64>,
    u: &[f64],
    phi: &mut [f64],
    h_a: &mut [f64],
) -> Option<bool> {
    macro_rules! sized {
        ($($w:literal)*) => {
            match w_a {
                $($w => fixed_rows_axpy::<$w>(phi_a, u, phi, h_a),)*
                _ => None,
            }
        };
    }
    const _: () = assert!(FIXED_ROWS == 12);
    sized!(1 2 3 4 5 6 7 8 9 10 11 12)
}

/// `h_a = Φ_A u` and the copy of `Φ_A` into `phi` for `W` rows, with the `W` sums in registers
/// (the general loop adds into `h_a` in memory, one dependent load and store per column).
/// The same sums in the same order as the general loop. `None` when `Φ_A` is not `W` rows of
/// contiguous columns (`phi` may then be partly written; the general loop rewrites it);
/// otherwise whether every entry of `Φ_A` and `h_a` is [`bounded`].
#[inline(always)]
fn fixed_rows_axpy<const W: usize>(
    phi_a: MatRef<'_, f64>,
    u: &[f64],
    phi: &mut [f64],
    h_a: &mut [f64],
) -> Option<bool> {
    if phi_a.nrows() != W || phi_a.row_stride() != 1 || h_a.len() != W {
        return None;
    }
    let mut acc = [0.0; W];
    // Largest |entry| per row. NaN and infinity need no check of their own: they reach `acc`
    // (`NaN · 0` and `∞ · 0` are NaN).
    let mut amax = [0.0f64; W];
    for ((j, &uj), dst) in u.iter().enumerate().zip(phi.chunks_exact_mut(W)) {
        let (Some(src), Ok(dst)) = (
            phi_a.col(j).try_as_col_major().map(|c| c.as_slice()),
            <&mut [f64; W]>::try_from(dst),
        ) else {
            return None;
        };
        let Ok(src) = <&[f64; W]>::try_from(src) else {
            return None;
        };
        for i in 0..W {
            dst[i] = src[i];
            acc[i] += src[i] * uj;
            amax[i] = amax[i].max(src[i].abs());
        }
    }
    h_a.copy_from_slice(&acc);
    Some(bounded(&acc) && bounded(&amax))
}

impl Drop for BlockPush<'_> {
    fn drop(&mut self) {
        self.stats.add_block(self.ws);
    }
}

impl ConstraintStatistics {
    /// Starts adding samples a block at a time through `ws` (see [`BlockWorkspace`]); they are
    /// in the statistics once the returned guard is finished or dropped.
    ///
    /// # Errors
    /// [`LinalgError::DimensionMismatch`] when `ws` was made for other `w_A` or `w_b`.
    pub fn block_push<'a>(&'a mut self, ws: &'a mut BlockWorkspace) -> Result<BlockPush<'a>> {
        if ws.w_a != self.w_a || ws.w_b != self.w_b {
            return Err(LinalgError::DimensionMismatch {
                what: "BlockWorkspace (w_A x w_b) against the statistics",
                expected_rows: self.w_a,
                expected_cols: self.w_b,
                found_rows: ws.w_a,
                found_cols: ws.w_b,
            });
        }
        // Samples buffered by an earlier guard were added when it was dropped.
        ws.len = 0;
        Ok(BlockPush { stats: self, ws })
    }

    /// Adds the samples buffered in `ws` (their block sums by two matrix products, then one
    /// compensated addition, as every [`BLOCK`] samples of [`push_sample`](Self::push_sample))
    /// and empties it.
    fn add_block(&mut self, ws: &mut BlockWorkspace) {
        let len = ws.len;
        if len == 0 {
            return;
        }
        ws.len = 0;
        // A partial block of single samples first: each plain sum stays within `BLOCK`.
        if self.pending > 0 {
            self.r.flush();
            self.q_a.flush();
            self.pending = 0;
        }
        let (d, w_a, n) = (self.dim(), self.w_a, ws.n);
        let h = MatRef::from_column_major_slice(&ws.h[..d * len], d, len);
        matmul(
            ws.r.as_mut(),
            Accum::Replace,
            h,
            h.transpose(),
            1.0,
            Par::Seq,
        );
        self.r.add_upper(&ws.r);
        if n > 0 {
            let phi = MatRef::from_column_major_slice(&ws.phi[..w_a * n * len], w_a, n * len);
            matmul(
                ws.q.as_mut(),
                Accum::Replace,
                phi,
                phi.transpose(),
                1.0,
                Par::Seq,
            );
            self.q_a.add_upper(&ws.q);
        }
        crate::clear_upper_simd_state();
        self.r.flush();
        self.q_a.flush();
        self.samples += len as u64;
    }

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
            pending: 0,
            h: vec![0.0; d],
            gram: vec![0.0; w_a * (w_a + 1) / 2],
            phi_rows: Vec::new(),
            u_scratch: Vec::new(),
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
    /// sample index as column) for NaN or infinite input, [`LinalgError::Overflow`] for entries
    /// of `h` or `Φ_A` beyond 1e100 in magnitude. A rejected sample changes nothing.
    pub fn push_sample(&mut self, phi_a: MatRef<'_, f64>, u: &[f64], phi_b: &[f64]) -> Result<()> {
        let n = u.len();
        ensure_shape("Φ_A", phi_a, self.w_a, n)?;
        self.ensure_len("Φ_b", phi_b.len(), self.w_b)?;
        copy_rows(phi_a, &mut self.phi_rows);
        self.form_h(n, u, phi_b);
        if !(bounded(&self.h) && bounded(&self.phi_rows)) {
            let col = self.samples as usize;
            ensure_finite_slice("u", u, col)?;
            ensure_finite_slice("Φ_b", phi_b, col)?;
            ensure_phi_a_finite(phi_a, col)?;
            return Err(LinalgError::Overflow {
                what: "sample entries (h or Φ_A beyond 1e100)",
            });
        }
        self.r.add_outer(&self.h);
        self.q_a.add_gram(&self.phi_rows, n);
        self.count_one();
        Ok(())
    }

    /// Adds the `T` samples whose actions are the columns of `u` (`n x T`) and which share one
    /// state-independent `Φ_A` (`w_A x n`) and `Φ_b` (e.g. `Φ_A = I`, §6.1): `Φ_A Φ_Aᵀ` is formed
    /// once, each sample costs one `h = Φ_A u` and one outer product.
    ///
    /// # Errors
    /// As [`push_sample`](Self::push_sample); samples before the rejected one stay added, and
    /// the error's column is the index of the rejected sample in this accumulator.
    pub fn push_samples_fixed_phi(
        &mut self,
        phi_a: MatRef<'_, f64>,
        phi_b: &[f64],
        u: MatRef<'_, f64>,
    ) -> Result<()> {
        let n = u.nrows();
        ensure_shape("Φ_A", phi_a, self.w_a, n)?;
        self.ensure_len("Φ_b", phi_b.len(), self.w_b)?;
        copy_rows(phi_a, &mut self.phi_rows);
        if !(bounded(&self.phi_rows) && bounded(phi_b)) {
            let col = self.samples as usize;
            ensure_finite_slice("Φ_b", phi_b, col)?;
            ensure_phi_a_finite(phi_a, col)?;
            return Err(LinalgError::Overflow {
                what: "Φ_A or Φ_b entries beyond 1e100",
            });
        }
        // Packed Gram of the fixed Φ_A, once.
        let mut k = 0;
        if n > 0 {
            for j in 0..self.w_a {
                for i in 0..=j {
                    self.gram[k] = dot(
                        &self.phi_rows[i * n..(i + 1) * n],
                        &self.phi_rows[j * n..(j + 1) * n],
                    );
                    k += 1;
                }
            }
        } else {
            self.gram.fill(0.0);
        }
        let mut col_buf = std::mem::take(&mut self.u_scratch);
        col_buf.resize(n, 0.0);
        // Φ_A Φ_Aᵀ is the same for every sample: count the samples of the pending block and add
        // `count · gram` when the block is flushed.
        let mut since_flush = 0u64;
        let mut result = Ok(());
        // Φ_A = I (the §6.1 regressors): h = [u; -Φ_b] without the matrix-vector product.
        let identity = n == self.w_a
            && self
                .phi_rows
                .iter()
                .enumerate()
                .all(|(k, &v)| v == if k / n == k % n { 1.0 } else { 0.0 });
        if identity {
            for (dst, &p) in self.h[self.w_a..].iter_mut().zip(phi_b) {
                *dst = -p;
            }
        }
        for t in 0..u.ncols() {
            let col = u.col(t);
            let uc: &[f64] = match col.try_as_col_major() {
                Some(c) => c.as_slice(),
                None => {
                    for (i, b) in col_buf.iter_mut().enumerate() {
                        *b = col[i];
                    }
                    &col_buf
                }
            };
            if identity {
                self.h[..n].copy_from_slice(uc);
            } else {
                self.form_h(n, uc, phi_b);
            }
            if !bounded(&self.h) {
                let at = self.samples as usize;
                result =
                    Err(ensure_finite_slice("u", uc, at)
                        .err()
                        .unwrap_or(LinalgError::Overflow {
                            what: "sample entries (h beyond 1e100)",
                        }));
                break;
            }
            self.r.add_outer(&self.h);
            since_flush += 1;
            self.samples += 1;
            self.pending += 1;
            if self.pending == BLOCK {
                self.q_a.add_scaled(&self.gram, since_flush as f64);
                since_flush = 0;
                self.r.flush();
                self.q_a.flush();
                self.pending = 0;
            }
        }
        self.q_a.add_scaled(&self.gram, since_flush as f64);
        self.u_scratch = col_buf;
        result
    }

    /// `h = [Φ_A u; -Φ_b]` from the row-major `Φ_A` in `phi_rows`.
    #[inline]
    fn form_h(&mut self, n: usize, u: &[f64], phi_b: &[f64]) {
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
    }

    /// Counts one accepted sample, adding the pending block every [`BLOCK`] samples.
    #[inline]
    fn count_one(&mut self) {
        self.samples += 1;
        self.pending += 1;
        if self.pending == BLOCK {
            self.r.flush();
            self.q_a.flush();
            self.pending = 0;
        }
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
        let n = phi_a.ncols();
        copy_rows(phi_a, &mut self.phi_rows);
        if !(bounded(h) && bounded(&self.phi_rows)) {
            let col = self.samples as usize;
            ensure_finite_slice("h", h, col)?;
            ensure_phi_a_finite(phi_a, col)?;
            return Err(LinalgError::Overflow {
                what: "sample entries (h or Φ_A beyond 1e100)",
            });
        }
        self.r.add_outer(h);
        self.q_a.add_gram(&self.phi_rows, n);
        self.count_one();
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

    /// The sums as plain numbers ([`StatisticsParts`]), to store them and
    /// [restore](Self::from_parts) them exactly.
    pub fn to_parts(&self) -> StatisticsParts {
        let parts = |c: &CompensatedSym| [c.sum.clone(), c.comp.clone(), c.pending.clone()];
        StatisticsParts {
            w_a: self.w_a,
            w_b: self.w_b,
            samples: self.samples,
            pending: self.pending,
            r: parts(&self.r),
            q_a: parts(&self.q_a),
        }
    }

    /// Statistics from stored [`to_parts`](Self::to_parts), the same to the bit.
    ///
    /// # Errors
    /// [`LinalgError::DimensionMismatch`] for arrays that do not fit `w_A`, `w_b`,
    /// [`LinalgError::NonFinite`] for a NaN or infinite sum, [`LinalgError::InvalidOption`]
    /// for a pending count above the samples or the block size.
    pub fn from_parts(p: StatisticsParts) -> Result<Self> {
        let mut out = Self::new(p.w_a, p.w_b)?;
        if p.pending > p.samples || p.pending > BLOCK {
            return Err(LinalgError::InvalidOption {
                name: "pending samples of stored statistics",
                value: p.pending as f64,
                hint: "at most the samples and the 64-sample block",
            });
        }
        for (c, arrays) in [(&mut out.r, p.r), (&mut out.q_a, p.q_a)] {
            let len = c.sum.len();
            for a in &arrays {
                if a.len() != len {
                    return Err(LinalgError::DimensionMismatch {
                        what: "stored statistics (packed triangle)",
                        expected_rows: len,
                        expected_cols: 1,
                        found_rows: a.len(),
                        found_cols: 1,
                    });
                }
                if let Some(k) = a.iter().position(|v| !v.is_finite()) {
                    return Err(LinalgError::NonFinite {
                        what: "stored statistics",
                        row: k,
                        col: 0,
                        value: a[k],
                    });
                }
            }
            let [sum, comp, pending] = arrays;
            (c.sum, c.comp, c.pending) = (sum, comp, pending);
        }
        out.samples = p.samples;
        out.pending = p.pending;
        Ok(out)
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

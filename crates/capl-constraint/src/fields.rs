//! Gaussian receptive fields `ρ_m(x) = exp(-½ (x - c_m)ᵀ D_m⁻¹ (x - c_m))` with diagonal `D_m`
//! (eq 25), placed by k-means (Kanungo et al. 2002, as the paper does), shared by the locally
//! weighted constraint regressors here and the locally weighted policies of `capl-policy`.

use capl_linalg::faer::MatRef;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::error::{ConstraintError, Result};

/// Options of [`ReceptiveFields::from_kmeans`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KMeansOptions {
    /// Seed of the k-means++ seeding (PCG-64 MCG): the same seed and data give the same fields
    /// on every platform.
    pub seed: u64,
    /// Maximum Lloyd iterations (stops earlier when no assignment changes). Default 100.
    pub iterations: usize,
    /// `D_m = variance_scale · (per-coordinate variance of the points assigned to field m)`.
    /// 1 (the default) makes neighbouring fields overlap at about one cluster radius.
    pub variance_scale: f64,
    /// Floor on each `D_m` entry as a fraction of the whole data's variance of that
    /// coordinate (default 1e-3): keeps singleton and flat clusters from having zero width.
    pub min_variance_fraction: f64,
}

impl Default for KMeansOptions {
    fn default() -> Self {
        Self {
            seed: 0,
            iterations: 100,
            variance_scale: 1.0,
            min_variance_fraction: 1e-3,
        }
    }
}

/// `M` Gaussian receptive fields over states of dimension `dim`, with diagonal variances.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceptiveFields {
    dim: usize,
    /// `M x dim`, row-major.
    centres: Vec<f64>,
    /// `M x dim`, row-major: the diagonal of `D_m`.
    variances: Vec<f64>,
    /// Lloyd iterations run by [`from_kmeans`](Self::from_kmeans) (0 when built directly).
    iterations_run: usize,
    /// The tensor-product structure of the fields, when they have one (derived from the
    /// centres and variances).
    grid: Option<Grid>,
    /// `-1 / (2 D_m)` entry by entry (derived from `variances`): exponents without divisions.
    gains: Vec<f64>,
}

/// Most distinct per-coordinate factors of the separable evaluation (a stack buffer; a power
/// of two).
const MAX_FACTORS: usize = 64;

/// States per group of [`Grid::normalised_weights_batch`].
const BATCH: usize = 8;

/// Most coordinates of the batched evaluation.
const BATCH_DIM: usize = 4;

/// Most per-coordinate factors of the batched evaluation (a power of two).
const BATCH_FACTORS: usize = 32;

/// Most centres per coordinate evaluated by the Gaussian recurrence (its rounding grows with
/// the number of steps).
const MAX_RECURRENCE: usize = 16;

/// Fields on a tensor-product grid (the comparison protocol's 4 x 4 fields, any regular
/// grid): every field's `(c_m, D_m)` coordinate `i` is one of few distinct pairs `(c, d)`, so
/// `exp(-½ Σ_i (x_i - c_i)² / d_i) = Π_i exp(-½ (x_i - c_i)² / d_i)` needs one `exp` per
/// distinct pair instead of one per field (8 instead of 16 for 4 x 4).
#[derive(Debug, Clone, PartialEq)]
struct Grid {
    /// Distinct `(c, -1 / (2 d))` pairs, coordinate by coordinate.
    factors: Vec<(f64, f64)>,
    /// `dim + 1` offsets of each coordinate's pairs in `factors`.
    offsets: Vec<usize>,
    /// `M x dim`, row-major: each field's pair per coordinate (an index into `factors`).
    index: Vec<u16>,
    /// Per coordinate, `(Δ, 1 / Δ, q = exp(2 g Δ²))` when its pairs (sorted by centre) are evenly
    /// spaced by exactly `Δ` with one gain `g` and at most [`MAX_RECURRENCE`] of them: the
    /// factors then follow from one `exp` by the Gaussian recurrence (see
    /// [`Grid::uniform_factors`]).
    uniform: Vec<Option<(f64, f64, f64)>>,
    /// For a full 2-D grid stored as an outer product — field `k = a · K_inner + b` pairs
    /// factor `a` of coordinate `outer` with factor `b` of the other — `Some(outer)`: the
    /// weights are then rows `e_outer[a] · e_inner`, without per-field index loads.
    outer: Option<usize>,
    /// Whether the fields are the *full* product of the per-coordinate pairs (each
    /// combination exactly once): then `Σ_m ρ_m = Π_i Σ_j ρ_ij`, and normalising each
    /// coordinate's factors by their sum normalises every product at once.
    full: bool,
}

impl Grid {
    /// The structure of `centres` and `variances` (`M x dim`, row-major), when it saves
    /// `exp` evaluations and fits the stack buffer.
    fn detect(dim: usize, centres: &[f64], variances: &[f64]) -> Option<Self> {
        let m = centres.len() / dim.max(1);
        let mut factors: Vec<(f64, f64)> = Vec::new();
        let mut offsets = vec![0];
        let mut index = vec![0u16; m * dim];
        for i in 0..dim {
            let start = factors.len();
            for k in 0..m {
                let pair = (centres[k * dim + i], variances[k * dim + i]);
                let found = factors[start..]
                    .iter()
                    .position(|&(c, d)| c == pair.0 && d == pair.1);
                let j = match found {
                    Some(j) => start + j,
                    None => {
                        if factors.len() >= MAX_FACTORS.min(m) {
                            return None;
                        }
                        factors.push(pair);
                        factors.len() - 1
                    }
                };
                index[k * dim + i] = j as u16;
            }
            offsets.push(factors.len());
        }
        if factors.len() >= m {
            return None;
        }
        for f in &mut factors {
            f.1 = -0.5 / f.1;
        }
        // Each coordinate's pairs in ascending centre order, then its uniformity.
        let mut uniform = Vec::with_capacity(dim);
        for i in 0..dim {
            let (lo, hi) = (offsets[i], offsets[i + 1]);
            let mut order: Vec<usize> = (lo..hi).collect();
            order.sort_by(|&a, &b| factors[a].0.total_cmp(&factors[b].0));
            let mut rank = vec![0u16; hi - lo];
            for (r, &j) in order.iter().enumerate() {
                rank[j - lo] = (lo + r) as u16;
            }
            let sorted: Vec<(f64, f64)> = order.iter().map(|&j| factors[j]).collect();
            factors[lo..hi].copy_from_slice(&sorted);
            for k in 0..m {
                let v = &mut index[k * dim + i];
                *v = rank[usize::from(*v) - lo];
            }
            uniform.push(Self::spacing(&sorted));
        }
        let combinations: usize = offsets.windows(2).map(|o| o[1] - o[0]).product();
        let mut tuples: Vec<&[u16]> = index.chunks_exact(dim.max(1)).collect();
        tuples.sort_unstable();
        tuples.dedup();
        let full = combinations == m && tuples.len() == m;
        let outer = if full && dim == 2 {
            (0..2).find(|&o| {
                let i = 1 - o;
                let inner = offsets[i + 1] - offsets[i];
                (0..m).all(|k| {
                    usize::from(index[k * 2 + o]) == offsets[o] + k / inner
                        && usize::from(index[k * 2 + i]) == offsets[i] + k % inner
                })
            })
        } else {
            None
        };
        Some(Self {
            outer,
            factors,
            offsets,
            index,
            uniform,
            full,
        })
    }

    /// `(Δ, 1 / Δ, exp(2 g Δ²))` when `pairs` (`(c, g)`, ascending `c`) are evenly spaced by exactly
    /// `Δ` (bit for bit) with one gain `g`; `None` for a single pair or more than
    /// [`MAX_RECURRENCE`].
    fn spacing(pairs: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
        if pairs.len() < 2 || pairs.len() > MAX_RECURRENCE {
            return None;
        }
        let (delta, g) = (pairs[1].0 - pairs[0].0, pairs[0].1);
        let even = pairs
            .windows(2)
            .all(|w| w[1].0 - w[0].0 == delta && w[1].1 == g);
        let q = (2.0 * g * delta * delta).exp();
        // `q` bounds the ratios from below in the interior (see `uniform_factors`); fields
        // so narrow that it underflows go the direct way.
        (even && delta > 0.0 && q >= 1e-200).then_some((delta, 1.0 / delta, q))
    }

    /// Factors `exp(g (x - c_j)² - max_j g (x - c_j)²)` of one evenly spaced coordinate
    /// (`pairs` ascending, spacing `Δ`, `q = exp(2 g Δ²)`) by the Gaussian recurrence: the
    /// nearest centre `j*` has the largest exponent (factor 1); consecutive ratios are
    /// `e_{j+1} / e_j = exp(g Δ (2 c_j + Δ - 2x))`, each `q` times the previous one, and
    /// likewise downwards. One `exp` instead of one per centre; every factor and ratio is at
    /// most 1 (no overflow), and the rounding grows with the distance from `j*`, a few ulps
    /// for [`MAX_RECURRENCE`] centres.
    #[inline]
    fn uniform_factors(pairs: &[(f64, f64)], u: (f64, f64, f64), x: f64, e: &mut [f64]) {
        let (star, arg) = Self::uniform_setup(pairs, u, x);
        Self::uniform_fill(pairs, u, x, star, arg.exp(), e);
    }

    /// First half of [`uniform_factors`](Self::uniform_factors): the nearest centre `j*` and
    /// the one exponent to evaluate (the upward first ratio's, or the downward one's at the
    /// top end of the grid).
    #[inline]
    fn uniform_setup(
        pairs: &[(f64, f64)],
        (delta, inv_delta, _): (f64, f64, f64),
        x: f64,
    ) -> (usize, f64) {
        let (c0, g) = pairs[0];
        let last = pairs.len() - 1;
        // Nearest centre (ties either way: both have the largest exponent). `as` saturates
        // and truncates, which is `round` for `t + ½ ≥ 0`, without a libm call.
        let t = (x - c0) * inv_delta + 0.5;
        let star = if t.is_nan() || t <= 0.0 {
            0
        } else {
            (t as usize).min(last)
        };
        let cs = pairs[star].0;
        // The first ratios up and down multiply to `q` (their exponents sum to 2 g Δ²): one
        // `exp` gives both. In the interior `|x - c_j*| ≤ Δ/2`, so the upward ratio lies in
        // `[q, 1]` and the division neither overflows nor loses accuracy; at an end of the
        // grid only one direction is needed.
        let arg = if star == last {
            g * delta * (2.0 * (x - cs) + delta)
        } else {
            g * delta * (2.0 * (cs - x) + delta)
        };
        (star, arg)
    }

    /// Second half of [`uniform_factors`](Self::uniform_factors): the factors from `j*` and
    /// `ex = exp(arg)`.
    #[inline]
    fn uniform_fill(
        pairs: &[(f64, f64)],
        (_, _, q): (f64, f64, f64),
        x: f64,
        star: usize,
        ex: f64,
        e: &mut [f64],
    ) {
        let last = pairs.len() - 1;
        let (up, down) = if star == last {
            (0.0, ex)
        } else if star == 0 {
            (ex, 0.0)
        } else {
            (ex, q / ex)
        };
        e[star] = 1.0;
        let mut ratio = up;
        let mut v = 1.0;
        for f in &mut e[star + 1..=last] {
            v *= ratio;
            ratio *= q;
            *f = v;
        }
        let mut ratio = down;
        let mut v = 1.0;
        for f in e[..star].iter_mut().rev() {
            v *= ratio;
            ratio *= q;
            *f = v;
        }
        if x.is_nan() {
            e[star] = f64::NAN;
        }
    }

    /// Whether [`normalised_weights_batch`](Self::normalised_weights_batch) applies: a full
    /// grid, every coordinate evenly spaced, few enough factors for its stack buffers.
    fn batchable(&self) -> bool {
        self.full
            && self.uniform.len() <= BATCH_DIM
            && self.uniform.iter().all(Option::is_some)
            && self.factors.len() <= BATCH_FACTORS
    }

    /// [`normalised_weights`](Self::normalised_weights) of up to [`BATCH`] states at once
    /// (`out`: `M` weights per state, consecutive), stage by stage over the states: the `exp`
    /// calls and divisions of different states are independent, so they overlap instead of
    /// waiting on each other. Same operations per state, so the same values bit for bit.
    /// Only when [`batchable`](Self::batchable).
    fn normalised_weights_batch(&self, dim: usize, xs: &[&[f64]], out: &mut [f64]) {
        let lanes = xs.len();
        let m = out.len() / lanes.max(1);
        let mut star = [[0usize; BATCH_DIM]; BATCH];
        let mut ex = [[0.0f64; BATCH_DIM]; BATCH];
        for (l, x) in xs.iter().enumerate() {
            for i in 0..dim {
                let (lo, hi) = (self.offsets[i], self.offsets[i + 1]);
                if let Some(u) = self.uniform[i] {
                    (star[l][i], ex[l][i]) = Self::uniform_setup(&self.factors[lo..hi], u, x[i]);
                }
            }
        }
        for row in ex.iter_mut().take(lanes) {
            for v in row.iter_mut().take(dim) {
                *v = v.exp();
            }
        }
        let mut e = [[0.0f64; BATCH_FACTORS]; BATCH];
        let mut inv = [1.0f64; BATCH];
        for (l, x) in xs.iter().enumerate() {
            for i in 0..dim {
                let (lo, hi) = (self.offsets[i], self.offsets[i + 1]);
                if let Some(u) = self.uniform[i] {
                    let f = &mut e[l][lo..hi];
                    Self::uniform_fill(&self.factors[lo..hi], u, x[i], star[l][i], ex[l][i], f);
                    inv[l] *= f.iter().sum::<f64>();
                }
            }
        }
        for v in inv.iter_mut().take(lanes) {
            *v = 1.0 / *v;
        }
        let first = self.offsets[0]..self.offsets[1];
        for (el, &il) in e.iter_mut().zip(&inv).take(lanes) {
            for v in &mut el[first.clone()] {
                *v *= il;
            }
        }
        for (el, o) in e.iter().zip(out.chunks_exact_mut(m)) {
            self.products(dim, el, o);
        }
    }

    /// [`normalised_weights_batch`](Self::normalised_weights_batch) on a 2-D grid stored as
    /// an outer product (`outer` is `Some`), for all of `xs`: the same operations in the same
    /// order (so the same bits) without the general path's per-coordinate bookkeeping. Each
    /// group of [`BATCH`] states computes its four setups and exponentials first (independent,
    /// so they overlap), then each state's factors, their normalisation and the weight rows
    /// `e_outer[a] · e_inner` straight into `out`.
    fn normalised_weights_2d(&self, xs: &[&[f64]], out: &mut [f64]) {
        let (Some(outer), Some(u0), Some(u1)) = (self.outer, self.uniform[0], self.uniform[1])
        else {
            return;
        };
        let p0 = &self.factors[self.offsets[0]..self.offsets[1]];
        let p1 = &self.factors[self.offsets[1]..self.offsets[2]];
        let (k0, k1) = (p0.len(), p1.len());
        let m = k0 * k1;
        let (mut e0, mut e1) = ([0.0f64; MAX_RECURRENCE], [0.0f64; MAX_RECURRENCE]);
        for (group, o) in xs.chunks(BATCH).zip(out.chunks_mut(BATCH * m)) {
            let mut setup = [(0usize, 0.0f64, 0usize, 0.0f64); BATCH];
            for (st, x) in setup.iter_mut().zip(group) {
                let (s0, a0) = Self::uniform_setup(p0, u0, x[0]);
                let (s1, a1) = Self::uniform_setup(p1, u1, x[1]);
                *st = (s0, a0, s1, a1);
            }
            for st in setup.iter_mut().take(group.len()) {
                st.1 = st.1.exp();
                st.3 = st.3.exp();
            }
            for ((&(s0, x0, s1, x1), x), w) in setup.iter().zip(group).zip(o.chunks_exact_mut(m)) {
                let (f0, f1) = (&mut e0[..k0], &mut e1[..k1]);
                Self::uniform_fill(p0, u0, x[0], s0, x0, f0);
                Self::uniform_fill(p1, u1, x[1], s1, x1, f1);
                let mut norm = 1.0;
                norm *= f0.iter().sum::<f64>();
                norm *= f1.iter().sum::<f64>();
                let inv = 1.0 / norm;
                for v in f0.iter_mut() {
                    *v *= inv;
                }
                let (eo, ei) = if outer == 0 {
                    (&*f0, &*f1)
                } else {
                    (&*f1, &*f0)
                };
                for (row, &a) in w.chunks_exact_mut(ei.len()).zip(eo) {
                    for (v, &b) in row.iter_mut().zip(ei) {
                        *v = a * b;
                    }
                }
            }
        }
    }

    /// The weights of a full grid from its (normalised) per-coordinate factors `e`: each
    /// field's product of its coordinates' factors, as outer-product rows on 2-D grids stored
    /// that way, else through the field index (the common dimensions unrolled). `N` is a power
    /// of two above every factor index (`detect`, `batchable`), so `& (N - 1)` drops the
    /// bounds checks of the innermost loops without changing an index. Every path multiplies
    /// the same factors in the same order (multiplication commutes), so the same bits.
    #[inline]
    fn products<const N: usize>(&self, dim: usize, e: &[f64; N], out: &mut [f64]) {
        let mask = N - 1;
        if let Some(outer) = self.outer {
            let inner = 1 - outer;
            let eo = &e[self.offsets[outer]..self.offsets[outer + 1]];
            let ei = &e[self.offsets[inner]..self.offsets[inner + 1]];
            for (row, &a) in out.chunks_exact_mut(ei.len()).zip(eo) {
                for (w, &b) in row.iter_mut().zip(ei) {
                    *w = a * b;
                }
            }
            return;
        }
        let index = &self.index[..out.len() * dim];
        match dim {
            2 => {
                for (k, o) in out.iter_mut().enumerate() {
                    let (a, b) = (index[2 * k], index[2 * k + 1]);
                    *o = e[usize::from(a) & mask] * e[usize::from(b) & mask];
                }
            }
            3 => {
                for (k, o) in out.iter_mut().enumerate() {
                    let (a, b, c) = (index[3 * k], index[3 * k + 1], index[3 * k + 2]);
                    *o = e[usize::from(a) & mask]
                        * e[usize::from(b) & mask]
                        * e[usize::from(c) & mask];
                }
            }
            _ => {
                for (o, idx) in out.iter_mut().zip(index.chunks_exact(dim)) {
                    *o = idx.iter().map(|&j| e[usize::from(j) & mask]).product();
                }
            }
        }
    }

    /// The normalised weights through the per-coordinate factors; `false` (and `out`
    /// unspecified) when every product underflows, which the direct evaluation then handles.
    fn normalised_weights(&self, dim: usize, x: &[f64], out: &mut [f64]) -> bool {
        let mut e = [0.0f64; MAX_FACTORS];
        // On a full grid `Σ_m ρ_m = Π_i Σ_j e_ij`: one division, folded into the first
        // coordinate's factors. Each coordinate's largest factor is 1, so every sum is at
        // least 1 (no underflow) and at most its factor count (no overflow).
        let mut norm = 1.0;
        for i in 0..dim {
            let (lo, hi) = (self.offsets[i], self.offsets[i + 1]);
            if let Some(u) = self.uniform[i] {
                Self::uniform_factors(&self.factors[lo..hi], u, x[i], &mut e[lo..hi]);
                norm *= e[lo..hi].iter().sum::<f64>();
                continue;
            }
            let mut max_e = f64::NEG_INFINITY;
            for (v, &(c, g)) in e[lo..hi].iter_mut().zip(&self.factors[lo..hi]) {
                let r = x[i] - c;
                *v = g * r * r;
                // (not `f64::max`: its NaN handling costs a dependency chain; the
                // exponents are finite for finite states, which callers check.)
                if *v > max_e {
                    max_e = *v;
                }
            }
            // Relative to the largest exponent per coordinate: on a full grid the product
            // of the largest factors is the largest weight, exactly as the direct form.
            let mut sum = 0.0;
            for v in &mut e[lo..hi] {
                *v = (*v - max_e).exp();
                sum += *v;
            }
            norm *= sum;
        }
        if self.full {
            let inv = 1.0 / norm;
            for v in &mut e[self.offsets[0]..self.offsets[1]] {
                *v *= inv;
            }
            self.products(dim, &e, out);
            return true;
        }
        let mut sum = 0.0;
        for (o, idx) in out.iter_mut().zip(self.index.chunks_exact(dim)) {
            let v: f64 = idx.iter().map(|&j| e[usize::from(j)]).product();
            *o = v;
            sum += v;
        }
        // `sum ≤ M · max_m ρ_m`: the largest weight is at least 1e-200 (far from subnormal).
        if sum < 1e-200 * out.len() as f64 {
            return false;
        }
        let inv = 1.0 / sum;
        for o in out.iter_mut() {
            *o *= inv;
        }
        true
    }
}

impl ReceptiveFields {
    /// Fields with the given centres `c_m` and variance diagonals `D_m` (one `Vec` per field).
    ///
    /// # Errors
    /// [`ConstraintError::Empty`] without fields, [`ConstraintError::DimensionMismatch`] for
    /// ragged input, [`ConstraintError::InvalidOption`] for a non-finite centre or a variance
    /// that is not finite and positive.
    pub fn new(centres: &[Vec<f64>], variances: &[Vec<f64>]) -> Result<Self> {
        let Some(first) = centres.first() else {
            return Err(ConstraintError::Empty {
                what: "receptive field centres",
            });
        };
        let dim = first.len();
        if dim == 0 {
            return Err(ConstraintError::InvalidOption {
                name: "receptive field dimension",
                value: 0.0,
                hint: "centres need at least one coordinate",
            });
        }
        if variances.len() != centres.len() {
            return Err(ConstraintError::DimensionMismatch {
                what: "variance vectors against centres",
                expected: centres.len(),
                found: variances.len(),
            });
        }
        for v in centres.iter().chain(variances) {
            if v.len() != dim {
                return Err(ConstraintError::DimensionMismatch {
                    what: "receptive field dimension",
                    expected: dim,
                    found: v.len(),
                });
            }
        }
        if let Some(&c) = centres.iter().flatten().find(|c| !c.is_finite()) {
            return Err(ConstraintError::InvalidOption {
                name: "receptive field centre",
                value: c,
                hint: "centres must be finite",
            });
        }
        if let Some(&d) = variances
            .iter()
            .flatten()
            .find(|d| !(d.is_finite() && **d > 0.0))
        {
            return Err(ConstraintError::InvalidOption {
                name: "receptive field variance",
                value: d,
                hint: "variances must be finite and positive",
            });
        }
        let (centres, variances) = (centres.concat(), variances.concat());
        Ok(Self {
            grid: Grid::detect(dim, &centres, &variances),
            gains: variances.iter().map(|d| -0.5 / d).collect(),
            dim,
            centres,
            variances,
            iterations_run: 0,
        })
    }

    /// `m` fields placed by k-means on the columns of `points` (`dim x T`): k-means++ seeding
    /// (Arthur and Vassilvitskii 2007) from `opts.seed`, then Lloyd iterations; each field's
    /// variance is its cluster's per-coordinate spread times `opts.variance_scale`, floored at
    /// `opts.min_variance_fraction` times the data's variance (see [`KMeansOptions`]).
    ///
    /// # Errors
    /// [`ConstraintError::TooFewSamples`] with fewer points than fields,
    /// [`ConstraintError::InvalidOption`] for `m = 0` or bad options,
    /// [`ConstraintError::NonFinite`] for a NaN or infinite point.
    pub fn from_kmeans(points: MatRef<'_, f64>, m: usize, opts: KMeansOptions) -> Result<Self> {
        let (dim, t) = (points.nrows(), points.ncols());
        if m == 0 {
            return Err(ConstraintError::InvalidOption {
                name: "number of receptive fields",
                value: 0.0,
                hint: "use at least one field",
            });
        }
        for (name, v) in [
            ("variance_scale", opts.variance_scale),
            ("min_variance_fraction", opts.min_variance_fraction),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConstraintError::InvalidOption {
                    name,
                    value: v,
                    hint: "must be finite and positive",
                });
            }
        }
        if t < m {
            return Err(ConstraintError::TooFewSamples {
                what: "k-means receptive fields",
                samples: t,
                minimum: m,
            });
        }
        // Contiguous copy, checking finiteness.
        let mut data = vec![0.0; dim * t];
        for j in 0..t {
            for i in 0..dim {
                let value = points[(i, j)];
                if !value.is_finite() {
                    return Err(ConstraintError::NonFinite {
                        what: "x",
                        row: i,
                        sample: j,
                        value,
                    });
                }
                data[j * dim + i] = value;
            }
        }
        let point = |j: usize| &data[j * dim..(j + 1) * dim];

        // k-means++ seeding.
        let mut rng = Pcg64Mcg::seed_from_u64(opts.seed);
        let mut centres = Vec::with_capacity(m * dim);
        let first = rng.random_range(0..t);
        centres.extend_from_slice(point(first));
        let mut d2: Vec<f64> = (0..t).map(|j| sq_dist(point(j), &centres[..dim])).collect();
        for _ in 1..m {
            let total: f64 = d2.iter().sum();
            let pick = if total > 0.0 {
                let target = rng.random::<f64>() * total;
                let mut acc = 0.0;
                let mut pick = t - 1;
                for (j, &d) in d2.iter().enumerate() {
                    acc += d;
                    if acc > target {
                        pick = j;
                        break;
                    }
                }
                pick
            } else {
                // All points coincide with chosen centres: duplicates are unavoidable.
                rng.random_range(0..t)
            };
            let k0 = centres.len();
            centres.extend_from_slice(point(pick));
            for j in 0..t {
                d2[j] = d2[j].min(sq_dist(point(j), &centres[k0..k0 + dim]));
            }
        }

        // Lloyd iterations.
        let mut assign = vec![usize::MAX; t];
        let mut sums = vec![0.0; m * dim];
        let mut counts = vec![0usize; m];
        let mut iterations_run = 0;
        for _ in 0..opts.iterations.max(1) {
            iterations_run += 1;
            let mut changed = false;
            for j in 0..t {
                let k = nearest(point(j), &centres, dim);
                if assign[j] != k {
                    assign[j] = k;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
            sums.fill(0.0);
            counts.fill(0);
            for j in 0..t {
                let k = assign[j];
                counts[k] += 1;
                for (s, &p) in sums[k * dim..(k + 1) * dim].iter_mut().zip(point(j)) {
                    *s += p;
                }
            }
            for k in 0..m {
                // An empty cluster keeps its centre.
                if counts[k] > 0 {
                    for i in 0..dim {
                        centres[k * dim + i] = sums[k * dim + i] / counts[k] as f64;
                    }
                }
            }
        }

        // Variances: cluster spread, floored by a fraction of the data's spread.
        let mut mean = vec![0.0; dim];
        for j in 0..t {
            for (mu, &p) in mean.iter_mut().zip(point(j)) {
                *mu += p / t as f64;
            }
        }
        let mut global = vec![0.0; dim];
        for j in 0..t {
            for i in 0..dim {
                global[i] += (point(j)[i] - mean[i]).powi(2) / t as f64;
            }
        }
        let floor: Vec<f64> = global
            .iter()
            .map(|g| (g * opts.min_variance_fraction).max(f64::MIN_POSITIVE.sqrt()))
            .collect();
        let mut variances = vec![0.0; m * dim];
        let mut counts = vec![0usize; m];
        for j in 0..t {
            let k = assign[j];
            counts[k] += 1;
            for i in 0..dim {
                variances[k * dim + i] += (point(j)[i] - centres[k * dim + i]).powi(2);
            }
        }
        for k in 0..m {
            for i in 0..dim {
                let v = if counts[k] > 0 {
                    variances[k * dim + i] / counts[k] as f64 * opts.variance_scale
                } else {
                    0.0
                };
                variances[k * dim + i] = v.max(floor[i]);
            }
        }
        Ok(Self {
            grid: Grid::detect(dim, &centres, &variances),
            gains: variances.iter().map(|d| -0.5 / d).collect(),
            dim,
            centres,
            variances,
            iterations_run,
        })
    }

    /// Number of fields `M`.
    pub fn len(&self) -> usize {
        self.centres.len() / self.dim.max(1)
    }

    /// `true` when there are no fields (never, for a constructed value).
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Centre `c_m`.
    ///
    /// # Panics
    /// When `m >= len()`.
    pub fn centre(&self, m: usize) -> &[f64] {
        &self.centres[m * self.dim..(m + 1) * self.dim]
    }

    /// Diagonal of the variance `D_m`.
    ///
    /// # Panics
    /// When `m >= len()`.
    pub fn variance(&self, m: usize) -> &[f64] {
        &self.variances[m * self.dim..(m + 1) * self.dim]
    }

    /// Lloyd iterations run by [`from_kmeans`](Self::from_kmeans).
    pub fn iterations_run(&self) -> usize {
        self.iterations_run
    }

    /// `-½ (x - c_m)ᵀ D_m⁻¹ (x - c_m)`, the exponent of `ρ_m(x)`.
    #[inline]
    fn exponent(&self, m: usize, x: &[f64]) -> f64 {
        let c = &self.centres[m * self.dim..(m + 1) * self.dim];
        let g = &self.gains[m * self.dim..(m + 1) * self.dim];
        let mut e = 0.0;
        for ((xi, ci), gi) in x.iter().zip(c).zip(g) {
            let r = xi - ci;
            e += gi * r * r;
        }
        e
    }

    /// The unnormalised weight `ρ_m(x) = exp(-½ (x - c_m)ᵀ D_m⁻¹ (x - c_m))` of field `m`
    /// (eq 25), as the local fits of locally weighted models use it.
    ///
    /// # Panics
    /// When `m >= len()` or `x.len() != dim()`.
    pub fn weight(&self, m: usize, x: &[f64]) -> f64 {
        capl_linalg::clear_upper_simd_state();
        assert_eq!(x.len(), self.dim, "state length against receptive fields");
        self.exponent(m, x).exp()
    }

    /// [`normalised_weights`](Self::normalised_weights) of several states: `out` holds `M`
    /// weights per state, state after state (`out.len() = M · xs.len()`). The same values;
    /// on an evenly spaced full grid (the comparison protocol's fields) the states are
    /// evaluated in groups whose `exp` calls overlap, about twice as fast per state (2-D grids
    /// by a straight-line path of their own). Does not allocate.
    ///
    /// # Panics
    /// When a state's length is not `dim()` or `out.len() != len() · xs.len()`.
    pub fn normalised_weights_many(&self, xs: &[&[f64]], out: &mut [f64]) {
        capl_linalg::clear_upper_simd_state();
        let m = self.len();
        assert_eq!(
            out.len(),
            m * xs.len(),
            "weight buffer against receptive fields and states"
        );
        assert!(
            xs.iter().all(|x| x.len() == self.dim),
            "state length against receptive fields"
        );
        match &self.grid {
            Some(grid) if grid.batchable() && self.dim == 2 && grid.outer.is_some() => {
                grid.normalised_weights_2d(xs, out);
            }
            Some(grid) if grid.batchable() => {
                for (group, o) in xs.chunks(BATCH).zip(out.chunks_mut(BATCH * m)) {
                    grid.normalised_weights_batch(self.dim, group, o);
                }
            }
            _ => {
                for (x, o) in xs.iter().zip(out.chunks_exact_mut(m)) {
                    self.normalised_weights(x, o);
                }
            }
        }
    }

    /// Writes the normalised weights `ρ_m(x) / Σ_k ρ_k(x)` of eq 25 into `out` (length `M`).
    ///
    /// Computed from the exponents relative to the largest one, so a state far from every
    /// centre still gets weights summing to one (the nearest field, in the Mahalanobis sense,
    /// dominates) instead of `0/0`. Fields on a tensor-product grid (a regular grid of centres
    /// with shared per-coordinate variances) are evaluated as products of per-coordinate
    /// factors, one `exp` per distinct coordinate pair rather than per field; the result is
    /// the same to rounding. Does not allocate.
    ///
    /// # Panics
    /// When `x.len() != dim()` or `out.len() != len()`.
    pub fn normalised_weights(&self, x: &[f64], out: &mut [f64]) {
        capl_linalg::clear_upper_simd_state();
        assert_eq!(x.len(), self.dim, "state length against receptive fields");
        assert_eq!(
            out.len(),
            self.len(),
            "weight buffer against receptive fields"
        );
        if let Some(grid) = &self.grid {
            if grid.normalised_weights(self.dim, x, out) {
                return;
            }
        }
        let mut max_e = f64::NEG_INFINITY;
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.exponent(k, x);
            max_e = max_e.max(*o);
        }
        let mut sum = 0.0;
        for o in out.iter_mut() {
            *o = (*o - max_e).exp();
            sum += *o;
        }
        let inv = 1.0 / sum;
        for o in out.iter_mut() {
            *o *= inv;
        }
    }
}

#[inline]
fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[inline]
fn nearest(p: &[f64], centres: &[f64], dim: usize) -> usize {
    let mut best = (0, f64::INFINITY);
    for (k, c) in centres.chunks_exact(dim.max(1)).enumerate() {
        let d = sq_dist(p, c);
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// The direct form: exponents relative to the largest, normalised.
    fn reference(f: &ReceptiveFields, x: &[f64]) -> Vec<f64> {
        let e: Vec<f64> = (0..f.len()).map(|m| f.exponent(m, x)).collect();
        let top = e.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = e.iter().map(|v| (v - top).exp()).collect();
        let sum: f64 = w.iter().sum();
        w.iter().map(|v| v / sum).collect()
    }

    /// `normalised_weights(x)` sums to one and matches [`reference`] to the rounding of the
    /// exponents (relative to `|E|`, which `exp` passes on).
    fn matches_the_direct_form(f: &ReceptiveFields, x: &[f64]) -> Result<(), TestCaseError> {
        let mut out = vec![0.0; f.len()];
        f.normalised_weights(x, &mut out);
        let want = reference(f, x);
        let sum: f64 = out.iter().sum();
        prop_assert!((sum - 1.0).abs() < 1e-12);
        let scale = 1.0
            + (0..f.len())
                .map(|m| f.exponent(m, x).abs())
                .fold(0.0, f64::max);
        for (a, b) in out.iter().zip(&want) {
            prop_assert!((a - b).abs() < 1e-14 * scale * b.max(1e-3), "{a} vs {b}");
        }
        Ok(())
    }

    /// A `sizes[0] x sizes[1] x …` grid; `drop` removes every `drop`-th field (a partial grid).
    fn grid(sizes: &[usize], spacing: f64, var: &[f64], drop: usize) -> ReceptiveFields {
        let total: usize = sizes.iter().product();
        let (mut c, mut v) = (Vec::new(), Vec::new());
        for k in 0..total {
            if drop > 1 && k % drop == 0 && k > 0 {
                continue;
            }
            let mut rest = k;
            let mut ck = Vec::new();
            let mut vk = Vec::new();
            for (i, &n) in sizes.iter().enumerate() {
                let j = rest % n;
                rest /= n;
                ck.push((j as f64 - (n as f64 - 1.0) / 2.0) * spacing);
                vk.push(var[(i + j) % var.len()]);
            }
            c.push(ck);
            v.push(vk);
        }
        ReceptiveFields::new(&c, &v).unwrap()
    }

    proptest! {
        #[test]
        fn grid_weights_equal_the_direct_form(
            sizes in prop::collection::vec(2usize..5, 1..4),
            spacing in 0.1f64..2.0,
            var in prop::collection::vec(0.01f64..2.0, 1..3),
            drop in 0usize..4,
            x in prop::collection::vec(-3.0f64..3.0, 3),
            far in prop::sample::select(vec![1.0, 50.0, 1e4]),
        ) {
            let f = grid(&sizes, spacing, &var, drop);
            if sizes.iter().sum::<usize>() < sizes.iter().product() && drop == 0 {
                prop_assert!(f.grid.is_some(), "a full grid is recognised");
            }
            if let Some(g) = &f.grid {
                let total: usize = sizes.iter().product();
                let removed = drop > 1 && (1..total).any(|k| k % drop == 0);
                prop_assert_eq!(g.full, !removed, "full product detected exactly");
            }
            let x: Vec<f64> = x[..sizes.len()].iter().map(|v| v * far).collect();
            matches_the_direct_form(&f, &x)?;
        }
    }

    proptest! {
        /// Evenly spaced grids (dyadic spacing: exact differences) take the recurrence path.
        #[test]
        fn uniform_grid_weights_equal_the_direct_form(
            sizes in prop::collection::vec(2usize..9, 1..4),
            spacing in prop::sample::select(vec![0.125, 0.25, 0.5, 1.0, 2.0]),
            var in 0.01f64..4.0,
            drop in 0usize..4,
            x in prop::collection::vec(-3.0f64..3.0, 3),
            far in prop::sample::select(vec![1.0, 50.0, 1e4]),
        ) {
            let f = grid(&sizes, spacing, &[var], drop);
            let x: Vec<f64> = x[..sizes.len()].iter().map(|v| v * far).collect();
            if let (Some(g), 0..=1) = (&f.grid, drop) {
                prop_assert!(g.uniform.iter().all(Option::is_some), "uniform spacing detected");
            }
            matches_the_direct_form(&f, &x)?;
        }
    }

    proptest! {
        /// The batched evaluation equals the one-state form bit for bit, on batchable grids
        /// and others, for any number of states (groups and a remainder).
        #[test]
        fn many_states_equal_one_at_a_time(
            sizes in prop::collection::vec(2usize..6, 1..4),
            spacing in prop::sample::select(vec![0.25, 0.5, 0.3]),
            var in prop::collection::vec(0.01f64..2.0, 1..3),
            states in prop::collection::vec(prop::collection::vec(-4.0f64..4.0, 3), 0..20),
        ) {
            let f = grid(&sizes, spacing, &var, 0);
            let xs: Vec<&[f64]> = states.iter().map(|x| &x[..sizes.len()]).collect();
            let mut many = vec![0.0; f.len() * xs.len()];
            f.normalised_weights_many(&xs, &mut many);
            let mut one = vec![0.0; f.len()];
            for (x, got) in xs.iter().zip(many.chunks_exact(f.len().max(1))) {
                f.normalised_weights(x, &mut one);
                prop_assert_eq!(got, one.as_slice());
            }
        }
    }

    #[test]
    fn batched_path_is_taken_for_the_protocol_grid() {
        let f = grid(&[4, 4], 0.5, &[0.1], 0);
        assert!(f.grid.as_ref().unwrap().batchable());
        assert_eq!(
            f.grid.as_ref().unwrap().outer,
            Some(1),
            "coordinate 0 varies fastest"
        );
        let (x0, x1) = ([f64::NAN, 0.1], [0.2, 0.3]);
        let mut out = vec![0.0; 2 * f.len()];
        f.normalised_weights_many(&[&x0, &x1], &mut out);
        assert!(out[..16].iter().all(|v| v.is_nan()));
        assert!((out[16..].iter().sum::<f64>() - 1.0).abs() < 1e-14);
    }

    #[test]
    fn nan_state_gives_nan_weights_on_a_uniform_grid() {
        let f = grid(&[4, 4], 0.5, &[0.1], 0);
        assert!(f.grid.as_ref().unwrap().uniform.iter().all(Option::is_some));
        let mut out = vec![0.0; f.len()];
        f.normalised_weights(&[f64::NAN, 0.1], &mut out);
        assert!(out.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn scattered_fields_have_no_grid() {
        let c: Vec<Vec<f64>> = (0..6).map(|k| vec![k as f64, (k * k) as f64]).collect();
        let v = vec![vec![1.0, 1.0]; 6];
        assert!(ReceptiveFields::new(&c, &v).unwrap().grid.is_none());
    }
}

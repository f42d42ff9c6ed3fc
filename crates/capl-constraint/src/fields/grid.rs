//! The separable fast path of [`ReceptiveFields`](super::ReceptiveFields) for fields on a
//! tensor-product grid: one `exp` per distinct coordinate factor instead of one per field.

/// Most distinct per-coordinate factors of the separable evaluation (a stack buffer; a power
/// of two).
const MAX_FACTORS: usize = 64;

/// States per group of [`Grid::normalised_weights_batch`].
pub(super) const BATCH: usize = 8;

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
pub(super) struct Grid {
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
    pub(super) uniform: Vec<Option<(f64, f64, f64)>>,
    /// For a full 2-D grid stored as an outer product — field `k = a · K_inner + b` pairs
    /// factor `a` of coordinate `outer` with factor `b` of the other — `Some(outer)`: the
    /// weights are then rows `e_outer[a] · e_inner`, without per-field index loads.
    pub(super) outer: Option<usize>,
    /// Whether the fields are the *full* product of the per-coordinate pairs (each
    /// combination exactly once): then `Σ_m ρ_m = Π_i Σ_j ρ_ij`, and normalising each
    /// coordinate's factors by their sum normalises every product at once.
    pub(super) full: bool,
}

impl Grid {
    /// The structure of `centres` and `variances` (`M x dim`, row-major), when it saves
    /// `exp` evaluations and fits the stack buffer.
    pub(super) fn detect(dim: usize, centres: &[f64], variances: &[f64]) -> Option<Self> {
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
    pub(super) fn batchable(&self) -> bool {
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
    pub(super) fn normalised_weights_batch(&self, dim: usize, xs: &[&[f64]], out: &mut [f64]) {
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
    pub(super) fn normalised_weights_2d(&self, xs: &[&[f64]], out: &mut [f64]) {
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
    pub(super) fn normalised_weights(&self, dim: usize, x: &[f64], out: &mut [f64]) -> bool {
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

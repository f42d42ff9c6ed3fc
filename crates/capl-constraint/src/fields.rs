//! Gaussian receptive fields `ρ_m(x) = exp(-½ (x - c_m)ᵀ D_m⁻¹ (x - c_m))` with diagonal `D_m`
//! (eq 25), placed by k-means (Kanungo et al. 2002, as the paper does), shared by the locally
//! weighted constraint regressors here and the locally weighted policies of `capl-policy`.

use capl_linalg::faer::MatRef;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::error::{ConstraintError, Result};

mod grid;

use grid::{BATCH, Grid};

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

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
        Ok(Self {
            dim,
            centres: centres.concat(),
            variances: variances.concat(),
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
        let d = &self.variances[m * self.dim..(m + 1) * self.dim];
        let mut e = 0.0;
        for i in 0..self.dim {
            let r = x[i] - c[i];
            e -= 0.5 * r * r / d[i];
        }
        e
    }

    /// The unnormalised weight `ρ_m(x) = exp(-½ (x - c_m)ᵀ D_m⁻¹ (x - c_m))` of field `m`
    /// (eq 25), as the local fits of locally weighted models use it.
    ///
    /// # Panics
    /// When `m >= len()` or `x.len() != dim()`.
    pub fn weight(&self, m: usize, x: &[f64]) -> f64 {
        assert_eq!(x.len(), self.dim, "state length against receptive fields");
        self.exponent(m, x).exp()
    }

    /// Writes the normalised weights `ρ_m(x) / Σ_k ρ_k(x)` of eq 25 into `out` (length `M`).
    ///
    /// Computed from the exponents relative to the largest one, so a state far from every
    /// centre still gets weights summing to one (the nearest field, in the Mahalanobis sense,
    /// dominates) instead of `0/0`. Does not allocate.
    ///
    /// # Panics
    /// When `x.len() != dim()` or `out.len() != len()`.
    pub fn normalised_weights(&self, x: &[f64], out: &mut [f64]) {
        assert_eq!(x.len(), self.dim, "state length against receptive fields");
        assert_eq!(
            out.len(),
            self.len(),
            "weight buffer against receptive fields"
        );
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
        for o in out.iter_mut() {
            *o /= sum;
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

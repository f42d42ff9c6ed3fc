//! Constraint similarity (§7.2, eq 46): how well the constraint learnt on one sub-dataset (or
//! window) explains another.
//!
//! # Definition and normalisation
//!
//! For parameters `W_k = [w_A w_b]` (`s x d`) learnt on data `k` with the GEVP normalisation
//! `W_k Q_k W_kᵀ = I` (eq 20: the rows of `A(x)` have unit RMS norm over `k`), eq 46 on data `l`
//! is
//!
//! `J_{1,k,l} = (1/T_l) Σ_{t ∈ l} ‖W_k h(t)‖² = tr(W_k R_l W_kᵀ)`, with `R_l = (1/T_l) Σ h hᵀ`,
//!
//! computed exactly from the statistics of `l`, never from its samples again; `J_{1,k,k}` is the
//! sum of the `s` smallest eigenvalues of `k`. The paper plots a "normalised" `J_{1,k,l}`
//! (Fig 13) without defining it; capl divides by the mean squared action of `l`:
//!
//! `Ĵ_{1,k,l} = J_{1,k,l} / ((1/T_l) Σ_{t ∈ l} ‖u(t)‖²)`.
//!
//! For `Φ_A = I` and `b = 0` this is exactly the fraction of `l`'s action energy that violates
//! `k`'s constraint (in `[0, 1]`); for state-dependent `Φ_A` it is that fraction up to the
//! variation of the row norms of `A(x)` over the data. It does not change when `u` is scaled, so
//! one threshold serves slow and fast demonstrations alike.

use capl_linalg::Parametrisation;
use capl_linalg::faer::Mat;
use rayon::prelude::*;

use crate::error::{ConstraintError, Result};
use crate::model::EstimationOptions;
use crate::regressor::ConstraintRegressor;
use crate::samples::Samples;
use crate::statistics::{Evaluator, SampleStatistics, check_dims};

/// The similarity of every pair of sub-datasets or windows.
#[derive(Debug, Clone)]
pub struct SimilarityMatrix {
    /// `J_{1,k,l}` (eq 46): row `k` uses the parameters learnt on `k`, column `l` the data of
    /// `l`. A row is NaN when no constraint could be learnt on `k` (see
    /// [`failures`](Self::failures)).
    pub j1: Mat<f64>,
    /// `Ĵ_{1,k,l} = J_{1,k,l} / mean_l ‖u‖²` (see the module docs). NaN where `l` has no motion.
    pub normalised: Mat<f64>,
    /// Mean squared action of each sub-dataset.
    pub mean_action_sq: Vec<f64>,
    /// The eigen-gap reading of each sub-dataset against `s` (`None` where the fit failed).
    pub readings: Vec<Option<Parametrisation>>,
    /// Why the fit on a sub-dataset failed, if it did (e.g. all actions zero in a static window).
    pub failures: Vec<Option<String>>,
}

/// Sliding windows over one stream (§7.2, Fig 13).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowOptions {
    /// Samples per window (the paper: 400, i.e. 8 s at 50 Hz).
    pub size: usize,
    /// Samples between window starts (the paper: 50).
    pub step: usize,
    /// Constraint count `s` fitted in every window, and the estimation options.
    pub estimation: EstimationOptions,
}

impl WindowOptions {
    /// The paper's windows (400 samples, step 50) with `s` constraints.
    pub fn paper(s: usize) -> Self {
        Self {
            size: 400,
            step: 50,
            estimation: EstimationOptions::with_constraints(s),
        }
    }
}

/// The window x window similarity of one stream.
#[derive(Debug, Clone)]
pub struct WindowSimilarity {
    /// Window size in samples.
    pub size: usize,
    /// Step in samples.
    pub step: usize,
    /// First sample of each window; window `k` covers `starts[k]..starts[k] + size`.
    pub starts: Vec<usize>,
    /// Samples per statistics block (`gcd(size, step)`).
    pub block: usize,
    /// Mean squared action of each block (block `b` covers `b·block..(b+1)·block`), for
    /// locating standstill inside windows.
    pub block_mean_action_sq: Vec<f64>,
    /// The similarity of every pair of windows.
    pub matrix: SimilarityMatrix,
}

/// `J_{1,k,l}` between whole sub-datasets (e.g. the 12 demonstrations of §7.1): each is fitted
/// with `opts` (the constraint count should be given, so every fit has the same `s`).
///
/// # Errors
/// [`ConstraintError::Empty`] without data, [`ConstraintError::InvalidOption`] without a
/// constraint count, [`ConstraintError::Demonstration`] for a sub-dataset whose samples do not
/// fit the regressor. A sub-dataset on which no constraint can be learnt does not fail the
/// call: its row is NaN and [`SimilarityMatrix::failures`] says why.
pub fn similarity_matrix<R: ConstraintRegressor>(
    reg: &R,
    datasets: &[Samples<'_>],
    opts: EstimationOptions,
) -> Result<SimilarityMatrix> {
    if datasets.is_empty() {
        return Err(ConstraintError::Empty {
            what: "similarity sub-datasets",
        });
    }
    let s = required_s(opts)?;
    let stats: Vec<SampleStatistics> = datasets
        .par_iter()
        .enumerate()
        .map(|(i, d)| SampleStatistics::from_samples(reg, d).map_err(|e| e.in_demonstration(i)))
        .collect::<Result<_>>()?;
    Ok(matrix_from_statistics(&stats, s, opts))
}

/// [`similarity_matrix`] of sub-datasets given by their statistics (e.g. accumulated while
/// streaming, or merged from files): each fitted on its own, `J1` of each constraint on each
/// statistics set.
///
/// # Errors
/// [`ConstraintError::Empty`] without statistics, [`ConstraintError::InvalidOption`] without
/// a constraint count.
pub fn similarity_from_statistics(
    stats: &[SampleStatistics],
    opts: EstimationOptions,
) -> Result<SimilarityMatrix> {
    if stats.is_empty() {
        return Err(ConstraintError::Empty {
            what: "similarity sub-datasets",
        });
    }
    let s = required_s(opts)?;
    Ok(matrix_from_statistics(stats, s, opts))
}

/// The window x window similarity of one stream (§7.2, Fig 13): statistics are accumulated once
/// per block of `gcd(size, step)` samples (in parallel), each window's statistics are the merge
/// of its blocks, every window is fitted (in parallel) and `J_{1,k,l}` follows from the window
/// statistics without revisiting samples.
///
/// # Errors
/// [`ConstraintError::InvalidOption`] for a zero size or step or no constraint count,
/// [`ConstraintError::TooFewSamples`] for a stream shorter than one window,
/// [`ConstraintError::DimensionMismatch`] or the regressor's error.
pub fn window_similarity<R: ConstraintRegressor>(
    reg: &R,
    stream: &Samples<'_>,
    opts: WindowOptions,
) -> Result<WindowSimilarity> {
    for (name, v) in [("window size", opts.size), ("window step", opts.step)] {
        if v == 0 {
            return Err(ConstraintError::InvalidOption {
                name,
                value: 0.0,
                hint: "window size and step must be at least one sample",
            });
        }
    }
    let s = required_s(opts.estimation)?;
    check_dims(reg, stream)?;
    let t = stream.len();
    if t < opts.size {
        return Err(ConstraintError::TooFewSamples {
            what: "window similarity (one window)",
            samples: t,
            minimum: opts.size,
        });
    }
    let block = gcd(opts.size, opts.step);
    let n_windows = (t - opts.size) / opts.step + 1;
    let n_blocks = (opts.size + (n_windows - 1) * opts.step) / block;
    let blocks: Vec<SampleStatistics> = (0..n_blocks)
        .into_par_iter()
        .map_init(
            || Evaluator::new(reg, stream.state_dim()),
            |ev, b| {
                let mut st = SampleStatistics::new(reg)?;
                st.push_range(reg, ev, stream, b * block, (b + 1) * block)?;
                Ok(st)
            },
        )
        .collect::<Result<_>>()?;
    let per_window = opts.size / block;
    let stride = opts.step / block;
    let windows: Vec<SampleStatistics> = (0..n_windows)
        .into_par_iter()
        .map(|k| {
            let first = k * stride;
            let mut st = blocks[first].clone();
            for b in &blocks[first + 1..first + per_window] {
                st.merge(b)?;
            }
            Ok(st)
        })
        .collect::<Result<_>>()?;
    Ok(WindowSimilarity {
        size: opts.size,
        step: opts.step,
        starts: (0..n_windows).map(|k| k * opts.step).collect(),
        block,
        block_mean_action_sq: blocks
            .iter()
            .map(SampleStatistics::mean_action_sq)
            .collect(),
        matrix: matrix_from_statistics(&windows, s, opts.estimation),
    })
}

fn required_s(opts: EstimationOptions) -> Result<usize> {
    match opts.constraints {
        Some(s) if s > 0 => Ok(s),
        _ => Err(ConstraintError::InvalidOption {
            name: "constraints",
            value: opts.constraints.unwrap_or(0) as f64,
            hint: "similarity compares fits with the same constraint count: give s (e.g. 3 for \
                   a planar surface)",
        }),
    }
}

/// Packed upper triangle of a symmetric matrix (column by column, `i <= j`), with off-diagonal
/// entries doubled when `double_off` so that `Σ p_k r_k = tr(P R)`.
fn packed(m: &Mat<f64>, double_off: bool) -> Vec<f64> {
    let d = m.nrows();
    let mut out = Vec::with_capacity(d * (d + 1) / 2);
    for j in 0..d {
        for i in 0..=j {
            let f = if double_off && i != j { 2.0 } else { 1.0 };
            out.push(f * m[(i, j)]);
        }
    }
    out
}

/// `Σ a_i b_i` in four independent lanes (vectorises; the order is fixed, so results are
/// reproducible).
#[inline]
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Fits every part with `s` constraints and evaluates all pairs.
fn matrix_from_statistics(
    parts: &[SampleStatistics],
    s: usize,
    opts: EstimationOptions,
) -> SimilarityMatrix {
    let k = parts.len();
    // Per part: P_k = W_kᵀ W_k packed (or the failure), R_l packed, energy.
    type Fit = std::result::Result<(Vec<f64>, Parametrisation), String>;
    let fits: Vec<Fit> = parts
        .par_iter()
        .map(|st| -> Fit {
            st.ensure_informative().map_err(|e| e.to_string())?;
            let eig = st
                .gevp()
                .solve_with_excitation(opts.excitation, opts.tolerance)
                .map_err(|e| e.to_string())?;
            if s > eig.eigenvalues.len() {
                return Err(format!(
                    "only {} eigenpairs for {s} constraints",
                    eig.eigenvalues.len()
                ));
            }
            let gap = capl_linalg::eigen_gap(&eig.eigenvalues, Some(s), opts.min_gap_ratio)
                .map_err(|e| e.to_string())?;
            let d = st.gevp().dim();
            let w = Mat::from_fn(s, d, |i, j| eig.eigenvectors[(j, i)]);
            Ok((packed(&(w.transpose() * &w), true), gap.reading))
        })
        .collect();
    let r: Vec<Option<Vec<f64>>> = parts
        .par_iter()
        .map(|st| st.gevp().r_mean().ok().map(|m| packed(&m, false)))
        .collect();
    let energy: Vec<f64> = parts.iter().map(SampleStatistics::mean_action_sq).collect();
    let rows: Vec<Vec<f64>> = fits
        .par_iter()
        .map(|fit| match fit {
            Ok((p, _)) => r
                .iter()
                .map(|rl| rl.as_ref().map_or(f64::NAN, |rl| dot4(p, rl).max(0.0)))
                .collect(),
            Err(_) => vec![f64::NAN; k],
        })
        .collect();
    let j1 = Mat::from_fn(k, k, |a, b| rows[a][b]);
    let normalised = Mat::from_fn(k, k, |a, b| {
        if energy[b] > 0.0 {
            rows[a][b] / energy[b]
        } else {
            f64::NAN
        }
    });
    SimilarityMatrix {
        j1,
        normalised,
        mean_action_sq: energy,
        readings: fits
            .iter()
            .map(|f| f.as_ref().ok().map(|(_, r)| *r))
            .collect(),
        failures: fits.into_iter().map(|f| f.err()).collect(),
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gcd_and_dot4() {
        assert_eq!(gcd(400, 50), 50);
        assert_eq!(gcd(400, 60), 20);
        let a: Vec<f64> = (0..11).map(f64::from).collect();
        assert_eq!(dot4(&a, &a), (0..11).map(|i| (i * i) as f64).sum::<f64>());
    }
}

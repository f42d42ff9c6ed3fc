//! Eigen-gap diagnostics for the constraint count `s` (§3.2 last paragraph, §4.1).

use std::fmt;

use crate::error::{LinalgError, Result};

/// The paper's reading of the number of "significantly smaller" eigenvalues against the
/// expected number of constraints `s` (§3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parametrisation {
    /// As many small eigenvalues as expected constraints.
    Consistent,
    /// Fewer small eigenvalues than `s`: the regressors cannot express the constraint; add
    /// regressors (e.g. a richer `Φ_b`).
    UnderParametrised,
    /// More small eigenvalues than `s`: the regressors are redundant (over-parametrised) or the
    /// data satisfy more constraints than assumed.
    OverParametrised,
    /// No expected count was given: only the suggestion is available.
    NotChecked,
    /// No ratio between consecutive eigenvalues reaches the required gap: no clear split.
    NoClearGap,
}

/// Eigen-gap analysis of ascending eigenvalues (see [`eigen_gap`]); the ratios themselves
/// come from [`gap_ratios`]. Plain data (`Copy`): computing it does not allocate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EigenGap {
    /// Suggested constraint count: the position of the largest ratio (`k + 1`), when that ratio
    /// is at least the required gap.
    pub suggested: Option<usize>,
    /// The largest ratio.
    pub largest_ratio: f64,
    /// The expected count, if given.
    pub expected: Option<usize>,
    /// Ratio at the expected count (`gap_ratios(λ)[s - 1]`), if `s` is given and in range.
    pub ratio_at_expected: Option<f64>,
    /// The reading.
    pub reading: Parametrisation,
}

/// Analyses the ascending eigenvalues of a constraint estimate (from
/// [`crate::constraint_gevp`] or [`crate::scaled_svd`]).
///
/// The number of small eigenvalues is the `k` maximising `λ_k / λ_{k-1}` (1-based), accepted
/// when that ratio is at least `min_ratio` (e.g. 10: an order of magnitude). With an `expected`
/// count `s` the paper's reading follows: fewer small eigenvalues than `s` means
/// under-parametrised regressors, more means over-parametrised regressors or extra constraints.
///
/// # Errors
/// [`LinalgError::NonFinite`] for a non-finite eigenvalue, [`LinalgError::InvalidOption`] for
/// `min_ratio < 1` or eigenvalues not in ascending order.
pub fn eigen_gap(eigenvalues: &[f64], expected: Option<usize>, min_ratio: f64) -> Result<EigenGap> {
    if !(min_ratio.is_finite() && min_ratio >= 1.0) {
        return Err(LinalgError::InvalidOption {
            name: "min_ratio",
            value: min_ratio,
            hint: "the required eigen-gap ratio must be finite and at least 1",
        });
    }
    if let Some(i) = eigenvalues.iter().position(|l| !l.is_finite()) {
        return Err(LinalgError::NonFinite {
            what: "eigenvalues",
            row: i,
            col: 0,
            value: eigenvalues[i],
        });
    }
    if let Some(w) = eigenvalues.windows(2).find(|w| w[1] < w[0]) {
        return Err(LinalgError::InvalidOption {
            name: "eigenvalues (must be ascending)",
            value: w[1],
            hint: "pass the eigenvalues in ascending order, as the solvers return them",
        });
    }
    let (arg, largest_ratio) = ratios(eigenvalues).enumerate().fold(
        (0, 0.0f64),
        |(bi, bv), (i, v)| if v > bv { (i, v) } else { (bi, bv) },
    );
    let suggested = (largest_ratio >= min_ratio).then_some(arg + 1);
    let ratio_at_expected = expected
        .and_then(|s| s.checked_sub(1))
        .and_then(|k| ratios(eigenvalues).nth(k));
    let reading = match (expected, suggested) {
        (None, _) => Parametrisation::NotChecked,
        (Some(_), None) => Parametrisation::NoClearGap,
        (Some(s), Some(k)) if k == s => Parametrisation::Consistent,
        (Some(s), Some(k)) if k < s => Parametrisation::UnderParametrised,
        (Some(_), Some(_)) => Parametrisation::OverParametrised,
    };
    Ok(EigenGap {
        suggested,
        largest_ratio,
        expected,
        ratio_at_expected,
        reading,
    })
}

/// The consecutive eigenvalue ratios [`eigen_gap`] reads: `ratios[k] = max(λ_{k+1}, floor) /
/// max(λ_k, floor)`, `k = 0..len-1`, where `floor = len · ε · max|λ|` keeps exact zeros
/// finite. `eigenvalues` ascending, as the solvers return them (not checked here).
pub fn gap_ratios(eigenvalues: &[f64]) -> Vec<f64> {
    ratios(eigenvalues).collect()
}

/// [`gap_ratios`] without collecting.
fn ratios(eigenvalues: &[f64]) -> impl Iterator<Item = f64> + '_ {
    let len = eigenvalues.len();
    let scale = eigenvalues.iter().fold(0.0f64, |m, l| m.max(l.abs()));
    let floor = (len.max(1) as f64 * f64::EPSILON * scale).max(f64::MIN_POSITIVE);
    eigenvalues
        .windows(2)
        .map(move |w| w[1].max(floor) / w[0].max(floor))
}

impl fmt::Display for EigenGap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.suggested {
            Some(k) => write!(
                f,
                "{k} significantly small eigenvalue(s) (largest gap ratio {:.3e})",
                self.largest_ratio
            )?,
            None => write!(
                f,
                "no clear eigen-gap (largest ratio {:.3e})",
                self.largest_ratio
            )?,
        }
        match (self.reading, self.expected) {
            (Parametrisation::Consistent, Some(s)) => {
                write!(f, ": consistent with the {s} expected constraint(s)")
            }
            (Parametrisation::UnderParametrised, Some(s)) => write!(
                f,
                ": fewer than the {s} expected constraint(s), the regressors are \
                 under-parametrised; add regressors"
            ),
            (Parametrisation::OverParametrised, Some(s)) => write!(
                f,
                ": more than the {s} expected constraint(s), the regressors are \
                 over-parametrised or the data satisfy extra constraints"
            ),
            (Parametrisation::NoClearGap, Some(s)) => write!(
                f,
                ": cannot confirm the {s} expected constraint(s); the data may be too noisy or \
                 the regressors unsuitable"
            ),
            _ => Ok(()),
        }
    }
}

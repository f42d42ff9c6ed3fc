//! Input validation shared by the kernels, and the rank tolerance they all use.

use faer::MatRef;

use crate::error::{LinalgError, Result};

/// How small a singular value (or eigenvalue of a Gram matrix) may be before it is treated as
/// zero.
///
/// Every kernel that decides a numerical rank takes one of these, so the decision is explicit and
/// documented at the call site.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum RankTolerance {
    /// `max(rows, cols) · ε · σ_max`, the convention of MATLAB's and NumPy's `pinv`/`rank`
    /// (ε = `f64::EPSILON` ≈ 2.2e-16).
    #[default]
    Default,
    /// `r · σ_max` for the given ratio `r` (e.g. `1e-10`).
    Relative(f64),
    /// A fixed threshold in the units of the singular values.
    Absolute(f64),
}

impl RankTolerance {
    /// The threshold below which a singular value of a `rows x cols` matrix whose largest
    /// singular value is `sigma_max` counts as zero.
    pub fn threshold(self, sigma_max: f64, rows: usize, cols: usize) -> f64 {
        match self {
            Self::Default => rows.max(cols).max(1) as f64 * f64::EPSILON * sigma_max,
            Self::Relative(r) => r * sigma_max,
            Self::Absolute(a) => a,
        }
    }

    /// Rejects negative or non-finite tolerances.
    pub(crate) fn validate(self) -> Result<()> {
        let v = match self {
            Self::Default => return Ok(()),
            Self::Relative(r) => r,
            Self::Absolute(a) => a,
        };
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(LinalgError::InvalidOption {
                name: "RankTolerance",
                value: v,
                hint: "a rank tolerance must be finite and non-negative",
            })
        }
    }
}

/// Errors on the first NaN or infinite entry, scanning column by column.
pub(crate) fn ensure_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let value = m[(i, j)];
            if !value.is_finite() {
                return Err(LinalgError::NonFinite {
                    what,
                    row: i,
                    col: j,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Errors on the first NaN or infinite entry of a vector.
pub(crate) fn ensure_finite_slice(what: &'static str, v: &[f64], col: usize) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(row) => Err(LinalgError::NonFinite {
            what,
            row,
            col,
            value: v[row],
        }),
        None => Ok(()),
    }
}

/// Errors unless `m` is `rows x cols`.
pub(crate) fn ensure_shape(
    what: &'static str,
    m: MatRef<'_, f64>,
    rows: usize,
    cols: usize,
) -> Result<()> {
    if m.nrows() == rows && m.ncols() == cols {
        Ok(())
    } else {
        Err(LinalgError::DimensionMismatch {
            what,
            expected_rows: rows,
            expected_cols: cols,
            found_rows: m.nrows(),
            found_cols: m.ncols(),
        })
    }
}

/// Errors unless `m` is square, finite and symmetric to within `1e-10` of its largest entry.
pub(crate) fn ensure_symmetric(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    ensure_shape(what, m, m.nrows(), m.nrows())?;
    ensure_finite(what, m)?;
    let n = m.nrows();
    let mut scale = 0.0f64;
    let mut asym = 0.0f64;
    for j in 0..n {
        for i in 0..n {
            scale = scale.max(m[(i, j)].abs());
            asym = asym.max((m[(i, j)] - m[(j, i)]).abs());
        }
    }
    let rel = if scale > 0.0 { asym / scale } else { 0.0 };
    if rel > 1e-10 {
        return Err(LinalgError::NotSymmetric {
            what,
            asymmetry: rel,
        });
    }
    Ok(())
}

/// Errors with [`LinalgError::Overflow`] unless every entry of a result is finite.
pub(crate) fn ensure_finite_result(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    ensure_finite(what, m).map_err(|_| LinalgError::Overflow { what })
}

/// Largest absolute entry.
pub(crate) fn max_abs(m: MatRef<'_, f64>) -> f64 {
    let mut v = 0.0f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            v = v.max(m[(i, j)].abs());
        }
    }
    v
}

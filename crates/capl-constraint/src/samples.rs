//! Borrowed views of demonstration samples: states `x` and actions `u`, one column per sample.

use capl_linalg::faer::{ColRef, MatRef};

use crate::error::{ConstraintError, Result};

/// One demonstration (or any sub-dataset): `T` samples of the state `x(t)` and the action `u(t)`
/// (joint velocities for an arm, the paper's control input), both column-per-sample.
///
/// `x` is `state_dim x T` and `u` is `n x T`; they usually have the same row count (joint
/// positions and velocities), but need not (the regressor decides what `x` is).
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    x: MatRef<'a, f64>,
    u: MatRef<'a, f64>,
}

impl<'a> Samples<'a> {
    /// Views states `x` (`state_dim x T`) and actions `u` (`n x T`).
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] when the sample counts differ,
    /// [`ConstraintError::NonFinite`] naming the first NaN or infinite entry (its sample index
    /// and component).
    pub fn new(x: MatRef<'a, f64>, u: MatRef<'a, f64>) -> Result<Self> {
        if x.ncols() != u.ncols() {
            return Err(ConstraintError::DimensionMismatch {
                what: "samples of x (columns) against samples of u",
                expected: x.ncols(),
                found: u.ncols(),
            });
        }
        for (what, m) in [("x", x), ("u", u)] {
            for t in 0..m.ncols() {
                // A contiguous column is checked as a slice first (the common case).
                let col = m.col(t);
                if col
                    .try_as_col_major()
                    .is_some_and(|c| c.as_slice().iter().all(|v| v.is_finite()))
                {
                    continue;
                }
                for i in 0..m.nrows() {
                    let value = m[(i, t)];
                    if !value.is_finite() {
                        return Err(ConstraintError::NonFinite {
                            what,
                            row: i,
                            sample: t,
                            value,
                        });
                    }
                }
            }
        }
        Ok(Self { x, u })
    }

    /// Number of samples `T`.
    pub fn len(&self) -> usize {
        self.u.ncols()
    }

    /// `true` when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Length of each state.
    pub fn state_dim(&self) -> usize {
        self.x.nrows()
    }

    /// Length of each action `n`.
    pub fn action_dim(&self) -> usize {
        self.u.nrows()
    }

    /// All states.
    pub fn x(&self) -> MatRef<'a, f64> {
        self.x
    }

    /// All actions.
    pub fn u(&self) -> MatRef<'a, f64> {
        self.u
    }

    /// State of sample `t`.
    ///
    /// # Panics
    /// When `t >= len()`.
    pub fn x_at(&self, t: usize) -> ColRef<'a, f64> {
        self.x.col(t)
    }

    /// Action of sample `t`.
    ///
    /// # Panics
    /// When `t >= len()`.
    pub fn u_at(&self, t: usize) -> ColRef<'a, f64> {
        self.u.col(t)
    }

    /// Samples `start..end` (a window).
    ///
    /// # Panics
    /// When the range is out of bounds.
    pub fn slice(&self, start: usize, end: usize) -> Samples<'a> {
        Samples {
            x: self.x.subcols(start, end - start),
            u: self.u.subcols(start, end - start),
        }
    }
}

/// The entries of `col`: the column itself when contiguous, else copied into `buf`.
#[inline]
pub(crate) fn col_slice<'a>(col: ColRef<'a, f64>, buf: &'a mut [f64]) -> &'a [f64] {
    match col.try_as_col_major() {
        Some(c) => c.as_slice(),
        None => {
            col_to(col, buf);
            buf
        }
    }
}

/// Copies a column into a contiguous buffer (the column of a column-major matrix is already
/// contiguous; this handles strided views too).
#[inline]
pub(crate) fn col_to(col: ColRef<'_, f64>, buf: &mut [f64]) {
    match col.try_as_col_major() {
        Some(c) => buf.copy_from_slice(c.as_slice()),
        None => {
            for (i, b) in buf.iter_mut().enumerate() {
                *b = col[i];
            }
        }
    }
}

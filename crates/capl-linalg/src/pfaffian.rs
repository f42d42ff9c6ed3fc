//! Note 1 on a Pfaffian constraint `A u = b` of any size, in place and allocation-free, and the
//! projections from its orthonormal rows: the one kernel behind `N(x)`, `J1`, the action split
//! of a learnt constraint and the controller's constrained command.

use crate::check::RankTolerance;
use crate::error::{LinalgError, Result};

/// Rewrites the constraint `A u = b` (`A`: `s x n` row-major in `a`, `b`: length `s`) as the
/// equivalent `Â u = b̂` with orthonormal rows (Note 1: `Â = R⁻ᵀ A`, `b̂ = R⁻ᵀ b` from the QR
/// factorisation `Aᵀ = Q R`), in place. Returns the numerical rank `r`.
///
/// The first `r` rows of `a` and entries of `b` then hold `Â` and `b̂`; the remaining rows and
/// entries are set to zero. Row `i` is reduced by modified Gram-Schmidt against the kept rows
/// (two passes, "twice is enough"), applying the same row operations to `b`; it is dropped when
/// its remaining norm is at or below `tol.threshold(max row norm, s, n)`. A dropped row's
/// remaining `b` entry is the part of the constraint no action can satisfy; it is discarded.
///
/// Nothing is allocated, so this runs at every sample and every control step.
///
/// # Errors
/// [`LinalgError::DimensionMismatch`] when `a.len() != b.len() * n`, [`LinalgError::NonFinite`]
/// for a NaN or infinite entry (row and column of `A`, or column `n` for `b`),
/// [`LinalgError::InvalidOption`] for a bad tolerance. On error `a` and `b` are zeroed (the empty
/// constraint), never left half-processed.
pub fn orthonormalise_constraint(
    a: &mut [f64],
    b: &mut [f64],
    n: usize,
    tol: RankTolerance,
) -> Result<usize> {
    let s = b.len();
    let checked = check(a, b, n, tol);
    if let Err(e) = checked {
        a.fill(0.0);
        b.fill(0.0);
        return Err(e);
    }
    if n == 0 || s == 0 {
        b.fill(0.0);
        return Ok(0);
    }
    let max_norm = a
        .chunks_exact(n)
        .map(|r| dot(r, r).sqrt())
        .fold(0.0f64, f64::max);
    let thr = tol.threshold(max_norm, s, n);
    let mut rank = 0;
    for i in 0..s {
        // Reduce row i against the `rank` rows kept so far (stored in rows 0..rank).
        for _pass in 0..2 {
            for k in 0..rank {
                let (head, tail) = a.split_at_mut(i * n);
                let q = &head[k * n..(k + 1) * n];
                let v = &mut tail[..n];
                let c = dot(q, v);
                for (vj, qj) in v.iter_mut().zip(q) {
                    *vj -= c * qj;
                }
                b[i] -= c * b[k];
            }
        }
        let row = &a[i * n..(i + 1) * n];
        let norm = dot(row, row).sqrt();
        if max_norm > 0.0 && norm > thr {
            let inv = 1.0 / norm;
            let beta = b[i] * inv;
            if rank < i {
                let (head, tail) = a.split_at_mut(i * n);
                for (dj, vj) in head[rank * n..(rank + 1) * n].iter_mut().zip(&tail[..n]) {
                    *dj = vj * inv;
                }
            } else {
                for vj in &mut a[i * n..(i + 1) * n] {
                    *vj *= inv;
                }
            }
            b[rank] = beta;
            rank += 1;
        }
    }
    a[rank * n..].fill(0.0);
    b[rank..].fill(0.0);
    Ok(rank)
}

/// A constraint with orthonormal rows, `Â u = b̂` (`Â`: `r x n` row-major, `Â Âᵀ = I`), as
/// [`orthonormalise_constraint`] leaves it, and the projections it defines (eqs 2-5, 22-23):
/// `N = I - A⁺A = I - ÂᵀÂ`, the split of an action, the task action `A⁺ b = Âᵀ b̂` and the
/// constrained action `A⁺ b + N π`. Every product goes through `Â`, so nothing is allocated and
/// `N` is never formed unless asked for.
#[derive(Debug, Clone, Copy)]
pub struct OrthonormalRows<'a> {
    a_hat: &'a [f64],
    b_hat: &'a [f64],
    n: usize,
}

impl<'a> OrthonormalRows<'a> {
    /// The first `b_hat.len()` rows of `a_hat` (`n` columns, row-major) with the task `b_hat`.
    ///
    /// # Panics
    /// When `a_hat` holds fewer than `b_hat.len() * n` entries.
    pub fn new(a_hat: &'a [f64], b_hat: &'a [f64], n: usize) -> Self {
        let r = b_hat.len();
        assert!(a_hat.len() >= r * n, "Â must hold r x n entries");
        Self {
            a_hat: &a_hat[..r * n],
            b_hat,
            n,
        }
    }

    /// Rank `r` (number of rows).
    pub fn rank(&self) -> usize {
        self.b_hat.len()
    }

    /// Action length `n`.
    pub fn action_dim(&self) -> usize {
        self.n
    }

    fn rows(&self) -> impl Iterator<Item = (&'a [f64], f64)> + '_ {
        self.a_hat
            .chunks_exact(self.n.max(1))
            .zip(self.b_hat.iter().copied())
    }

    /// Writes `N = I - ÂᵀÂ` (eq 2) into `out`, `n x n` (symmetric, so row- or column-major).
    ///
    /// # Panics
    /// When `out.len() != n²`.
    pub fn null_space_projector(&self, out: &mut [f64]) {
        let n = self.n;
        assert_eq!(out.len(), n * n, "projector buffer must be n x n");
        for i in 0..n {
            for j in 0..n {
                let mut v = if i == j { 1.0 } else { 0.0 };
                for (q, _) in self.rows() {
                    v -= q[i] * q[j];
                }
                out[i * n + j] = v;
            }
        }
    }

    /// Writes `ts_u = u - N u = Âᵀ(Â u)` and `ns_u = N u = u - ts_u` (eqs 22-23).
    ///
    /// # Panics
    /// When a buffer is not of length `n`.
    pub fn split(&self, u: &[f64], ts_u: &mut [f64], ns_u: &mut [f64]) {
        let n = self.n;
        assert!(
            u.len() == n && ts_u.len() == n && ns_u.len() == n,
            "action length"
        );
        ts_u.fill(0.0);
        for (q, _) in self.rows() {
            let c = dot(q, u);
            for (t, qi) in ts_u.iter_mut().zip(q) {
                *t += c * qi;
            }
        }
        for i in 0..n {
            ns_u[i] = u[i] - ts_u[i];
        }
    }

    /// Writes the task action `A⁺ b = Âᵀ b̂` (eq 3) into `out`.
    ///
    /// # Panics
    /// When `out.len() != n`.
    pub fn task_action(&self, out: &mut [f64]) {
        assert_eq!(out.len(), self.n, "action length");
        out.fill(0.0);
        for (q, b) in self.rows() {
            for (o, qi) in out.iter_mut().zip(q) {
                *o += b * qi;
            }
        }
    }

    /// Writes `u = A⁺ b + N π = π - Âᵀ(Â π - b̂)` (eq 2): the action that meets the constraint
    /// exactly and follows `π` in its null space.
    ///
    /// # Panics
    /// When `pi` or `u` is not of length `n`.
    pub fn constrained_action(&self, pi: &[f64], u: &mut [f64]) {
        assert!(pi.len() == self.n && u.len() == self.n, "action length");
        u.copy_from_slice(pi);
        for (q, b) in self.rows() {
            let c = dot(q, pi) - b;
            for (ui, qi) in u.iter_mut().zip(q) {
                *ui -= c * qi;
            }
        }
    }

    /// `‖Â u - b̂‖²`: how far `u` is from meeting the constraint (one sample's term of `J1`,
    /// eq 13, with orthonormal rows).
    ///
    /// # Panics
    /// When `u.len() != n`.
    pub fn residual_sq(&self, u: &[f64]) -> f64 {
        assert_eq!(u.len(), self.n, "action length");
        self.rows().map(|(q, b)| dot(q, u) - b).map(|r| r * r).sum()
    }
}

fn check(a: &[f64], b: &[f64], n: usize, tol: RankTolerance) -> Result<()> {
    tol.validate()?;
    let s = b.len();
    if a.len() != s * n {
        return Err(LinalgError::DimensionMismatch {
            what: "A (row-major, s x n) against b (s)",
            expected_rows: s,
            expected_cols: n,
            found_rows: a.len().checked_div(n).unwrap_or(a.len()),
            found_cols: n,
        });
    }
    if let Some(k) = a.iter().position(|v| !v.is_finite()) {
        return Err(LinalgError::NonFinite {
            what: "A",
            row: k / n,
            col: k % n,
            value: a[k],
        });
    }
    if let Some(i) = b.iter().position(|v| !v.is_finite()) {
        return Err(LinalgError::NonFinite {
            what: "b",
            row: i,
            col: 0,
            value: b[i],
        });
    }
    Ok(())
}

#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

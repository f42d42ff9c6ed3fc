//! Note 1 on a Pfaffian constraint `A u = b` of any size, in place and allocation-free: the
//! per-sample kernel behind `N(x)`, `J1` and the action split of a learnt constraint.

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

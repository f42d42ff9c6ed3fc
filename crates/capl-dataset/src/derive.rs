//! Joint velocities from positions (paper Note 3: the authors' `u` were "obtained by
//! differentiating the joint states"), for irregular timestamps.

use crate::error::{DatasetError, Result};

/// How to differentiate positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Differentiator {
    /// Second-order finite differences on the actual (irregular) sample times: the three-point
    /// formula `f'(t_i) ≈ [h₋² f_{i+1} - h₊² f_{i-1} + (h₊² - h₋²) f_i] / (h₋ h₊ (h₋ + h₊))`
    /// with `h₋ = t_i - t_{i-1}`, `h₊ = t_{i+1} - t_i` (exact for quadratics, error `O(h²)`),
    /// and the one-sided three-point formulas of the same order at both ends. Two samples give
    /// their single forward difference.
    Central,
    /// Savitzky-Golay generalised to irregular times: at every sample, the least-squares
    /// polynomial of degree `order` through the `window` nearest samples (centred, shifted
    /// inwards at the ends) in `t - t_i`, whose slope at `t_i` is the velocity. `window` must be
    /// odd and larger than `order`; `order ≥ 1`. Smooths noise at the cost of a lag-free bias
    /// of order `h^order` on smooth signals.
    SavitzkyGolay {
        /// Samples per fit (odd).
        window: usize,
        /// Polynomial degree.
        order: usize,
    },
}

impl Differentiator {
    /// A short description, stored as the velocity source of a dataset.
    pub fn describe(&self) -> String {
        match self {
            Self::Central => "central differences (second order, irregular times)".into(),
            Self::SavitzkyGolay { window, order } => {
                format!("Savitzky-Golay (window {window}, order {order}, irregular times)")
            }
        }
    }
}

/// Differentiates `x` (`n x T` column-major) with respect to time (`stamps_ns`, strictly
/// increasing) and returns `n x T` velocities.
///
/// # Errors
/// [`DatasetError::TooFewSamples`] (fewer than two samples, or than the window),
/// [`DatasetError::InvalidOption`] for a bad window or order,
/// [`DatasetError::DimensionMismatch`] when `x` is not `n x T`.
pub fn differentiate(
    stamps_ns: &[u64],
    x: &[f64],
    n: usize,
    method: Differentiator,
) -> Result<Vec<f64>> {
    let t_len = stamps_ns.len();
    if x.len() != n * t_len {
        return Err(DatasetError::DimensionMismatch {
            what: "positions to differentiate (joints x samples)".into(),
            expected: n * t_len,
            found: x.len(),
        });
    }
    if t_len < 2 {
        return Err(DatasetError::TooFewSamples {
            what: "velocity differentiation".into(),
            samples: t_len,
            minimum: 2,
        });
    }
    let t0 = stamps_ns[0];
    let t: Vec<f64> = stamps_ns.iter().map(|&s| (s - t0) as f64 * 1e-9).collect();
    let mut v = vec![0.0; n * t_len];
    match method {
        Differentiator::Central => central(&t, x, n, &mut v),
        Differentiator::SavitzkyGolay { window, order } => {
            if order == 0 || window % 2 == 0 || window <= order {
                return Err(DatasetError::InvalidOption {
                    name: "Savitzky-Golay window/order",
                    value: format!("{window}/{order}"),
                    hint: "use an odd window larger than the order, and order >= 1 (e.g. 11/3)",
                });
            }
            if t_len < window {
                return Err(DatasetError::TooFewSamples {
                    what: "Savitzky-Golay differentiation (one window)".into(),
                    samples: t_len,
                    minimum: window,
                });
            }
            savitzky_golay(&t, x, n, window, order, &mut v);
        }
    }
    Ok(v)
}

fn central(t: &[f64], x: &[f64], n: usize, v: &mut [f64]) {
    let len = t.len();
    let at = |k: usize, j: usize| x[k * n + j];
    if len == 2 {
        let h = t[1] - t[0];
        for j in 0..n {
            let d = (at(1, j) - at(0, j)) / h;
            v[j] = d;
            v[n + j] = d;
        }
        return;
    }
    for i in 0..len {
        // Three points i0 < i1 < i2 around i, derivative evaluated at t_i.
        let (i0, i1, i2) = if i == 0 {
            (0, 1, 2)
        } else if i == len - 1 {
            (len - 3, len - 2, len - 1)
        } else {
            (i - 1, i, i + 1)
        };
        // Lagrange weights of the derivative at t_i.
        let (a, b, c) = (t[i0], t[i1], t[i2]);
        let ti = t[i];
        let w0 = ((ti - b) + (ti - c)) / ((a - b) * (a - c));
        let w1 = ((ti - a) + (ti - c)) / ((b - a) * (b - c));
        let w2 = ((ti - a) + (ti - b)) / ((c - a) * (c - b));
        for j in 0..n {
            v[i * n + j] = w0 * at(i0, j) + w1 * at(i1, j) + w2 * at(i2, j);
        }
    }
}

fn savitzky_golay(t: &[f64], x: &[f64], n: usize, window: usize, order: usize, v: &mut [f64]) {
    let len = t.len();
    let half = window / 2;
    let p = order + 1;
    let mut ata = vec![0.0; p * p];
    let mut weights = vec![0.0; window];
    let mut pw = vec![0.0; p];
    let mut m = vec![0.0; p * p];
    let mut z = vec![0.0; p];
    for i in 0..len {
        let start = i.saturating_sub(half).min(len - window);
        // Scaled abscissae s = (t - t_i) / h for conditioning.
        let h = (t[start + window - 1] - t[start]).max(f64::MIN_POSITIVE);
        // Normal equations AᵀA c = Aᵀ y, A_kl = s_k^l; the slope is c_1 / h. The row of
        // (AᵀA)⁻¹ Aᵀ that gives c_1 is the same for every joint: compute it once per sample.
        ata.fill(0.0);
        for k in start..start + window {
            powers((t[k] - t[i]) / h, &mut pw);
            for a in 0..p {
                for b in 0..p {
                    ata[a * p + b] += pw[a] * pw[b];
                }
            }
        }
        // Solve (AᵀA) z = e_1 (symmetric positive definite), then weight_k = Σ_l z_l s_k^l.
        solve_unit(&ata, p, 1, &mut m, &mut z);
        for (w, k) in weights.iter_mut().zip(start..start + window) {
            powers((t[k] - t[i]) / h, &mut pw);
            *w = (0..p).map(|l| z[l] * pw[l]).sum::<f64>() / h;
        }
        for j in 0..n {
            v[i * n + j] = weights
                .iter()
                .zip(start..start + window)
                .map(|(w, k)| w * x[k * n + j])
                .sum();
        }
    }
}

/// `out[l] = s^l`.
fn powers(s: f64, out: &mut [f64]) {
    let mut acc = 1.0;
    for o in out.iter_mut() {
        *o = acc;
        acc *= s;
    }
}

/// Solves `M z = e_k` for a small symmetric positive definite `M` (`p x p`, row-major) by
/// Gaussian elimination with partial pivoting, using `a` (`p x p`) as scratch.
fn solve_unit(m: &[f64], p: usize, k: usize, a: &mut [f64], z: &mut [f64]) {
    a.copy_from_slice(m);
    z.fill(0.0);
    z[k] = 1.0;
    for col in 0..p {
        let piv = (col..p)
            .max_by(|&r, &s| a[r * p + col].abs().total_cmp(&a[s * p + col].abs()))
            .unwrap_or(col);
        if piv != col {
            for c in 0..p {
                a.swap(col * p + c, piv * p + c);
            }
            z.swap(col, piv);
        }
        let d = a[col * p + col];
        for r in col + 1..p {
            let f = a[r * p + col] / d;
            for c in col..p {
                a[r * p + c] -= f * a[col * p + c];
            }
            z[r] -= f * z[col];
        }
    }
    for r in (0..p).rev() {
        let s: f64 = (r + 1..p).map(|c| a[r * p + c] * z[c]).sum();
        z[r] = (z[r] - s) / a[r * p + r];
    }
}

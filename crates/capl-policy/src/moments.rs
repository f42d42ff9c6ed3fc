//! The moments of a dataset that fit and cost a linear policy under a state-independent
//! constraint: with `N` the same at every sample, `Σ (N Ψ)ᵀ (N Ψ) = N ⊗ Σ φ φᵀ` for
//! `Ψ(x) = I_n ⊗ φ(x)ᵀ`, so one pass over the data (no projector per sample, no second pass)
//! gives the normal equations (eq 24) and `J`, `J2` (eqs 11, 14) of any policy.

use crate::error::{PolicyError, Result};
use crate::features::{LinearFeatures, PolicyFeatures};
use crate::metrics::Costs;
use crate::policy::{LinearPolicy, NormalEquations};

/// `Σ φ φᵀ`, `Σ u φᵀ`, `Σ u uᵀ` and the count of samples `(x, u)`, `φ = [x; 1]`: mergeable sums.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearMoments {
    n: usize,
    m: usize,
    count: usize,
    /// `m x m` row-major.
    zz: Vec<f64>,
    /// `n x m` row-major.
    uz: Vec<f64>,
    /// `n x n` row-major.
    uu: Vec<f64>,
    phi: Vec<f64>,
}

impl LinearMoments {
    /// Empty moments of `state_dim` states and `n` actions.
    pub fn new(state_dim: usize, n: usize) -> Self {
        let m = state_dim + 1;
        Self {
            n,
            m,
            count: 0,
            zz: vec![0.0; m * m],
            uz: vec![0.0; n * m],
            uu: vec![0.0; n * n],
            phi: vec![0.0; m],
        }
    }

    /// Samples added.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The sums, row-major: `Σ φ φᵀ` (`m x m`, `m` = state length + 1), `Σ u φᵀ` (`n x m`),
    /// `Σ u uᵀ` (`n x n`).
    pub fn sums(&self) -> (&[f64], &[f64], &[f64]) {
        (&self.zz, &self.uz, &self.uu)
    }

    /// Moments from stored [`sums`](Self::sums) of `count` samples.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for arrays that do not fit the sizes,
    /// [`PolicyError::NonFinite`] for a NaN or infinite sum.
    pub fn from_sums(
        state_dim: usize,
        n: usize,
        count: usize,
        zz: Vec<f64>,
        uz: Vec<f64>,
        uu: Vec<f64>,
    ) -> Result<Self> {
        let mut out = Self::new(state_dim, n);
        let m = out.m;
        for (what, len, want) in [
            ("Σ φ φᵀ of stored moments", zz.len(), m * m),
            ("Σ u φᵀ of stored moments", uz.len(), n * m),
            ("Σ u uᵀ of stored moments", uu.len(), n * n),
        ] {
            if len != want {
                return Err(PolicyError::DimensionMismatch {
                    what,
                    expected: want,
                    found: len,
                });
            }
        }
        if let Some((index, &value)) = zz
            .iter()
            .chain(&uz)
            .chain(&uu)
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            return Err(PolicyError::NonFinite {
                what: "stored moments",
                index,
                value,
            });
        }
        (out.zz, out.uz, out.uu, out.count) = (zz, uz, uu, count);
        Ok(out)
    }

    /// Adds one sample (lengths as given to [`new`](Self::new)).
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`].
    pub fn push(&mut self, x: &[f64], u: &[f64]) -> Result<()> {
        let (n, m) = (self.n, self.m);
        if x.len() + 1 != m || u.len() != n {
            return Err(PolicyError::DimensionMismatch {
                what: "sample (state, action) lengths against the moments",
                expected: (m - 1) + n,
                found: x.len() + u.len(),
            });
        }
        self.phi[..m - 1].copy_from_slice(x);
        self.phi[m - 1] = 1.0;
        let phi = &self.phi;
        for a in 0..m {
            let za = phi[a];
            for (g, &zb) in self.zz[a * m..(a + 1) * m].iter_mut().zip(phi) {
                *g += za * zb;
            }
        }
        for i in 0..n {
            let ui = u[i];
            for (g, &zb) in self.uz[i * m..(i + 1) * m].iter_mut().zip(phi) {
                *g += ui * zb;
            }
            for (g, &uj) in self.uu[i * n..(i + 1) * n].iter_mut().zip(u) {
                *g += ui * uj;
            }
        }
        self.count += 1;
        Ok(())
    }

    /// Adds the samples of a block: states `xs` and actions `us`, one sample after the other
    /// (`state_dim` and `n` values each): the sums of [`Self::push`] on each sample in turn,
    /// to rounding, from three matrix products over the block (`Σ x xᵀ`, `Σ u xᵀ`, `Σ u uᵀ`,
    /// their symmetric ones taken on and above the diagonal).
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] when the lengths do not make whole samples of the
    /// same count.
    pub fn push_block(&mut self, xs: &[f64], us: &[f64]) -> Result<()> {
        use capl_linalg::faer::linalg::matmul::matmul;
        use capl_linalg::faer::{Accum, Mat, MatRef, Par};
        let (n, m) = (self.n, self.m);
        let d = m - 1;
        let len = xs.len().checked_div(d).unwrap_or(us.len() / n.max(1));
        if xs.len() != len * d || us.len() != len * n {
            return Err(PolicyError::DimensionMismatch {
                what: "block of (state, action) samples against the moments",
                expected: len * (d + n),
                found: xs.len() + us.len(),
            });
        }
        if len == 0 {
            return Ok(());
        }
        let x = MatRef::from_column_major_slice(xs, d, len);
        let u = MatRef::from_column_major_slice(us, n, len);
        let (mut xx, mut ux, mut uu) = (Mat::zeros(d, d), Mat::zeros(n, d), Mat::zeros(n, n));
        matmul(xx.as_mut(), Accum::Replace, x, x.transpose(), 1.0, Par::Seq);
        matmul(ux.as_mut(), Accum::Replace, u, x.transpose(), 1.0, Par::Seq);
        matmul(uu.as_mut(), Accum::Replace, u, u.transpose(), 1.0, Par::Seq);
        capl_linalg::clear_upper_simd_state();
        let (mut sx, mut su) = (vec![0.0; d], vec![0.0; n]);
        for k in 0..len {
            for (s, &v) in sx.iter_mut().zip(&xs[k * d..(k + 1) * d]) {
                *s += v;
            }
            for (s, &v) in su.iter_mut().zip(&us[k * n..(k + 1) * n]) {
                *s += v;
            }
        }
        for a in 0..d {
            for b in a..d {
                self.zz[a * m + b] += xx[(a, b)];
            }
            self.zz[a * m + d] += sx[a];
        }
        self.zz[d * m + d] += len as f64;
        for i in 0..n {
            for b in 0..d {
                self.uz[i * m + b] += ux[(i, b)];
            }
            self.uz[i * m + d] += su[i];
            for j in i..n {
                self.uu[i * n + j] += uu[(i, j)];
            }
        }
        mirror_upper(&mut self.zz, m);
        mirror_upper(&mut self.uu, n);
        self.count += len;
        Ok(())
    }

    /// Adds `other`'s sums.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for other sizes.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        if (other.n, other.m) != (self.n, self.m) {
            return Err(PolicyError::DimensionMismatch {
                what: "sizes of merged moments",
                expected: self.n * self.m,
                found: other.n * other.m,
            });
        }
        for (a, b) in [
            (&mut self.zz, &other.zz),
            (&mut self.uz, &other.uz),
            (&mut self.uu, &other.uu),
        ] {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
        self.count += other.count;
        Ok(())
    }

    fn check_projector(&self, nproj: &[f64]) -> Result<()> {
        if nproj.len() != self.n * self.n {
            return Err(PolicyError::DimensionMismatch {
                what: "null-space projector (n x n) against the moments",
                expected: self.n * self.n,
                found: nproj.len(),
            });
        }
        Ok(())
    }

    /// The normal equations of [`LinearPolicy::fit`] with [`LinearFeatures`] (with bias) on
    /// these samples, all under the projector `nproj` (`n x n` row-major): `G = N ⊗ Σ φ φᵀ`,
    /// `r = vec(N Σ u φᵀ)`.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`], [`PolicyError::NonFinite`].
    pub fn normal_equations(&self, nproj: &[f64]) -> Result<NormalEquations> {
        self.check_projector(nproj)?;
        let (n, m) = (self.n, self.m);
        let p = n * m;
        let mut g = vec![0.0; p * p];
        let mut r = vec![0.0; p];
        for i in 0..n {
            for j in 0..n {
                let nij = nproj[i * n + j];
                for a in 0..m {
                    let row = &mut g[(i * m + a) * p + j * m..(i * m + a) * p + (j + 1) * m];
                    for (x, &z) in row.iter_mut().zip(&self.zz[a * m..(a + 1) * m]) {
                        *x = nij * z;
                    }
                }
            }
            for a in 0..m {
                r[i * m + a] = (0..n).map(|j| nproj[i * n + j] * self.uz[j * m + a]).sum();
            }
        }
        NormalEquations::from_parts(p, g, r, self.count * n)
    }

    /// `J` and `J2` (means, eqs 11, 14) of `policy` on these samples under the projector
    /// `nproj` and the constant task action `task` (`A⁺ b`, zero without a task), and
    /// `J1 = J - J2` (Lemma 1), from the moments: `Σ ‖N (u - π)‖² = tr(N E)` with the residual
    /// moments `E = Σ (u - W φ)(u - W φ)ᵀ`.
    ///
    /// # Errors
    /// [`PolicyError::Empty`] without samples, [`PolicyError::DimensionMismatch`].
    pub fn costs(
        &self,
        policy: &LinearPolicy<LinearFeatures>,
        nproj: &[f64],
        task: &[f64],
    ) -> Result<Costs> {
        self.check_projector(nproj)?;
        let (n, m) = (self.n, self.m);
        let f = policy.features();
        if f.action_dim() != n || f.phi_len() != m || task.len() != n {
            return Err(PolicyError::DimensionMismatch {
                what: "policy (with bias) and task action against the moments",
                expected: n * m,
                found: f.action_dim() * f.phi_len(),
            });
        }
        if self.count == 0 {
            return Err(PolicyError::Empty { what: "costs" });
        }
        let w = policy.parameters();
        let wrow = |i: usize| &w[i * m..(i + 1) * m];
        // W Σ φ φᵀ (n x m); Σ u_i (W φ)_j and Σ (W φ)_i (W φ)_j (n x n).
        let wz: Vec<f64> = (0..n * m)
            .map(|k| {
                (0..m)
                    .map(|a| wrow(k / m)[a] * self.zz[a * m + k % m])
                    .sum()
            })
            .collect();
        let uw: Vec<f64> = (0..n * n)
            .map(|k| {
                (0..m)
                    .map(|a| self.uz[(k / n) * m + a] * wrow(k % n)[a])
                    .sum()
            })
            .collect();
        let ww: Vec<f64> = (0..n * n)
            .map(|k| (0..m).map(|b| wz[(k / n) * m + b] * wrow(k % n)[b]).sum())
            .collect();
        let t = self.count as f64;
        let tr = |a: &[f64]| (0..n).map(|i| a[i * n + i]).sum::<f64>();
        // tr(N X) for symmetric N.
        let tr_n = |x: &[f64]| (0..n * n).map(|k| nproj[k] * x[k]).sum::<f64>();
        // J2 = tr(N E), E = Σ (u - Wφ)(u - Wφ)ᵀ.
        let e: Vec<f64> = (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                self.uu[k] - uw[k] - uw[j * n + i] + ww[k]
            })
            .collect();
        let j2 = tr_n(&e);
        // J = Σ ‖u - t - N W φ‖² = Σ ‖u - t‖² - 2 Σ (u - t)ᵀ N W φ + tr(N Σ WφφᵀWᵀ)
        // (N² = N).
        let sum_u: Vec<f64> = (0..n).map(|i| self.uz[i * m + m - 1]).collect();
        let sum_wz: Vec<f64> = (0..n).map(|i| wz[i * m + m - 1]).collect();
        let ut: f64 = (0..n)
            .map(|i| task[i] * task[i] * t - 2.0 * task[i] * sum_u[i])
            .sum();
        let t_n_wz: f64 = (0..n)
            .map(|i| task[i] * (0..n).map(|k| nproj[i * n + k] * sum_wz[k]).sum::<f64>())
            .sum();
        // Σ uᵀ N W φ = tr(N Σ (Wφ) uᵀ) = Σ_ij N_ij uw[j][i].
        let u_n_wz: f64 = (0..n * n).map(|k| nproj[k] * uw[(k % n) * n + k / n]).sum();
        let j = tr(&self.uu) + ut - 2.0 * (u_n_wz - t_n_wz) + tr_n(&ww);
        Ok(Costs {
            j: j / t,
            j1: (j - j2) / t,
            j2: j2 / t,
        })
    }
}

/// Copies the part above the diagonal of the `m x m` row-major `g` below it.
fn mirror_upper(g: &mut [f64], m: usize) {
    for a in 0..m {
        for b in a + 1..m {
            g[b * m + a] = g[a * m + b];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FitOptions;
    use proptest::prelude::*;

    proptest! {
        /// A block's sums are those of its samples pushed one by one (to rounding), on top of
        /// sums already held, and stay symmetric.
        #[test]
        fn a_block_pushes_as_its_samples_do(
            d in 0usize..8,
            n in 1usize..8,
            before in 0usize..5,
            len in 0usize..40,
            seed in any::<u64>(),
        ) {
            let mut state = seed | 1;
            let mut rnd = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
            };
            let xs: Vec<f64> = (0..(before + len) * d).map(|_| rnd()).collect();
            let us: Vec<f64> = (0..(before + len) * n).map(|_| rnd()).collect();
            let (mut one, mut block) = (LinearMoments::new(d, n), LinearMoments::new(d, n));
            for k in 0..before + len {
                one.push(&xs[k * d..(k + 1) * d], &us[k * n..(k + 1) * n]).unwrap();
                if k < before {
                    block.push(&xs[k * d..(k + 1) * d], &us[k * n..(k + 1) * n]).unwrap();
                }
            }
            block.push_block(&xs[before * d..], &us[before * n..]).unwrap();
            prop_assert_eq!(one.count(), block.count());
            let (a, b) = (one.sums(), block.sums());
            for (p, q) in [(a.0, b.0), (a.1, b.1), (a.2, b.2)] {
                for (x, y) in p.iter().zip(q) {
                    prop_assert!((x - y).abs() <= 1e-12 * (before + len + 1) as f64 * 4.0, "{} vs {}", x, y);
                }
            }
            let m = d + 1;
            for i in 0..m {
                for j in 0..m {
                    prop_assert_eq!(b.0[i * m + j].to_bits(), b.0[j * m + i].to_bits());
                }
            }
            // Lengths that do not make whole samples of one count are refused.
            let x = vec![0.5; d + 1];
            prop_assert!(block.push_block(&x, &vec![0.5; n]).is_err());
        }
    }
    use crate::metrics::costs;
    use crate::projected::ProjectedSamples;
    use capl_constraint::{Constant, ConstraintModel, EstimationOptions, Samples};
    use capl_linalg::faer::Mat;

    /// The moments' normal equations and costs are the per-sample ones, on several sizes,
    /// constraint counts and seeds, with and without a task.
    #[test]
    fn moments_give_the_per_sample_normal_equations_and_costs() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for (n, s, t, task) in [(2, 1, 50, false), (4, 2, 300, true), (7, 3, 200, false)] {
            let x = Mat::from_fn(n, t, |_, _| rnd());
            let u = Mat::from_fn(n, t, |_, _| rnd() + if task { 0.3 } else { 0.0 });
            let samples = Samples::new(x.as_ref(), u.as_ref()).unwrap();
            let reg = if task {
                Constant::with_constant_task(n)
            } else {
                Constant::new(n)
            };
            let c = ConstraintModel::fit(reg, &[samples], EstimationOptions::with_constraints(s))
                .unwrap();
            let mut ws = c.workspace();
            c.evaluate(&mut ws, &vec![0.0; n]).unwrap();
            let mut np = vec![0.0; n * n];
            ws.null_space_projector(&mut np);
            let mut ta = vec![0.0; n];
            ws.task_action(&mut ta);
            let mut mo = LinearMoments::new(n, n);
            let mut other = LinearMoments::new(n, n);
            for k in 0..t {
                let xk: Vec<f64> = (0..n).map(|i| x[(i, k)]).collect();
                let uk: Vec<f64> = (0..n).map(|i| u[(i, k)]).collect();
                if k % 3 == 0 { &mut other } else { &mut mo }
                    .push(&xk, &uk)
                    .unwrap();
            }
            mo.merge(&other).unwrap();
            assert_eq!(mo.count(), t);
            let base = LinearFeatures::new(n, n, true);
            let proj = ProjectedSamples::from_constraint(&c, &samples).unwrap();
            let direct =
                LinearPolicy::normal_equations(&base, std::slice::from_ref(&proj)).unwrap();
            let from = mo.normal_equations(&np).unwrap();
            let p = n * (n + 1);
            let scale = direct.g().iter().fold(1.0f64, |a, v| a.max(v.abs()));
            for a in 0..p {
                for b in a..p {
                    let (x, y) = (direct.g()[a * p + b], from.g()[a * p + b]);
                    assert!((x - y).abs() <= 1e-12 * scale, "G[{a},{b}]: {x} vs {y}");
                }
                let (x, y) = (direct.r()[a], from.r()[a]);
                assert!((x - y).abs() <= 1e-12 * scale, "r[{a}]: {x} vs {y}");
            }
            assert_eq!(direct.rows(), from.rows());
            let policy = LinearPolicy::fit(base, &[proj], FitOptions::default()).unwrap();
            let a = costs(&c, &policy, &samples).unwrap();
            let b = mo.costs(&policy, &np, &ta).unwrap();
            for (x, y) in [(a.j, b.j), (a.j1, b.j1), (a.j2, b.j2)] {
                assert!((x - y).abs() <= 1e-10 * a.j.max(1e-12), "{a:?} vs {b:?}");
            }
        }
    }
}

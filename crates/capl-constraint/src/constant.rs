//! The closed form of a constant constraint in a small action space: `Φ_A = I_n`, `Φ_b` empty or
//! `[1]` ([`RegressorForm::Identity`], e.g. [`Constant`](crate::Constant)), `n ≤ 3` — e.g. one constraint per trajectory of the 2-D comparison
//! protocol, forty estimates per dataset.
//!
//! With `Φ_A = I` the normalisation is `Q_a = I` (eq 20) and the statistics (eq 21) reduce to the
//! action moments `ū = mean u` and `M = mean u uᵀ`. Without a task the GEVP (eqs 18-20) is the
//! eigenproblem of `M`; with the constant task `h = [u; -1]`, eliminating the `w_b` block (the
//! Schur complement of `R_ff = 1`) leaves the eigenproblem of the covariance `C = M - ū ūᵀ`, and
//! each constraint's task is `w_b = w_A ū` (`A ū = b`: the mean action is the task's). The
//! eigenvectors of `M` or `C` are the rows of `w_A` with unit norm (`w_A Q_a w_Aᵀ = I`), the
//! eigenvalues those of the general solver.
//!
//! This is exactly what [`ConstraintModel::from_statistics`] computes for these regressors
//! (property-tested against it), with fixed-size storage and no allocation beyond the result.

use capl_linalg::faer::Mat;
use capl_linalg::nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen};
use capl_linalg::{LinalgError, RankTolerance};
use rayon::prelude::*;

use crate::error::{ConstraintError, Result};
use crate::model::{ConstraintModel, EstimationOptions, Spectrum};
use crate::regressor::{ConstraintRegressor, RegressorForm};
use crate::samples::Samples;
use crate::statistics::check_dims;

/// Eigenvalues (ascending), eigenvectors (matching columns) and the mean action.
struct Solution<const N: usize> {
    eigenvalues: Vec<f64>,
    vectors: SMatrix<f64, N, N>,
    mean: SVector<f64, N>,
}

/// Largest action dimension of the fixed-size path.
const MAX_N: usize = 3;

/// Total samples below which [`fit_each`] runs on the calling thread (a thread hand-off costs
/// more than these estimates).
const SEQUENTIAL_SAMPLES: usize = 1 << 16;

/// Running action moments.
struct Moments<const N: usize> {
    t: usize,
    sum: SVector<f64, N>,
    outer: SMatrix<f64, N, N>,
    first: SVector<f64, N>,
    all_equal: bool,
}

impl<const N: usize> Moments<N> {
    fn new() -> Self {
        Self {
            t: 0,
            sum: SVector::zeros(),
            outer: SMatrix::zeros(),
            first: SVector::zeros(),
            all_equal: true,
        }
    }

    fn push(&mut self, s: &Samples<'_>) {
        let um = s.u();
        // The layout is checked once: contiguous columns (the usual case) load as slices.
        match um.try_as_col_major() {
            Some(c) => self.push_with(s.len(), |t| {
                SVector::<f64, N>::from_column_slice(c.col(t).as_slice())
            }),
            None => self.push_with(s.len(), |t| SVector::<f64, N>::from_fn(|i, _| um[(i, t)])),
        }
    }

    /// [`push`](Self::push) of `len` actions, action `t` from `at(t)`.
    #[inline(always)]
    fn push_with(&mut self, len: usize, at: impl Fn(usize) -> SVector<f64, N>) {
        if len == 0 {
            return;
        }
        let first = at(0);
        if self.t == 0 {
            self.first = first;
        }
        let mut equal = self.all_equal && first == self.first;
        // Two interleaved accumulators: the sums are latency-bound otherwise.
        let (mut s0, mut s1) = (SVector::<f64, N>::zeros(), SVector::<f64, N>::zeros());
        let (mut o0, mut o1) = (SMatrix::<f64, N, N>::zeros(), SMatrix::<f64, N, N>::zeros());
        let mut t = 0;
        while t + 1 < len {
            let (u0, u1) = (at(t), at(t + 1));
            equal = equal && u0 == first && u1 == first;
            s0 += u0;
            s1 += u1;
            o0 += u0 * u0.transpose();
            o1 += u1 * u1.transpose();
            t += 2;
        }
        if t < len {
            let u0 = at(t);
            equal = equal && u0 == first;
            s0 += u0;
            o0 += u0 * u0.transpose();
        }
        self.all_equal = equal;
        self.t += len;
        self.sum += s0 + s1;
        self.outer += o0 + o1;
    }

    /// The eigen-solution: eigenvalues ascending, the matching eigenvectors (columns) and the
    /// mean action.
    fn solve(&self, task: bool) -> Result<Solution<N>> {
        let tf = self.t as f64;
        let mean = self.sum / tf;
        let mut c = self.outer / tf;
        if task {
            c -= mean * mean.transpose();
        }
        let scale = c.amax();
        let scale = if scale > 0.0 { scale } else { 1.0 };
        c /= scale;
        let (values, vectors) = symmetric_eigen::<N>(&c)?;
        let mut order: [usize; N] = std::array::from_fn(|i| i);
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        let eigenvalues: Vec<f64> = order.iter().map(|&k| values[k] * scale).collect();
        if eigenvalues.iter().any(|l| !l.is_finite()) {
            return Err(LinalgError::NoConvergence {
                what: "eigendecomposition of the action moments",
            }
            .into());
        }
        Ok(Solution {
            eigenvalues,
            vectors: SMatrix::from_fn(|i, r| vectors[(i, order[r])]),
            mean,
        })
    }

    /// The checks of `SampleStatistics::ensure_informative`, in the same order.
    fn ensure_informative(&self, unknowns: usize) -> Result<()> {
        if self.t == 0 {
            return Err(ConstraintError::Empty {
                what: "constraint estimation",
            });
        }
        if self.t < unknowns {
            return Err(ConstraintError::TooFewSamples {
                what: "constraint estimation",
                samples: self.t,
                minimum: unknowns,
            });
        }
        // Σ ‖u‖² = trace Σ u uᵀ.
        if self.outer.trace() == 0.0 {
            return Err(ConstraintError::ZeroActions { samples: self.t });
        }
        if self.all_equal {
            return Err(ConstraintError::ConstantActions { samples: self.t });
        }
        Ok(())
    }

    fn merge(&mut self, other: &Self) {
        if other.t == 0 {
            return;
        }
        if self.t == 0 {
            self.first = other.first;
            self.all_equal = other.all_equal;
        } else {
            self.all_equal = self.all_equal && other.all_equal && self.first == other.first;
        }
        self.t += other.t;
        self.sum += other.sum;
        self.outer += other.outer;
    }
}

/// Eigenvalues and column eigenvectors of the symmetric `c` (nalgebra's fixed-size solver, which
/// needs concrete sizes).
fn symmetric_eigen<const N: usize>(
    c: &SMatrix<f64, N, N>,
) -> Result<(SVector<f64, N>, SMatrix<f64, N, N>)> {
    let out = match N {
        1 => Some((
            SVector::from_fn(|_, _| c[(0, 0)]),
            SMatrix::from_fn(|_, _| 1.0),
        )),
        2 => {
            let (values, vectors) = jacobi_2x2(c[(0, 0)], c[(0, 1)], c[(1, 1)]);
            Some((
                SVector::from_fn(|i, _| values[i]),
                SMatrix::from_fn(|i, j| vectors[i][j]),
            ))
        }
        3 => SymmetricEigen::try_new(Matrix3::from_fn(|i, j| c[(i, j)]), f64::EPSILON, 10_000).map(
            |e| {
                (
                    SVector::from_fn(|i, _| e.eigenvalues[i]),
                    SMatrix::from_fn(|i, j| e.eigenvectors[(i, j)]),
                )
            },
        ),
        _ => None,
    };
    out.ok_or_else(|| {
        LinalgError::NoConvergence {
            what: "eigendecomposition of the action moments",
        }
        .into()
    })
}

/// Eigen-decomposition of the symmetric `[[a, b], [b, d]]` by one Jacobi rotation (Golub and
/// Van Loan, *Matrix Computations*, §8.5.2): `θ = (d - a) / 2b`, `t = sign θ / (|θ| + √(θ² + 1))`
/// (the smaller rotation, accurate for any `θ`), `c = 1 / √(t² + 1)`, `s = t c`; eigenvalues
/// `a - t b`, `d + t b` with eigenvectors (columns) `[c, -s]`, `[s, c]`. Orthonormal to
/// rounding and with residuals of a few ulps of `‖C‖`, as the iterative solver, without
/// its tridiagonalisation. Returns `(eigenvalues, rows of the eigenvector matrix)`.
fn jacobi_2x2(a: f64, b: f64, d: f64) -> ([f64; 2], [[f64; 2]; 2]) {
    if b == 0.0 {
        return ([a, d], [[1.0, 0.0], [0.0, 1.0]]);
    }
    let theta = (d - a) / (2.0 * b);
    // For |θ| > 1e150, θ² would overflow: t = 1 / 2θ to rounding.
    let t = if theta.abs() > 1e150 {
        0.5 / theta
    } else {
        theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
    };
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    ([a - t * b, d + t * b], [[c, s], [-s, c]])
}

/// Whether the general solver would keep every direction of `Q_a = I` and accept the
/// tolerances: only then is this path the same computation.
fn applies(n: usize, opts: &EstimationOptions) -> bool {
    let within = |t: RankTolerance, max: f64| match t {
        RankTolerance::Default => true,
        RankTolerance::Relative(v) | RankTolerance::Absolute(v) => {
            v.is_finite() && (0.0..=max).contains(&v)
        }
    };
    (1..=MAX_N).contains(&n) && within(opts.excitation, 0.5) && within(opts.tolerance, 0.5)
}

/// `(n, task)` when `regressor` states [`RegressorForm::Identity`] with the sizes that form
/// implies and this path applies to `opts`.
fn identity_form<R: ConstraintRegressor>(
    regressor: &R,
    opts: &EstimationOptions,
) -> Option<(usize, bool)> {
    let RegressorForm::Identity { task } = regressor.form() else {
        return None;
    };
    let n = regressor.action_dim();
    let sized = regressor.w_a() == n && regressor.w_b() == usize::from(task);
    (sized && applies(n, opts)).then_some((n, task))
}

fn fit_n<const N: usize, R: ConstraintRegressor>(
    regressor: R,
    demos: &[Samples<'_>],
    opts: EstimationOptions,
    task: bool,
) -> Result<ConstraintModel<R>> {
    if demos.is_empty() {
        return Err(ConstraintError::Empty {
            what: "demonstrations",
        });
    }
    let mut m = Moments::<N>::new();
    for (i, d) in demos.iter().enumerate() {
        check_dims(&regressor, d).map_err(|e| e.in_demonstration(i))?;
        let mut part = Moments::<N>::new();
        part.push(d);
        m.merge(&part);
    }
    finish(regressor, &m, opts, task)
}

fn finish<const N: usize, R: ConstraintRegressor>(
    regressor: R,
    m: &Moments<N>,
    opts: EstimationOptions,
    task: bool,
) -> Result<ConstraintModel<R>> {
    ConstraintModel::<R>::check_gap_ratio(&opts)?;
    m.ensure_informative(N + usize::from(task))?;
    let Solution {
        eigenvalues,
        vectors,
        mean,
    } = m.solve(task)?;
    // Φ_A = I: Q_a = I (tr n), unit eigenvectors, tr R_A = mean ‖u‖².
    let spectrum = Spectrum {
        w_norm_sq: vec![1.0; eigenvalues.len()],
        eigenvalues,
        tr_q: N as f64,
        tr_r: m.outer.trace() / m.t as f64,
        dropped_rank: 0,
        identities: 0,
        identity_response: Vec::new(),
        identities_unknown: false,
        samples: m.t,
    };
    ConstraintModel::from_eigen(regressor, spectrum, opts, |s| {
        (
            Mat::from_fn(s, N, |r, j| vectors[(j, r)]),
            Mat::from_fn(s, usize::from(task), |r, _| vectors.column(r).dot(&mean)),
        )
    })
}

/// [`ConstraintModel::fit`] for a regressor of [`RegressorForm::Identity`] with `n ≤ 3`; the regressor back
/// when the fixed-size path does not apply.
pub(crate) fn fit<R: ConstraintRegressor>(
    regressor: R,
    demos: &[Samples<'_>],
    opts: EstimationOptions,
) -> std::result::Result<Result<ConstraintModel<R>>, R> {
    match identity_form(&regressor, &opts) {
        Some((n, task)) => Ok(fit_sized(regressor, demos, opts, n, task)),
        None => Err(regressor),
    }
}

/// [`fit_n`] at the run-time size `n` (1 to [`MAX_N`]).
fn fit_sized<R: ConstraintRegressor>(
    regressor: R,
    demos: &[Samples<'_>],
    opts: EstimationOptions,
    n: usize,
    task: bool,
) -> Result<ConstraintModel<R>> {
    match n {
        1 => fit_n::<1, R>(regressor, demos, opts, task),
        2 => fit_n::<2, R>(regressor, demos, opts, task),
        _ => fit_n::<3, R>(regressor, demos, opts, task),
    }
}

/// [`ConstraintModel::fit_each`] for a regressor of [`RegressorForm::Identity`] with `n ≤ 3`; `None` when the
/// fixed-size path does not apply.
pub(crate) fn fit_each<R: ConstraintRegressor + Clone>(
    regressor: &R,
    demos: &[Samples<'_>],
    opts: EstimationOptions,
) -> Option<Result<Vec<ConstraintModel<R>>>> {
    let (n, task) = identity_form(regressor, &opts)?;
    let one = |(i, d): (usize, &Samples<'_>)| -> Result<ConstraintModel<R>> {
        let r = fit_sized(regressor.clone(), std::slice::from_ref(d), opts, n, task);
        r.map_err(|e| match e {
            // `fit_n` already names demonstration 0 of the one-element slice.
            ConstraintError::Demonstration { source, .. } => (*source).in_demonstration(i),
            other => other.in_demonstration(i),
        })
    };
    let total: usize = demos.iter().map(Samples::len).sum();
    Some(if total < SEQUENTIAL_SAMPLES {
        demos.iter().enumerate().map(one).collect()
    } else {
        demos.par_iter().enumerate().map(one).collect()
    })
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::regressor::Constant;
    use crate::statistics::SampleStatistics;

    proptest! {
        #[test]
        fn jacobi_2x2_is_an_accurate_eigendecomposition(
            a in -1.0f64..1.0,
            b in prop::sample::select(vec![0.0, 1e-300, 1e-160, 1e-12, 0.3, -0.7, 1.0]),
            d in -1.0f64..1.0,
            equal in any::<bool>(),
        ) {
            let d = if equal { a } else { d };
            let (l, v) = jacobi_2x2(a, b, d);
            let norm = a.abs().max(b.abs()).max(d.abs());
            let c = [[a, b], [b, d]];
            for k in 0..2 {
                let col = [v[0][k], v[1][k]];
                prop_assert!((col[0].hypot(col[1]) - 1.0).abs() < 4.0 * f64::EPSILON);
                for i in 0..2 {
                    let r = c[i][0] * col[0] + c[i][1] * col[1] - l[k] * col[i];
                    prop_assert!(r.abs() <= 8.0 * f64::EPSILON * norm, "residual {r}");
                }
            }
            prop_assert!((v[0][0] * v[0][1] + v[1][0] * v[1][1]).abs() < 4.0 * f64::EPSILON);
            let e = SymmetricEigen::new(capl_linalg::nalgebra::Matrix2::new(a, b, b, d));
            let (mut want, mut got) = ([e.eigenvalues[0], e.eigenvalues[1]], l);
            want.sort_by(f64::total_cmp);
            got.sort_by(f64::total_cmp);
            for k in 0..2 {
                prop_assert!((want[k] - got[k]).abs() <= 8.0 * f64::EPSILON * norm);
            }
        }
    }

    fn general(
        reg: &Constant,
        demos: &[Samples<'_>],
        opts: EstimationOptions,
    ) -> Result<ConstraintModel<Constant>> {
        let mut stats = SampleStatistics::new(reg)?;
        for d in demos {
            stats.merge(&SampleStatistics::from_samples(reg, d)?)?;
        }
        ConstraintModel::from_statistics(reg.clone(), &stats, opts)
    }

    /// A regressor that states `Identity` with sizes that form does not have.
    struct Misstated(Constant);

    impl ConstraintRegressor for Misstated {
        type Workspace = ();
        fn name(&self) -> std::borrow::Cow<'static, str> {
            self.0.name()
        }
        fn state_dim(&self) -> Option<usize> {
            self.0.state_dim()
        }
        fn action_dim(&self) -> usize {
            self.0.action_dim()
        }
        fn w_a(&self) -> usize {
            self.0.w_a()
        }
        fn w_b(&self) -> usize {
            self.0.w_b()
        }
        fn workspace(&self) {}
        fn form(&self) -> RegressorForm {
            RegressorForm::Identity { task: true }
        }
        fn evaluate(
            &self,
            ws: &mut (),
            x: &[f64],
            phi_a: capl_linalg::faer::MatMut<'_, f64>,
            phi_b: &mut [f64],
        ) -> Result<()> {
            self.0.evaluate(ws, x, phi_a, phi_b)
        }
    }

    /// The fixed-size path is taken for what `Identity` states and nothing else: a stated form
    /// whose sizes disagree (`w_b = 0` with `task: true`), or `n` beyond the fixed sizes, goes
    /// the general way.
    #[test]
    fn the_fixed_size_path_checks_the_stated_form() {
        let opts = EstimationOptions::default();
        assert_eq!(identity_form(&Constant::new(2), &opts), Some((2, false)));
        assert_eq!(
            identity_form(&Constant::with_constant_task(3), &opts),
            Some((3, true))
        );
        assert_eq!(identity_form(&Constant::new(4), &opts), None);
        assert_eq!(identity_form(&Misstated(Constant::new(2)), &opts), None);
    }

    fn assert_same(fast: &ConstraintModel<Constant>, slow: &ConstraintModel<Constant>) {
        assert_eq!(fast.s(), slow.s());
        let (lf, ls) = (fast.eigenvalues(), slow.eigenvalues());
        assert_eq!(lf.len(), ls.len());
        let top = ls.iter().fold(0.0f64, |m, l| m.max(l.abs()));
        for (a, b) in lf.iter().zip(ls) {
            assert!((a - b).abs() <= 1e-10 * top, "eigenvalues {lf:?} vs {ls:?}");
        }
        for (wf, ws) in [(fast.w_a(), slow.w_a()), (fast.w_b(), slow.w_b())] {
            assert_eq!((wf.nrows(), wf.ncols()), (ws.nrows(), ws.ncols()));
            for i in 0..wf.nrows() {
                for j in 0..wf.ncols() {
                    assert!(
                        (wf[(i, j)] - ws[(i, j)]).abs() < 1e-8,
                        "w[{i},{j}] {} vs {}",
                        wf[(i, j)],
                        ws[(i, j)]
                    );
                }
            }
        }
        assert_eq!(fast.diagnosis().samples, slow.diagnosis().samples);
        assert_eq!(fast.diagnosis().dropped_rank, slow.diagnosis().dropped_rank);
    }

    /// Actions spread mostly along the first `n - 1` axes of a rotated frame, with an offset.
    fn data(n: usize, t: usize, seed: &[f64]) -> Mat<f64> {
        Mat::from_fn(n, t, |i, k| {
            let a = seed[i % seed.len()];
            let phase = k as f64 * 0.37 + a * 5.0;
            (phase * (i + 1) as f64).sin() * (3.0 - i as f64) + a + 0.1 * (k as f64 * a).cos()
        })
    }

    proptest! {
        #[test]
        fn fixed_size_path_equals_the_general_gevp(
            n in 1usize..=3,
            task in any::<bool>(),
            t in 8usize..200,
            demos in 1usize..4,
            seed in proptest::collection::vec(-2.0f64..2.0, 3),
        ) {
            let reg = if task { Constant::with_constant_task(n) } else { Constant::new(n) };
            let us: Vec<Mat<f64>> = (0..demos)
                .map(|d| {
                    let s: Vec<f64> = seed.iter().map(|v| v + d as f64 * 0.31).collect();
                    data(n, t, &s)
                })
                .collect();
            let xs: Vec<Mat<f64>> = us.iter().map(|u| Mat::zeros(1, u.ncols())).collect();
            let samples: Vec<Samples<'_>> = xs
                .iter()
                .zip(&us)
                .map(|(x, u)| Samples::new(x.as_ref(), u.as_ref()).unwrap())
                .collect();
            let opts = EstimationOptions::with_constraints(1);
            let fast = ConstraintModel::fit(reg.clone(), &samples, opts).unwrap();
            let slow = general(&reg, &samples, opts).unwrap();
            assert_same(&fast, &slow);
            let each = ConstraintModel::fit_each(&reg, &samples, opts).unwrap();
            for (f, s) in each.iter().zip(&samples) {
                assert_same(f, &general(&reg, std::slice::from_ref(s), opts).unwrap());
            }
        }
    }

    fn err_kind(e: &ConstraintError) -> String {
        format!("{e}")
    }

    #[test]
    fn bad_input_gives_the_general_errors() {
        let x = Mat::<f64>::zeros(1, 20);
        let zero = Mat::<f64>::zeros(2, 20);
        let constant = Mat::<f64>::from_fn(2, 20, |i, _| 1.0 + i as f64);
        let short_x = Mat::<f64>::zeros(1, 2);
        let short = Mat::<f64>::from_fn(2, 2, |i, k| (i + k) as f64);
        let cases = [
            (x.as_ref(), zero.as_ref()),
            (x.as_ref(), constant.as_ref()),
            (short_x.as_ref(), short.as_ref()),
        ];
        for task in [false, true] {
            let reg = if task {
                Constant::with_constant_task(2)
            } else {
                Constant::new(2)
            };
            for (xm, um) in cases {
                let s = [Samples::new(xm, um).unwrap()];
                let opts = EstimationOptions::with_constraints(1);
                let fast = ConstraintModel::fit(reg.clone(), &s, opts);
                let slow = general(&reg, &s, opts);
                match (fast, slow) {
                    (Err(a), Err(b)) => assert_eq!(err_kind(&a), err_kind(&b)),
                    (Ok(a), Ok(b)) => assert_same(&a, &b),
                    (a, b) => panic!("fast {:?} vs general {:?}", a.err(), b.err()),
                }
            }
        }
        // Errors name the failing demonstration; a wrong action length is refused.
        let good = Mat::<f64>::from_fn(2, 20, |i, k| ((i + 1) * k) as f64 * 0.1);
        let wide = Mat::<f64>::from_fn(3, 20, |i, k| (i * k) as f64);
        let s = [
            Samples::new(x.as_ref(), good.as_ref()).unwrap(),
            Samples::new(x.as_ref(), zero.as_ref()).unwrap(),
            Samples::new(x.as_ref(), wide.as_ref()).unwrap(),
        ];
        let opts = EstimationOptions::with_constraints(1);
        let e = ConstraintModel::fit_each(&Constant::new(2), &s, opts).unwrap_err();
        assert!(
            matches!(e, ConstraintError::Demonstration { index: 1, .. }),
            "{e}"
        );
        let e = ConstraintModel::fit(Constant::new(2), &s[..], opts).unwrap_err();
        assert!(
            matches!(e, ConstraintError::Demonstration { index: 2, .. }),
            "{e}"
        );
        let bad_gap = EstimationOptions {
            min_gap_ratio: f64::NAN,
            ..opts
        };
        assert!(matches!(
            ConstraintModel::fit(Constant::new(2), &s[..1], bad_gap),
            Err(ConstraintError::InvalidOption { .. })
        ));
    }
}

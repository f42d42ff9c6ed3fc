//! The constraint generalised eigenvalue problem (Lemma 2, eqs 18-20) and its `b = 0` special
//! case, the scaled SVD (end of §3.2).
//!
//! # Problem
//!
//! Minimise `θᵀ R θ` subject to `θᵀ Q θ = 1`, where `θ = [w_Aᵀ; w_bᵀ]` is one row of
//! `w = [w_A w_b]` (eq 17), `R = H Hᵀ / N` (eqs 18, 21) and `Q = blockdiag(Q_a, 0)` with
//! `Q_a = mean(Φ_A Φ_Aᵀ)` (eq 20). `Q` is singular by construction (the `w_b` block has no
//! normalisation), so a general QZ solver would return `w_b` infinite eigenvalues and is slow.
//!
//! The method (no QZ on the singular pencil) is documented on [`constraint_gevp`].

use faer::linalg::solvers::Solve;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, MatRef, Side};

use crate::check::{
    RankTolerance, ensure_finite, ensure_finite_result, ensure_shape, ensure_symmetric, max_abs,
};
use crate::error::{LinalgError, Result};
use crate::stats::ConstraintStatistics;

/// The solution of the constraint GEVP: every finite eigenpair, ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintEigen {
    /// Finite generalised eigenvalues, ascending (length `w_A - dropped_rank`). Each is the mean
    /// squared constraint residual of its eigenvector.
    pub eigenvalues: Vec<f64>,
    /// `d x r` matrix whose column `k` is `θ_k = [w_A row; w_b row]ᵀ` for `eigenvalues[k]`,
    /// `Q`-orthonormal.
    pub eigenvectors: Mat<f64>,
    /// Rows of `Φ_A`.
    pub w_a: usize,
    /// Length of `Φ_b`.
    pub w_b: usize,
    /// Regressor directions given no eigenpair: those of `Q_a` at or below the excitation
    /// tolerance (never excited by the data: redundant regressors or data without variety),
    /// and any identities left out by [`constraint_gevp_excluding`].
    pub dropped_rank: usize,
}

impl ConstraintEigen {
    /// The `s x w_A` parameter matrix `w_A` of eq 15 built from the `s` smallest eigenpairs
    /// (`s` is clamped to the number of eigenpairs).
    pub fn w_a_matrix(&self, s: usize) -> Mat<f64> {
        let s = s.min(self.eigenvalues.len());
        Mat::from_fn(s, self.w_a, |i, j| self.eigenvectors[(j, i)])
    }

    /// The `s x w_b` parameter matrix `w_b` of eq 16 built from the `s` smallest eigenpairs.
    pub fn w_b_matrix(&self, s: usize) -> Mat<f64> {
        let s = s.min(self.eigenvalues.len());
        Mat::from_fn(s, self.w_b, |i, j| self.eigenvectors[(self.w_a + j, i)])
    }
}

/// Basis of `range(Q_a)` scaled so that `cᵀ Q_a c = I`, plus an orthonormal basis of `null(Q_a)`.
struct QaBasis {
    /// `w_a x r`.
    c: Mat<f64>,
    /// `w_a x (w_a - r)`.
    f: Mat<f64>,
}

fn qa_basis(q_a: MatRef<'_, f64>, tol: RankTolerance, excluded: usize) -> Result<QaBasis> {
    let w_a = q_a.nrows();
    let max_diag = (0..w_a).map(|i| q_a[(i, i)]).fold(0.0f64, f64::max);
    if max_diag <= 0.0 {
        return Err(LinalgError::NoPositiveDirection { largest: max_diag });
    }
    // 1. Cholesky when Q_a is clearly definite and nothing is excluded: c = L⁻ᵀ.
    let llt = if excluded == 0 {
        q_a.llt(Side::Lower).ok()
    } else {
        None
    };
    if let Some(llt) = llt {
        let l = llt.L();
        let min_piv = (0..w_a)
            .map(|i| l[(i, i)] * l[(i, i)])
            .fold(f64::INFINITY, f64::min);
        if min_piv > tol.threshold(max_diag, w_a, w_a) {
            let mut l_inv = Mat::<f64>::identity(w_a, w_a);
            solve_lower_triangular_in_place(l, l_inv.as_mut(), faer::Par::Seq);
            return Ok(QaBasis {
                c: l_inv.transpose().to_owned(),
                f: Mat::zeros(w_a, 0),
            });
        }
    }
    // 2. Semi-definite: restrict to the numerical range of Q_a.
    let (lambda, v) = symmetric_eigen(q_a, "eigendecomposition of Q_a")?;
    let largest = lambda[w_a - 1];
    if largest <= 0.0 {
        return Err(LinalgError::NoPositiveDirection { largest });
    }
    let thr = tol.threshold(largest, w_a, w_a);
    // Round-off makes tiny negative eigenvalues; only a clearly negative one is an input error.
    if lambda[0] < -(thr.max(1e-8 * largest)) {
        return Err(LinalgError::Indefinite {
            what: "Q_a",
            eigenvalue: lambda[0],
            largest,
        });
    }
    let first = lambda
        .iter()
        .position(|&l| l > thr)
        .unwrap_or(w_a)
        .max(excluded.min(w_a - 1));
    let c = Mat::from_fn(w_a, w_a - first, |i, k| {
        v[(i, first + k)] / lambda[first + k].sqrt()
    });
    let f = v.get(.., ..first).to_owned();
    Ok(QaBasis { c, f })
}

/// `M⁺ X` for a symmetric positive semi-definite `M`: by Cholesky when `M` is clearly definite,
/// otherwise by its eigendecomposition with eigenvalues at or below the tolerance treated as zero.
fn psd_pinv_solve(
    m: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    tol: RankTolerance,
) -> Result<Mat<f64>> {
    let n = m.nrows();
    if n == 0 {
        return Ok(Mat::zeros(0, rhs.ncols()));
    }
    let max_diag = (0..n).map(|i| m[(i, i)]).fold(0.0f64, f64::max);
    if max_diag <= 0.0 {
        return Ok(Mat::zeros(n, rhs.ncols()));
    }
    if let Ok(llt) = m.llt(Side::Lower) {
        let l = llt.L();
        let min_piv = (0..n)
            .map(|i| l[(i, i)] * l[(i, i)])
            .fold(f64::INFINITY, f64::min);
        if min_piv > tol.threshold(max_diag, n, n) {
            return Ok(llt.solve(rhs));
        }
    }
    let (lambda, u) = symmetric_eigen(m, "eigendecomposition of R_ff (Schur complement)")?;
    let largest = lambda[n - 1];
    let thr = tol.threshold(largest, n, n);
    let mut utx = u.transpose() * rhs;
    for k in 0..n {
        let f = if lambda[k] > thr {
            1.0 / lambda[k]
        } else {
            0.0
        };
        for j in 0..utx.ncols() {
            utx[(k, j)] *= f;
        }
    }
    Ok(&u * &utx)
}

/// Largest size for which the symmetric eigensolver is nalgebra's (measured 2-2.5x faster than
/// faer's below about 20x20 on the reference machine); faer's above.
const SMALL_EIGEN: usize = 24;

/// Eigendecomposition of the symmetric part of `m`, eigenvalues ascending.
fn symmetric_eigen(m: MatRef<'_, f64>, what: &'static str) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = m.nrows();
    if n == 0 {
        return Ok((Vec::new(), Mat::zeros(0, 0)));
    }
    if n <= SMALL_EIGEN {
        let sym = nalgebra::DMatrix::from_fn(n, n, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
        let evd = nalgebra::SymmetricEigen::try_new(sym, f64::EPSILON, 0)
            .ok_or(LinalgError::NoConvergence { what })?;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| evd.eigenvalues[a].total_cmp(&evd.eigenvalues[b]));
        let values = order.iter().map(|&k| evd.eigenvalues[k]).collect();
        let vectors = Mat::from_fn(n, n, |i, k| evd.eigenvectors[(i, order[k])]);
        return Ok((values, vectors));
    }
    let sym = Mat::from_fn(n, n, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
    let evd = sym
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| LinalgError::NoConvergence { what })?;
    let values = (0..n).map(|i| evd.S()[i]).collect();
    Ok((values, evd.U().to_owned()))
}

/// Solves the constraint GEVP `R θ = λ Q θ`, `Q = blockdiag(Q_a, 0)` (Lemma 2, eqs 18-20).
///
/// * `r`: `d x d` symmetric positive semi-definite (`R = H Hᵀ / N`, eq 18), `d = w_A + w_b`.
/// * `q_a`: `w_A x w_A` symmetric positive semi-definite (eq 20); its size fixes `w_A`.
/// * `tol`: rank tolerance for `Q_a` and for the Schur complement's pseudo-inverse.
///
/// Returns all finite eigenpairs in ascending order. Method (no QZ on the singular pencil):
///
/// 1. **Range of `Q_a`.** Factor `Q_a = L Lᵀ` (Cholesky). When `Q_a` is only semi-definite the
///    factor is rejected and `Q_a = V Λ Vᵀ` is used: eigenvalues at or below the tolerance are
///    dropped ([`ConstraintEigen::dropped_rank`]) and their directions join the unnormalised
///    block. This gives `B_c` with `B_cᵀ Q B_c = I` and a basis `B_f` of `null(Q)`.
/// 2. **Schur complement** of the zero block: for constrained coordinates `z` the optimal free
///    coordinates are `y = -R_ff⁺ R_fc z`, leaving `C = R_cc - R_fcᵀ R_ff⁺ R_fc`.
/// 3. **Symmetric eigenproblem** `C = Z Λ Zᵀ`; `θ_k = B_c z_k + B_f y_k`, `Q`-orthonormal.
///
/// Inputs are rescaled to unit-size entries first, so no intermediate overflows. `λ_k` is the
/// mean squared residual of constraint row `k` (its share of `J_1`, eq 13) when `R` is a mean.
///
/// # Errors
/// [`LinalgError::DimensionMismatch`], [`LinalgError::NonFinite`],
/// [`LinalgError::NotSymmetric`], [`LinalgError::NoPositiveDirection`] (zero `Q_a`),
/// [`LinalgError::Indefinite`] (a `Q_a` with a clearly negative eigenvalue),
/// [`LinalgError::InvalidOption`] (bad tolerance) or [`LinalgError::NoConvergence`].
pub fn constraint_gevp(
    r: MatRef<'_, f64>,
    q_a: MatRef<'_, f64>,
    tol: RankTolerance,
) -> Result<ConstraintEigen> {
    gevp_impl(r, q_a, tol, tol, true, 0)
}

/// [`constraint_gevp`] with a separate tolerance `excitation` for the range of `Q_a` (step 1):
/// regressor directions whose excitation `vᵀ Q_a v` is at or below
/// `excitation.threshold(λ_max(Q_a), w_A, w_A)` are dropped as never excited by the data, while
/// `tol` still governs the Schur complement's pseudo-inverse.
///
/// Such directions make an eigenvalue `0/0`: for example the two combinations of the planar
/// regressors `J_T` (eq 29) that vanish when the tool stays exactly normal to the plane. Keeping
/// them, at round-off level, lets them compete with the true constraints; a physically motivated
/// `excitation` (e.g. `Relative(1e-6)`) removes them.
///
/// Unlike [`constraint_gevp`], where the null directions of `Q_a` stay free (the exact pencil),
/// dropped directions here get zero coefficients in every `θ`: when `R` and `Q_a` come from the
/// same samples, `vᵀ Q_a v = 0` forces `vᵀ Φ_A = 0` on every sample, so the coefficient changes
/// no residual and zero is the minimum-norm choice; left free, round-off in `R` would set it.
///
/// # Errors
/// As [`constraint_gevp`].
pub fn constraint_gevp_with_excitation(
    r: MatRef<'_, f64>,
    q_a: MatRef<'_, f64>,
    excitation: RankTolerance,
    tol: RankTolerance,
) -> Result<ConstraintEigen> {
    gevp_impl(r, q_a, excitation, tol, false, 0)
}

/// [`constraint_gevp_with_excitation`] that also leaves out the `identities` least excited
/// directions of `Q_a` (its eigenvectors of the smallest eigenvalues; the count includes those
/// already below the excitation tolerance, and at least one direction is always kept).
///
/// These are the regressor combinations that respond to (almost) no motion at the observed
/// states, such as `x_Tᵀ ẋ_T = 0` among the planar regressors `J_T` (eq 29): every motion
/// satisfies them, so the data cannot show them to be constraints, yet their `0/0`
/// eigenvalues can be the smallest. The constraints are then the smallest eigenvectors in the
/// complement, with no component along the excluded directions: left free, those would let
/// every eigenvector lean on them (they are held by any data) and turn identities again.
///
/// # Errors
/// As [`constraint_gevp`].
pub fn constraint_gevp_excluding(
    r: MatRef<'_, f64>,
    q_a: MatRef<'_, f64>,
    excitation: RankTolerance,
    tol: RankTolerance,
    identities: usize,
) -> Result<ConstraintEigen> {
    gevp_impl(r, q_a, excitation, tol, false, identities)
}

fn gevp_impl(
    r: MatRef<'_, f64>,
    q_a: MatRef<'_, f64>,
    excitation: RankTolerance,
    tol: RankTolerance,
    free_null: bool,
    excluded: usize,
) -> Result<ConstraintEigen> {
    let _simd = crate::simd::ClearOnDrop;
    tol.validate()?;
    excitation.validate()?;
    ensure_symmetric("Q_a", q_a)?;
    ensure_symmetric("R", r)?;
    let w_a = q_a.nrows();
    let d = r.nrows();
    if w_a == 0 || d < w_a {
        return Err(LinalgError::DimensionMismatch {
            what: "R (must be (w_A + w_b) square with w_A = rows of Q_a >= 1)",
            expected_rows: w_a.max(1),
            expected_cols: w_a.max(1),
            found_rows: d,
            found_cols: d,
        });
    }
    let w_b = d - w_a;
    // Solve the equivalent pencil (R / ρ, Q / κ) with unit-size entries so that no
    // intermediate overflows: λ = λ' ρ / κ and θ = θ' / √κ.
    let rho = max_abs(r);
    let kappa = max_abs(q_a);
    let rho = if rho > 0.0 { rho } else { 1.0 };
    let kappa = if kappa > 0.0 { kappa } else { 1.0 };
    let r_scaled = Mat::from_fn(d, d, |i, j| r[(i, j)] / rho);
    let q_scaled = Mat::from_fn(w_a, w_a, |i, j| q_a[(i, j)] / kappa);
    let r = r_scaled.as_ref();
    let mut basis = qa_basis(q_scaled.as_ref(), excitation, excluded)?;
    if !free_null {
        basis.f = Mat::zeros(w_a, 0);
    }
    let rank = basis.c.ncols();
    let nf = basis.f.ncols() + w_b;

    // B = [B_c | B_f], d x d, with B_c = [c; 0] and B_f = [[f, 0], [0, I]].
    let mut b = Mat::<f64>::zeros(d, rank + nf);
    b.get_mut(..w_a, ..rank).copy_from(basis.c.as_ref());
    b.get_mut(..w_a, rank..rank + basis.f.ncols())
        .copy_from(basis.f.as_ref());
    for k in 0..w_b {
        b[(w_a + k, rank + basis.f.ncols() + k)] = 1.0;
    }
    let rb = r * &b;
    let m = b.transpose() * &rb;
    let r_cc = m.get(..rank, ..rank);
    let r_fc = m.get(rank.., ..rank);
    let r_ff = m.get(rank.., rank..);
    let r_ff_sym = Mat::from_fn(nf, nf, |i, j| 0.5 * (r_ff[(i, j)] + r_ff[(j, i)]));
    // y = Y z, Y = -R_ff⁺ R_fc.
    let y = -psd_pinv_solve(r_ff_sym.as_ref(), r_fc, tol)?;
    let c = r_cc + r_fc.transpose() * &y;
    let (eigenvalues, z) = symmetric_eigen(
        c.as_ref(),
        "eigendecomposition of the reduced constraint matrix",
    )?;
    let mut theta = b.get(.., ..rank) * &z + b.get(.., rank..) * (&y * &z);
    theta *= faer::Scale(1.0 / kappa.sqrt());
    let eigenvalues: Vec<f64> = eigenvalues.into_iter().map(|l| l * (rho / kappa)).collect();
    ensure_finite_result("constraint GEVP eigenvectors", theta.as_ref())?;
    ensure_finite_result(
        "constraint GEVP eigenvalues",
        MatRef::from_column_major_slice(&eigenvalues, eigenvalues.len(), 1),
    )?;
    Ok(ConstraintEigen {
        eigenvalues,
        eigenvectors: theta,
        w_a,
        w_b,
        dropped_rank: w_a - rank,
    })
}

/// The `b = 0` estimate by the scaled SVD (end of §3.2): the smallest singular vectors of
/// `Υ⁻¹ H / √N`, `Υ Υᵀ = Q_a`, computed from the data matrix itself.
///
/// * `h`: `w_A x N` matrix whose columns are `Φ_A(t) u(t)` (eq 21 without the `Φ_b` rows).
/// * `q_a`: `w_A x w_A`, `mean(Φ_A Φ_Aᵀ)` over the same samples (eq 20).
///
/// Working on `H` rather than on `H Hᵀ` squares no condition number: small singular values keep
/// their relative accuracy. The result equals [`constraint_gevp`] on `(H Hᵀ / N, Q_a)` (the
/// streaming form, see [`ConstraintStatistics::solve`]): eigenvalues are `σ_k² / N`, ascending,
/// eigenvectors `Q_a`-orthonormal. When `Q_a` is semi-definite the unnormalised directions are
/// eliminated exactly as in [`constraint_gevp`].
///
/// # Errors
/// As [`constraint_gevp`], plus [`LinalgError::TooFewSamples`] when `N < w_A`.
pub fn scaled_svd(
    h: MatRef<'_, f64>,
    q_a: MatRef<'_, f64>,
    tol: RankTolerance,
) -> Result<ConstraintEigen> {
    let _simd = crate::simd::ClearOnDrop;
    tol.validate()?;
    ensure_symmetric("Q_a", q_a)?;
    let w_a = q_a.nrows();
    if w_a == 0 {
        return Err(LinalgError::InvalidOption {
            name: "w_a",
            value: 0.0,
            hint: "the constraint regressor Φ_A needs at least one row",
        });
    }
    ensure_shape("H", h, w_a, h.ncols())?;
    ensure_finite("H", h)?;
    let n = h.ncols();
    if n < w_a {
        return Err(LinalgError::TooFewSamples {
            what: "scaled SVD constraint estimate",
            samples: n,
            unknowns: w_a,
        });
    }
    let basis = qa_basis(q_a, tol, 0)?;
    let rank = basis.c.ncols();
    let inv_sqrt_n = 1.0 / (n as f64).sqrt();
    let mut m_c = basis.c.transpose() * h;
    m_c *= faer::Scale(inv_sqrt_n);
    // Free directions (null(Q_a)): minimise over them exactly, i.e. remove from M_c the part
    // in the row space of M_f, and remember y = -(M_f M_fᵀ)⁺ M_f M_cᵀ z.
    let mut y = Mat::<f64>::zeros(basis.f.ncols(), rank);
    if basis.f.ncols() > 0 {
        let mut m_f = basis.f.transpose() * h;
        m_f *= faer::Scale(inv_sqrt_n);
        let svd_f = m_f.thin_svd().map_err(|_| LinalgError::NoConvergence {
            what: "SVD of the unnormalised block of H",
        })?;
        let s_max = if m_f.nrows() > 0 { svd_f.S()[0] } else { 0.0 };
        let thr = tol.threshold(s_max, m_f.nrows(), m_f.ncols());
        let keep = (0..svd_f.S().dim()).filter(|&k| svd_f.S()[k] > thr).count();
        if keep > 0 {
            let u_f = svd_f.U().get(.., ..keep);
            let v_f = svd_f.V().get(.., ..keep);
            let proj = &m_c * v_f; // r x keep
            // y = -U_f S⁻¹ V_fᵀ M_cᵀ
            let mut scaled = proj.transpose().to_owned();
            for k in 0..keep {
                let s = svd_f.S()[k];
                for j in 0..rank {
                    scaled[(k, j)] /= s;
                }
            }
            y = -(u_f * &scaled);
            m_c -= &proj * v_f.transpose();
        }
    }
    let svd = m_c.thin_svd().map_err(|_| LinalgError::NoConvergence {
        what: "SVD of the scaled data matrix Υ⁻¹H",
    })?;
    let k = svd.S().dim();
    // Singular values come descending; return ascending.
    let mut eigenvalues = Vec::with_capacity(rank);
    let mut z = Mat::<f64>::zeros(rank, rank);
    for (out, idx) in (0..k).rev().enumerate() {
        let s = svd.S()[idx];
        eigenvalues.push(s * s);
        z.col_mut(out).copy_from(svd.U().col(idx));
    }
    debug_assert_eq!(k, rank);
    let theta = &basis.c * &z + &basis.f * (&y * &z);
    ensure_finite_result("scaled SVD eigenvectors", theta.as_ref())?;
    ensure_finite_result(
        "scaled SVD eigenvalues",
        MatRef::from_column_major_slice(&eigenvalues, eigenvalues.len(), 1),
    )?;
    Ok(ConstraintEigen {
        eigenvalues,
        eigenvectors: theta,
        w_a,
        w_b: 0,
        dropped_rank: w_a - rank,
    })
}

impl ConstraintStatistics {
    /// Solves the constraint GEVP (eqs 18-20) on the accumulated statistics: the streaming form
    /// of [`constraint_gevp`] (and, for `w_b = 0`, of [`scaled_svd`]).
    ///
    /// # Errors
    /// [`LinalgError::TooFewSamples`] when fewer samples than unknowns `d = w_A + w_b` were
    /// accumulated, otherwise as [`constraint_gevp`].
    pub fn solve(&self, tol: RankTolerance) -> Result<ConstraintEigen> {
        self.solve_with_excitation(tol, tol)
    }

    /// [`solve`](Self::solve) with a separate excitation tolerance for `Q_a`, as
    /// [`constraint_gevp_with_excitation`].
    ///
    /// # Errors
    /// As [`solve`](Self::solve).
    pub fn solve_with_excitation(
        &self,
        excitation: RankTolerance,
        tol: RankTolerance,
    ) -> Result<ConstraintEigen> {
        self.solve_excluding(excitation, tol, 0)
    }

    /// [`solve_with_excitation`](Self::solve_with_excitation) leaving out the `identities`
    /// least excited directions of `Q_a`, as [`constraint_gevp_excluding`].
    ///
    /// # Errors
    /// As [`solve`](Self::solve).
    pub fn solve_excluding(
        &self,
        excitation: RankTolerance,
        tol: RankTolerance,
        identities: usize,
    ) -> Result<ConstraintEigen> {
        if (self.samples() as usize) < self.dim() {
            return Err(LinalgError::TooFewSamples {
                what: "constraint GEVP from statistics",
                samples: self.samples() as usize,
                unknowns: self.dim(),
            });
        }
        constraint_gevp_excluding(
            self.r_mean()?.as_ref(),
            self.q_a_mean()?.as_ref(),
            excitation,
            tol,
            identities,
        )
    }
}

//! Locally weighted constraint regressors for state-dependent, non-planar constraints (§3.4, last
//! paragraph): `A(x) = Σ_m ρ̄_m(x) w_{A,m} Φ_A(x)` and `b(x) = Σ_m ρ̄_m(x) w_{b,m} Φ_b(x)`.

use std::borrow::Cow;

use capl_linalg::faer::{Mat, MatMut};
use capl_linalg::nalgebra::DMatrix;

use crate::error::{ConstraintError, Result};
use crate::fields::ReceptiveFields;
use crate::model::{ConstraintModel, EstimationOptions};
use crate::regressor::ConstraintRegressor;
use crate::samples::Samples;

/// Wraps a base regressor with `M` receptive fields: the stacked regressors
/// `Φ_A = [ρ̄_1 Φ_A⁰; …; ρ̄_M Φ_A⁰]` (`M·w_A⁰ x n`) and `Φ_b = [ρ̄_1 Φ_b⁰; …; ρ̄_M Φ_b⁰]`, with the
/// normalised weights `ρ̄_m` of eq 25. The parameters `w_A = [w_{A,1} … w_{A,M}]` then blend `M`
/// local constraints, still linear in the parameters, so the closed form of §3.2 applies
/// unchanged.
///
/// The fields are evaluated on the state `x` (their dimension must equal the base regressor's
/// state dimension, when it has one).
#[derive(Debug, Clone)]
pub struct LocallyWeighted<R> {
    base: R,
    fields: ReceptiveFields,
    name: String,
}

/// Scratch of [`LocallyWeighted`].
#[derive(Debug)]
pub struct LocallyWeightedWorkspace<W> {
    base: W,
    phi_a: Mat<f64>,
    phi_b: Vec<f64>,
    weights: Vec<f64>,
}

impl<R: ConstraintRegressor> LocallyWeighted<R> {
    /// Blends `base` over `fields`.
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] when the fields' dimension differs from the base
    /// regressor's state dimension.
    pub fn new(base: R, fields: ReceptiveFields) -> Result<Self> {
        if let Some(d) = base.state_dim() {
            if d != fields.dim() {
                return Err(ConstraintError::DimensionMismatch {
                    what: "receptive field dimension against the regressor's state",
                    expected: d,
                    found: fields.dim(),
                });
            }
        }
        let name = format!("locally-weighted({}, M = {})", base.name(), fields.len());
        Ok(Self { base, fields, name })
    }

    /// The base regressor.
    pub fn base(&self) -> &R {
        &self.base
    }

    /// The receptive fields.
    pub fn fields(&self) -> &ReceptiveFields {
        &self.fields
    }
}

impl<R: ConstraintRegressor> ConstraintRegressor for LocallyWeighted<R> {
    type Workspace = LocallyWeightedWorkspace<R::Workspace>;

    fn name(&self) -> Cow<'static, str> {
        Cow::Owned(self.name.clone())
    }

    fn state_dim(&self) -> Option<usize> {
        Some(self.fields.dim())
    }

    fn action_dim(&self) -> usize {
        self.base.action_dim()
    }

    fn w_a(&self) -> usize {
        self.fields.len() * self.base.w_a()
    }

    fn w_b(&self) -> usize {
        self.fields.len() * self.base.w_b()
    }

    fn workspace(&self) -> Self::Workspace {
        LocallyWeightedWorkspace {
            base: self.base.workspace(),
            phi_a: Mat::zeros(self.base.w_a(), self.base.action_dim()),
            phi_b: vec![0.0; self.base.w_b()],
            weights: vec![0.0; self.fields.len()],
        }
    }

    fn evaluate(
        &self,
        ws: &mut Self::Workspace,
        x: &[f64],
        mut phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> Result<()> {
        self.base
            .evaluate(&mut ws.base, x, ws.phi_a.as_mut(), &mut ws.phi_b)?;
        self.fields.normalised_weights(x, &mut ws.weights);
        let (wa, wb, n) = (self.base.w_a(), self.base.w_b(), self.base.action_dim());
        for (m, &rho) in ws.weights.iter().enumerate() {
            for j in 0..n {
                for i in 0..wa {
                    phi_a[(m * wa + i, j)] = rho * ws.phi_a[(i, j)];
                }
            }
            for i in 0..wb {
                phi_b[m * wb + i] = rho * ws.phi_b[i];
            }
        }
        Ok(())
    }
}

/// A locally weighted constraint ([`fit_local`]) with the single constraint fitted to the same
/// data, which it refines.
#[derive(Debug, Clone)]
pub struct LocalFit<R> {
    /// `A(x) = Σ_m ρ̄_m(x) w_{A,m} Φ_A(x)`.
    pub model: ConstraintModel<LocallyWeighted<R>>,
    /// The one constraint of all the data (eqs 13-21): the reference the local rows are
    /// aligned to, and its eigenvalue diagnosis.
    pub global: ConstraintModel<R>,
    /// Fields whose data did not determine a local constraint (too little weight, or too few
    /// excited directions): they hold the global one.
    pub fallback_fields: Vec<usize>,
}

/// Least effective sample count of a field below which it keeps the global constraint.
const MIN_FIELD_WEIGHT: f64 = 20.0;

/// Learns a position-dependent constraint `A(x) = Σ_m ρ̄_m(x) w_{A,m} Φ_A(x)` over `fields`
/// (the locally weighted regressors of §3.4) one field at a time: `w_{A,m}` minimises the
/// field's weighted cost `Σ_t ρ_m(x_t) ‖w Φ_A(x_t) u_t‖²` (`ρ_m` the field's own weight,
/// eq 25 before normalisation, as local fits of locally weighted models use it) under the
/// normalisation of §3.2, i.e. the closed form of eqs 13-21 on the actions scaled by `√ρ_m`. Rows are defined up to
/// a rotation and blending needs consistent ones: each field's rows are rotated (orthogonal
/// Procrustes, `s x s`) onto those of its nearest already aligned neighbour, along a spanning
/// tree grown from the field with the most data, which is aligned to the constraint learnt
/// from all the data. Neighbouring fields then blend smoothly, also where the local
/// constraint has turned far from the global one.
///
/// Fitting all `w_{A,m}` in one eigenproblem (what [`LocallyWeighted`] with
/// [`ConstraintModel::fit`] does) normalises them jointly and lets the fit put the constraint
/// into the fields where violating it costs least; per-field normalisation does not.
///
/// `b = 0` only (the scaled SVD; demonstrations that start on the surface, §4.1).
///
/// # Errors
/// [`ConstraintError::InvalidOption`] for a regressor with `Φ_b`; the errors of
/// [`ConstraintModel::fit`] for the global constraint.
pub fn fit_local<R: ConstraintRegressor + Clone>(
    base: R,
    fields: ReceptiveFields,
    demos: &[Samples<'_>],
    opts: EstimationOptions,
) -> Result<LocalFit<R>> {
    if base.w_b() != 0 {
        return Err(ConstraintError::InvalidOption {
            name: "Φ_b entries of a locally weighted constraint",
            value: base.w_b() as f64,
            hint: "local constraints are learnt with b = 0 (start the demonstrations on the \
                   surface, as §4.1 recommends); use the regressor without its task term",
        });
    }
    let global = ConstraintModel::fit(base.clone(), demos, opts)?;
    let s = global.s();
    let (wa, n, m_count) = (base.w_a(), base.action_dim(), fields.len());
    let local_opts = EstimationOptions {
        constraints: Some(s),
        ..opts
    };
    // Each field's own (unnormalised) weight of every sample, field-major per demonstration:
    // a field is fitted to the data near it (normalised weights, which blend the fields, would
    // hand it far samples that are merely nearer to it than to any other field).
    let mut weights: Vec<Vec<f64>> = Vec::with_capacity(demos.len());
    for (k, d) in demos.iter().enumerate() {
        if d.state_dim() != fields.dim() {
            return Err(ConstraintError::Demonstration {
                index: k,
                source: Box::new(ConstraintError::DimensionMismatch {
                    what: "state length against the receptive fields",
                    expected: fields.dim(),
                    found: d.state_dim(),
                }),
            });
        }
        let mut w = vec![0.0; m_count * d.len()];
        let mut x = vec![0.0; d.state_dim()];
        for t in 0..d.len() {
            for (i, v) in x.iter_mut().enumerate() {
                *v = d.x()[(i, t)];
            }
            for m in 0..m_count {
                w[m * d.len() + t] = fields.weight(m, &x);
            }
        }
        weights.push(w);
    }
    let reference = global.w_a();
    // Each field's own constraint (None: too little data; it holds the global one).
    let mut local: Vec<Option<Mat<f64>>> = Vec::with_capacity(m_count);
    let mut effective_counts = Vec::with_capacity(m_count);
    for m in 0..m_count {
        // Effective sample count (Σρ)² / Σρ²: scale-free, as raw weights in many dimensions
        // are small everywhere.
        let (sum, sum_sq) = demos
            .iter()
            .zip(&weights)
            .flat_map(|(d, w)| w[m * d.len()..(m + 1) * d.len()].iter())
            .fold((0.0, 0.0), |(a, b), r| (a + r, b + r * r));
        let effective = if sum_sq > 0.0 {
            sum * sum / sum_sq
        } else {
            0.0
        };
        effective_counts.push(effective);
        if effective < MIN_FIELD_WEIGHT.max(4.0 * wa as f64) {
            local.push(None);
            continue;
        }
        let scaled: Vec<Mat<f64>> = demos
            .iter()
            .zip(&weights)
            .map(|(d, w)| {
                let t_len = d.len();
                Mat::from_fn(n, t_len, |i, t| d.u()[(i, t)] * w[m * t_len + t].sqrt())
            })
            .collect();
        let samples: Result<Vec<Samples<'_>>> = demos
            .iter()
            .zip(&scaled)
            .map(|(d, u)| Samples::new(d.x(), u.as_ref()))
            .collect();
        local.push(
            samples
                .and_then(|sm| ConstraintModel::fit(base.clone(), &sm, local_opts))
                .ok()
                .filter(|c| {
                    c.s() == s && c.diagnosis().dropped_rank <= global.diagnosis().dropped_rank
                })
                .map(|c| c.w_a().to_owned()),
        );
    }
    // Rows are defined up to a rotation: align each field to its nearest already aligned
    // neighbour (a spanning tree grown from the field with the most data, which is aligned to
    // the global constraint), so that neighbours, which blend, agree even where the local
    // normal has turned far from the global one.
    let mut aligned_rows: Vec<Option<Mat<f64>>> = vec![None; m_count];
    let mut fallback_fields = Vec::new();
    for (m, l) in local.iter().enumerate() {
        if l.is_none() {
            fallback_fields.push(m);
            aligned_rows[m] = Some(reference.to_owned());
        }
    }
    let distance = |a: usize, b: usize| -> f64 {
        let (ca, cb) = (fields.centre(a), fields.centre(b));
        let (va, vb) = (fields.variance(a), fields.variance(b));
        (0..ca.len())
            .map(|i| (ca[i] - cb[i]).powi(2) / (0.5 * (va[i] + vb[i])).max(f64::MIN_POSITIVE))
            .sum()
    };
    let fitted: Vec<usize> = (0..m_count).filter(|&m| local[m].is_some()).collect();
    if let Some(&root) = fitted
        .iter()
        .max_by(|&&a, &&b| effective_counts[a].total_cmp(&effective_counts[b]))
    {
        // Prim's algorithm: each field's nearest aligned field so far, updated as fields join.
        let mut nearest: Vec<Option<(f64, usize)>> = vec![None; m_count];
        let mut done = vec![false; m_count];
        let mut next = root;
        aligned_rows[root] = local[root].as_ref().map(|w| aligned(w, reference));
        for _ in 1..fitted.len() {
            done[next] = true;
            for &m in fitted.iter().filter(|&&m| !done[m]) {
                let d = distance(m, next);
                if nearest[m].is_none_or(|(best, _)| d < best) {
                    nearest[m] = Some((d, next));
                }
            }
            let Some((m, to)) = fitted
                .iter()
                .filter(|&&m| !done[m])
                .filter_map(|&m| nearest[m].map(|(d, to)| (m, d, to)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(m, _, to)| (m, to))
            else {
                break;
            };
            let target = aligned_rows[to]
                .clone()
                .unwrap_or_else(|| reference.to_owned());
            aligned_rows[m] = local[m].as_ref().map(|w| aligned(w, &target));
            next = m;
        }
    }
    let mut w_a = Mat::<f64>::zeros(s, m_count * wa);
    for (m, block) in aligned_rows.iter().enumerate() {
        let block = block.as_ref().unwrap_or(reference);
        for i in 0..s {
            for j in 0..wa {
                w_a[(i, m * wa + j)] = block[(i, j)];
            }
        }
    }
    let model = ConstraintModel::from_parameters(
        LocallyWeighted::new(base, fields)?,
        w_a,
        Mat::zeros(s, 0),
        opts.projection_tolerance,
    )?
    .with_diagnosis(global.diagnosis().clone());
    Ok(LocalFit {
        model,
        global,
        fallback_fields,
    })
}

/// `Q w` with `Q` the rotation (`s x s`, orthogonal) that brings the rows of `w` closest to
/// those of `reference` (orthogonal Procrustes: `Q = U Vᵀ` from the SVD `reference wᵀ = U Σ
/// Vᵀ`), each row then scaled to its reference row's norm (the row space is unchanged; the
/// fields blend with equal weight).
fn aligned(w: &Mat<f64>, reference: &Mat<f64>) -> Mat<f64> {
    let (s, cols) = (w.nrows(), w.ncols());
    let m = DMatrix::from_fn(s, s, |i, k| {
        (0..cols)
            .map(|j| reference[(i, j)] * w[(k, j)])
            .sum::<f64>()
    });
    let svd = m.svd(true, true);
    let q = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => u * v_t,
        _ => DMatrix::identity(s, s),
    };
    let mut out = Mat::from_fn(s, cols, |i, j| (0..s).map(|k| q[(i, k)] * w[(k, j)]).sum());
    for i in 0..s {
        let norm = |m: &Mat<f64>| (0..cols).map(|j| m[(i, j)] * m[(i, j)]).sum::<f64>().sqrt();
        let (have, want) = (norm(&out), norm(reference));
        if have > 0.0 {
            for j in 0..cols {
                out[(i, j)] *= want / have;
            }
        }
    }
    out
}

//! The planar-task null-space policy of §4.2: tool speed on the surface `κ` and redundant
//! quantities `γ`, learnt by Lemma 3's least squares (eq 36) and turned into `π` by eq 37.
//!
//! | paper | item |
//! |---|---|
//! | plane frame `ξ_x(n)`, `ξ_y(n)` (eqs 32-33) | [`PlaneFrame`] |
//! | `J^z` (eq 33), `κ̃ = J^z u` (eq 34), `J^η`, `γ̃ = J^η u` | [`PlanarTaskFeatures`], [`PlanarTaskScratch`] |
//! | `κ` regressors for curve tracking (eq 39) | [`KappaBasis`], [`PlanarTaskFeatures::fit_circle`] |
//! | `γ` affine comfortable-pose regressors (§4.2.2) | [`PlanarTaskFeatures::new`] (`eta_joints`) |
//! | `T = [A; J^z; J^η]`, `[E_b E_κ E_γ] = T⁻¹` (eq 35) | [`capl_linalg::PriorityInverse`] |
//! | Lemma 3 (eq 36) and `π` (eqs 37-38) | [`PlanarTaskPolicy::fit`], [`PlanarTaskPolicy::evaluate`] |

use capl_constraint::{
    ConstraintModel, ConstraintRegressor, ConstraintWorkspace, ReceptiveFields, Samples,
};
use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{ChainData, SerialChain};
use capl_linalg::{DampingSchedule, PriorityInverse};
use rayon::prelude::*;

use crate::circle::{CircleCoverage, CircleMoments, DemoWander};
use crate::error::{PolicyError, Result};
use crate::metrics::{CostSums, Costs};
use crate::policy::{FitOptions, Normal, NormalEquations, Policy, solve};

/// The reference frame `(ξ_x(n), ξ_y(n))` on a plane with unit normal `n` (eqs 32-33).
///
/// No tangent frame is continuous over every direction (the hairy-ball theorem), so capl uses
/// the one that is continuous everywhere but at one chosen direction: `ξ_x(n), ξ_y(n)` are a
/// fixed orthonormal pair `(b_x, b_y)` orthogonal to a reference axis `r`, carried by the
/// smallest rotation that takes `r` onto `n`:
///
/// ```text
/// R(n) = c I + [k]ₓ + k kᵀ / (1 + c),   k = r × n,  c = r · n;   ξ_x = R b_x,  ξ_y = R b_y
/// ```
///
/// It is smooth in `n` except at `n = -r`, where it is undefined (an error). The default
/// reference is `r = -e_z` (world down, the axis of a tool pressing on a table; `b_x = e_x`,
/// `b_y = -e_y`, so `(ξ_x, ξ_y, n)` is right-handed): a wiping tool tilted by less than 90°
/// from vertical is far from the singular direction. For tools that press sideways (a wall),
/// pick the reference along their nominal axis with [`PlaneFrame::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFrame {
    r: Vector3<f64>,
    bx: Vector3<f64>,
    by: Vector3<f64>,
}

impl Default for PlaneFrame {
    fn default() -> Self {
        Self {
            r: -Vector3::z(),
            bx: Vector3::x(),
            by: -Vector3::y(),
        }
    }
}

impl PlaneFrame {
    /// The frame with reference axis `reference` (normalised; `b_x` is `e_x` made orthogonal
    /// to it, or `e_y` when the reference is nearly along `e_x`; `b_y = r × b_x`).
    ///
    /// # Errors
    /// [`PolicyError::InvalidOption`] for a zero or non-finite reference.
    pub fn new(reference: [f64; 3]) -> Result<Self> {
        let r = Vector3::from(reference);
        let norm = r.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(PolicyError::InvalidOption {
                name: "plane frame reference axis length",
                value: norm,
                hint: "give a finite, non-zero axis",
            });
        }
        let r = r / norm;
        let seed = if r.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let bx = (seed - r * r.dot(&seed)).normalize();
        Ok(Self {
            r,
            bx,
            by: r.cross(&bx),
        })
    }

    /// The reference axis `r`.
    pub fn reference(&self) -> [f64; 3] {
        self.r.into()
    }

    /// `(ξ_x(n), ξ_y(n))` for a unit normal `n`.
    ///
    /// # Errors
    /// [`PolicyError::FrameSingular`] when `n` is within 1e-9 of `-r`, or not finite.
    pub fn axes(&self, n: &Vector3<f64>) -> Result<(Vector3<f64>, Vector3<f64>)> {
        let c = self.r.dot(n);
        if c.is_nan() || 1.0 + c <= 1e-9 {
            return Err(PolicyError::FrameSingular {
                normal: [n.x, n.y, n.z],
                reference: self.reference(),
            });
        }
        let k = self.r.cross(n);
        let rot = |v: &Vector3<f64>| v * c + k.cross(v) + k * (k.dot(v) / (1.0 + c));
        Ok((rot(&self.bx), rot(&self.by)))
    }
}

/// The `κ` regressors (§4.2.1) in the plane coordinates `v = (v_x, v_y)` of the tool:
/// `κ = Φ_κ(v) w_κ` with `Φ_κ` of 2 rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KappaBasis {
    /// The monomials of eq 39 for a circle `(v_x - c_x)² + (v_y - c_y)² - ρ² = 0` with unknown
    /// centre and radius: `1, v_x, v_y, v_x², v_x v_y, v_y², v_x³, v_x² v_y, v_x v_y², v_y³`
    /// per component of `κ` (`Φ_κ = I_2 ⊗ mᵀ`, 20 parameters). The tangential term of eq 39
    /// is linear and the radial term cubic in `v`, so a tool tracking a circle at constant
    /// speed with proportional radial feedback has exact ("ground-truth") coefficients. On a
    /// circle the 10 monomials span only 7 functions, so how the path attracts is set by
    /// data off the circle alone, and nothing makes the fitted field's limit cycle stable.
    Cubic,
    /// `1, v_x, v_y` per component (6 parameters): the local linearisation of any planar
    /// vector field, the natural local model of a locally weighted policy (§3.4 on top of
    /// §4.2) — a cubic fitted on a short arc of a circle extrapolates wildly a few centimetres
    /// away, a linear model does not.
    Linear,
    /// Eq 39 itself for one known circle `f(v) = (‖v - c‖² - ρ²) / (2ρ) = 0` (the scaling
    /// makes `f` the distance to the circle to first order and `‖∇f‖ = 1` on it):
    /// `κ = [-∂f/∂v_y; ∂f/∂v_x] w_t - ∇f f w_r`, two parameters per model, `w_t` the
    /// tangential speed on the circle (m/s, its sign the direction of travel) and `w_r` the
    /// radial feedback rate (1/s). With `w_r > 0` the circle is an attracting limit cycle by
    /// construction, whatever the data. [`PlanarTaskFeatures::fit_circle`] finds `c` and `ρ`
    /// from the demonstrated tool path.
    Circle {
        /// Centre `c` in plane coordinates (m).
        centre: [f64; 2],
        /// Radius `ρ` (m).
        radius: f64,
    },
}

impl KappaBasis {
    /// `κ` parameters of one local model (columns of `Φ_κ`).
    pub fn params(self) -> usize {
        match self {
            Self::Cubic => 20,
            Self::Linear => 6,
            Self::Circle { .. } => 2,
        }
    }

    /// The basis name stored in model files: `"cubic"`, `"linear"` or `"circle"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cubic => "cubic",
            Self::Linear => "linear",
            Self::Circle { .. } => "circle",
        }
    }

    pub(crate) fn check(self) -> Result<()> {
        /// Below this, `κ = (‖v − c‖² − ρ²) / (2ρ)` overflows for states of ordinary size.
        const MIN_CIRCLE_RADIUS: f64 = 1e-9;
        if let Self::Circle { centre, radius } = self
            && !(centre.iter().all(|c| c.is_finite())
                && radius.is_finite()
                && radius >= MIN_CIRCLE_RADIUS)
        {
            return Err(PolicyError::InvalidOption {
                name: "κ circle radius",
                value: radius,
                hint: "the circle of eq 39 needs a finite centre and a finite radius of at \
                       least 1e-9 (κ divides by it)",
            });
        }
        Ok(())
    }

    /// Writes `Φ_κ(v)` (2 x [`params`](Self::params), row-major) into `out`.
    fn eval(self, v: [f64; 2], out: &mut [f64]) {
        let [x, y] = v;
        let mut monomials = |m: &[f64]| {
            let nb = m.len();
            out.fill(0.0);
            out[..nb].copy_from_slice(m);
            out[2 * nb + nb..].copy_from_slice(m);
        };
        match self {
            Self::Linear => monomials(&[1.0, x, y]),
            Self::Cubic => monomials(&[
                1.0,
                x,
                y,
                x * x,
                x * y,
                y * y,
                x * x * x,
                x * x * y,
                x * y * y,
                y * y * y,
            ]),
            Self::Circle { centre, radius } => {
                let (dx, dy) = (x - centre[0], y - centre[1]);
                let f = (dx * dx + dy * dy - radius * radius) / (2.0 * radius);
                let (gx, gy) = (dx / radius, dy / radius);
                out.copy_from_slice(&[-gy, -gx * f, gx, -gy * f]);
            }
        }
    }
}

/// The secondary tasks and their regressors at one joint state `q` (§4.2):
///
/// * `J^z = [ξ_x(z_T)ᵀ; ξ_y(z_T)ᵀ] ∂p_T/∂q` (eq 33, 2 rows), the tool's speed in the plane
///   frame of its own axis, and the plane coordinates `v = [ξ_xᵀ p_T, ξ_yᵀ p_T]` (relative to
///   [`origin`](Self::with_origin));
/// * `J^η` (one row `e_jᵀ` per joint `j` in `eta_joints`), with `η = q_j`: the redundancy
///   quantities of §6.2's joint-limit-avoidance policy (joints 1, 3, 7);
/// * `Φ_κ(v)` of the [`KappaBasis`] (`I_2 ⊗ m(v)ᵀ` for monomials `m`), so `κ = Φ_κ w_κ`;
/// * `Φ_γ = I_k ⊗ [ηᵀ 1]`, the affine regressors of §4.2.2 (`γ = K_η(η_ref - η)` is
///   `w_γ`'s ground truth);
/// * with receptive fields, the locally weighted version (eq 25) of both:
///   `Φ_s = [ρ̄_1 Φ_s⁰, …, ρ̄_M Φ_s⁰]` over the joint state.
///
/// Secondary vector `[κ; γ]` of length `m = 2 + k`; parameters `w = [w_1; …; w_M]`, each
/// `w_m = [w_κ; w_γ]` (`2·|m| + k(k + 1)` entries).
#[derive(Debug, Clone)]
pub struct PlanarTaskFeatures {
    chain: SerialChain,
    frame: PlaneFrame,
    kappa: KappaBasis,
    eta: Vec<usize>,
    origin: Vector3<f64>,
    fields: Option<ReceptiveFields>,
    damping: DampingSchedule,
}

/// Per-state buffers of [`PlanarTaskFeatures::evaluate`]: nothing is allocated per call.
#[derive(Debug, Clone)]
pub struct PlanarTaskScratch {
    chain: ChainData,
    j_s: Vec<f64>,
    phi_s: Vec<f64>,
    phi0: Vec<f64>,
    phi_kappa: Vec<f64>,
    weights: Vec<f64>,
    blended: Vec<f64>,
    v: [f64; 2],
}

impl PlanarTaskScratch {
    /// `J_s = [J^z; J^η]` (`m x n`, row-major).
    pub fn j_s(&self) -> &[f64] {
        &self.j_s
    }

    /// `Φ_s` (`m x p`, row-major): `[κ; γ] = Φ_s w`.
    pub fn phi_s(&self) -> &[f64] {
        &self.phi_s
    }

    /// Plane coordinates `v` of the tool.
    pub fn plane_coordinates(&self) -> [f64; 2] {
        self.v
    }

    /// The kinematic buffers (tool pose, Jacobians) of the last evaluation.
    pub fn chain_data(&self) -> &ChainData {
        &self.chain
    }
}

impl PlanarTaskFeatures {
    /// Secondary tasks of `chain` (whose tool point is the contact point) with the plane frame
    /// `frame`, `κ` basis `kappa` and `η = q_j` for the 0-based joints `eta_joints`.
    ///
    /// # Errors
    /// [`PolicyError::InvalidOption`] for an η joint out of range or repeated.
    pub fn new(
        chain: SerialChain,
        frame: PlaneFrame,
        kappa: KappaBasis,
        eta_joints: &[usize],
    ) -> Result<Self> {
        kappa.check()?;
        for (i, &j) in eta_joints.iter().enumerate() {
            if j >= chain.dof() || eta_joints[..i].contains(&j) {
                return Err(PolicyError::InvalidOption {
                    name: "eta joint index",
                    value: j as f64,
                    hint: "η joints are distinct 0-based indices below the chain's dof",
                });
            }
        }
        Ok(Self {
            chain,
            frame,
            kappa,
            eta: eta_joints.to_vec(),
            origin: Vector3::zeros(),
            fields: None,
            damping: DampingSchedule::default(),
        })
    }

    /// Plane coordinates measured from `origin` (default the chain's base): keeps the cubic
    /// monomials well scaled when the workspace is far from the base.
    pub fn with_origin(mut self, origin: [f64; 3]) -> Self {
        self.origin = Vector3::from(origin);
        self
    }

    /// The damping of `T⁻¹` near singularities of `T = [A; J^z; J^η]`, in the fit and in
    /// evaluation (default [`DampingSchedule::default`], the controller's; model files do not
    /// store it, so loaded policies use the default). [`DampingSchedule::NONE`] gives the
    /// paper's exact inverse, which grows without bound near a singular `T`.
    pub fn with_damping(mut self, damping: DampingSchedule) -> Self {
        self.damping = damping;
        self
    }

    /// The damping schedule of `T⁻¹`.
    pub fn damping(&self) -> DampingSchedule {
        self.damping
    }

    /// Locally weighted models over `fields` (eq 25).
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] when the fields are not over the joint state.
    pub fn with_fields(mut self, fields: ReceptiveFields) -> Result<Self> {
        if fields.dim() != self.chain.dof() {
            return Err(PolicyError::DimensionMismatch {
                what: "receptive field dimension against the joint state",
                expected: self.chain.dof(),
                found: fields.dim(),
            });
        }
        self.fields = Some(fields);
        Ok(self)
    }

    /// The chain.
    pub fn chain(&self) -> &SerialChain {
        &self.chain
    }

    /// The plane frame.
    pub fn frame(&self) -> &PlaneFrame {
        &self.frame
    }

    /// The `κ` basis.
    pub fn kappa_basis(&self) -> KappaBasis {
        self.kappa
    }

    /// The η joints.
    pub fn eta_joints(&self) -> &[usize] {
        &self.eta
    }

    /// The plane-coordinate origin.
    pub fn origin(&self) -> [f64; 3] {
        self.origin.into()
    }

    /// The receptive fields, when locally weighted.
    pub fn fields(&self) -> Option<&ReceptiveFields> {
        self.fields.as_ref()
    }

    /// Joint count `n`.
    pub fn dof(&self) -> usize {
        self.chain.dof()
    }

    /// Secondary rows `m = 2 + k`.
    pub fn secondary_dim(&self) -> usize {
        2 + self.eta.len()
    }

    /// Parameters of one local model: the basis's `κ` parameters plus `k(k + 1)`.
    pub fn params_per_model(&self) -> usize {
        let k = self.eta.len();
        self.kappa.params() + k * (k + 1)
    }

    /// Number of local models (1 without fields).
    pub fn models(&self) -> usize {
        self.fields.as_ref().map_or(1, ReceptiveFields::len)
    }

    /// Total parameters `p`.
    pub fn num_params(&self) -> usize {
        self.models() * self.params_per_model()
    }

    /// The circle `f(v) = 0` of eq 39 that the demonstrated tool path traces: the algebraic
    /// least-squares circle (`min Σ (‖v‖² - 2cᵀv - d)²`, `ρ² = d + ‖c‖²`, closed form) of the
    /// plane coordinates `v` of every sample of `demos`, pooled (one circle common to all
    /// demonstrations, as the policy is), as a [`KappaBasis::Circle`].
    ///
    /// # Errors
    /// [`PolicyError::Empty`] without samples; kinematic errors at a named sample;
    /// [`PolicyError::InvalidOption`] when the path is not a loop: a point or a line (the
    /// normal equations are singular or give no positive radius), or a path that covers
    /// fewer than 6 of 8 directions around the fitted centre (a stroke, an arc).
    pub fn fit_circle(&self, demos: &[Samples<'_>]) -> Result<KappaBasis> {
        let mut ws = self.workspace();
        let mut vs = Vec::new();
        for d in demos {
            self.plane_path(&mut ws, d, &mut vs)?;
        }
        let mut moments = CircleMoments::new();
        vs.iter().for_each(|v| moments.push(*v));
        let basis = moments.circle()?;
        if let KappaBasis::Circle { centre, .. } = basis {
            let mut coverage = CircleCoverage::new(centre);
            vs.iter().for_each(|v| coverage.push(*v));
            coverage.check()?;
        }
        Ok(basis)
    }

    /// The plane coordinates `v` (relative to the [`origin`](Self::with_origin), in the
    /// frame of the tool's own axis) at the joint state `q`.
    ///
    /// # Errors
    /// As [`evaluate`](Self::evaluate).
    pub fn plane_coordinates(&self, ws: &mut PlanarTaskScratch, q: &[f64]) -> Result<[f64; 2]> {
        self.secondary_tasks(ws, q)?;
        Ok(ws.v)
    }

    /// Appends the plane coordinates of every sample of `d` to `out`.
    ///
    /// # Errors
    /// As [`evaluate`](Self::evaluate), at a named sample.
    pub fn plane_path(
        &self,
        ws: &mut PlanarTaskScratch,
        d: &Samples<'_>,
        out: &mut Vec<[f64; 2]>,
    ) -> Result<()> {
        let mut q = vec![0.0; self.dof()];
        for k in 0..d.len() {
            for (i, v) in q.iter_mut().enumerate() {
                *v = d.x()[(i, k)];
            }
            out.push(self.plane_coordinates(ws, &q).map_err(|e| e.at_sample(k))?);
        }
        Ok(())
    }

    /// How the demonstration `d` wanders off its own circle `own` (a
    /// [`KappaBasis::Circle`]): what [`PlanarTaskPolicy::attract`] needs of it.
    ///
    /// # Errors
    /// As [`evaluate`](Self::evaluate), at a named sample.
    pub fn wander(&self, d: &Samples<'_>, own: KappaBasis) -> Result<DemoWander> {
        let KappaBasis::Circle { centre, radius } = own else {
            return Ok(DemoWander::default());
        };
        let mut vs = Vec::with_capacity(d.len());
        self.plane_path(&mut self.workspace(), d, &mut vs)?;
        let mut f: Vec<f64> = vs
            .iter()
            .map(|v| (v[0] - centre[0]).hypot(v[1] - centre[1]) - radius)
            .collect();
        let theta: Vec<f64> = vs
            .iter()
            .map(|v| (v[1] - centre[1]).atan2(v[0] - centre[0]))
            .collect();
        Ok(DemoWander::of_sequence(&mut f, &theta))
    }

    /// These features with the `κ` regressors `kappa` (e.g. a demonstration's own circle).
    ///
    /// # Errors
    /// [`PolicyError::InvalidOption`] for a circle of no finite radius.
    pub fn with_kappa(mut self, kappa: KappaBasis) -> Result<Self> {
        kappa.check()?;
        self.kappa = kappa;
        Ok(self)
    }

    /// These features without `η` rows: the `κ`-only problem of
    /// [`PlanarTaskPolicy::fit_prioritised`]'s first step.
    pub fn without_eta(&self) -> Self {
        let mut out = self.clone();
        out.eta.clear();
        out
    }

    /// Fresh scratch.
    pub fn workspace(&self) -> PlanarTaskScratch {
        let (n, m, p0) = (self.dof(), self.secondary_dim(), self.params_per_model());
        PlanarTaskScratch {
            chain: self.chain.data(),
            j_s: vec![0.0; m * n],
            phi_s: vec![0.0; m * self.num_params()],
            phi0: vec![0.0; m * p0],
            phi_kappa: vec![0.0; 2 * self.kappa.params()],
            weights: vec![0.0; self.models()],
            blended: vec![0.0; p0],
            v: [0.0; 2],
        }
    }

    /// Evaluates `J_s`, `Φ_s` and `v` at the joint state `q` into `ws`.
    ///
    /// # Errors
    /// Kinematic errors (wrong length, NaN), [`PolicyError::FrameSingular`] when the tool axis
    /// is the plane frame's singular direction.
    pub fn evaluate(&self, ws: &mut PlanarTaskScratch, q: &[f64]) -> Result<()> {
        self.secondary_tasks(ws, q)?;
        self.regressors(ws, q);
        Ok(())
    }

    /// Evaluates `J_s`, `v` and the `κ` monomials (and the field weights) at `q`, without
    /// forming `Φ_s`, and writes `[κ; γ] = Φ_s w` into `out` (length `m`) directly from the
    /// block structure of `Φ_s`: the per-step path of a controller (eqs 42-43).
    ///
    /// # Errors
    /// As [`evaluate`](Self::evaluate).
    pub fn evaluate_secondary(
        &self,
        ws: &mut PlanarTaskScratch,
        q: &[f64],
        w: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        self.secondary_tasks(ws, q)?;
        let (p0, nk, k) = (self.params_per_model(), self.kappa.params(), self.eta.len());
        // Blend the local models' parameters first (Φ_s⁰ is the same for every model), then
        // evaluate the block structure of Φ_s⁰ once.
        let wm: &[f64] = if self.fields.is_some() {
            ws.blended.fill(0.0);
            for (mi, &rho) in ws.weights.iter().enumerate() {
                if rho < 1e-15 {
                    continue;
                }
                for (b, v) in ws.blended.iter_mut().zip(&w[mi * p0..(mi + 1) * p0]) {
                    *b += rho * v;
                }
            }
            &ws.blended
        } else {
            &w[..p0]
        };
        out.fill(0.0);
        for comp in 0..2 {
            out[comp] = ws.phi_kappa[comp * nk..(comp + 1) * nk]
                .iter()
                .zip(&wm[..nk])
                .map(|(a, b)| a * b)
                .sum();
        }
        for i in 0..k {
            let wg = &wm[nk + i * (k + 1)..nk + (i + 1) * (k + 1)];
            let mut c = wg[k];
            for (wj, &j) in wg.iter().zip(&self.eta) {
                c += wj * q[j];
            }
            out[2 + i] = c;
        }
        Ok(())
    }

    /// `J_s`, `v`, monomials and field weights.
    fn secondary_tasks(&self, ws: &mut PlanarTaskScratch, q: &[f64]) -> Result<()> {
        self.chain.tool_features(q, &mut ws.chain)?;
        self.secondary_tasks_after_fk(ws, q)
    }

    /// [`secondary_tasks`](Self::secondary_tasks) with the tool features at `q` evaluated
    /// already (`data`, of a chain with the same [`SerialChain::kinematics_digest`]).
    fn secondary_tasks_from(
        &self,
        ws: &mut PlanarTaskScratch,
        q: &[f64],
        data: &ChainData,
    ) -> Result<()> {
        ws.chain.copy_from(data)?;
        self.secondary_tasks_after_fk(ws, q)
    }

    fn secondary_tasks_after_fk(&self, ws: &mut PlanarTaskScratch, q: &[f64]) -> Result<()> {
        let n = self.dof();
        let z = ws.chain.z_t();
        let (xi_x, xi_y) = self.frame.axes(&z)?;
        let p = ws.chain.tool_position() - self.origin;
        ws.v = [xi_x.dot(&p), xi_y.dot(&p)];
        let jt = ws.chain.tool_jacobian();
        ws.j_s.fill(0.0);
        for c in 0..n {
            ws.j_s[c] = xi_x.x * jt[(0, c)] + xi_x.y * jt[(1, c)] + xi_x.z * jt[(2, c)];
            ws.j_s[n + c] = xi_y.x * jt[(0, c)] + xi_y.y * jt[(1, c)] + xi_y.z * jt[(2, c)];
        }
        for (i, &j) in self.eta.iter().enumerate() {
            ws.j_s[(2 + i) * n + j] = 1.0;
        }
        self.kappa.eval(ws.v, &mut ws.phi_kappa);
        if let Some(fields) = &self.fields {
            fields.normalised_weights(q, &mut ws.weights);
        }
        Ok(())
    }

    /// `Φ_s` from the monomials and weights of [`secondary_tasks`](Self::secondary_tasks).
    fn regressors(&self, ws: &mut PlanarTaskScratch, q: &[f64]) {
        self.local_regressors(ws, q);
        self.blend(ws);
    }

    /// `Φ_s⁰`, the regressors of one local model.
    fn local_regressors(&self, ws: &mut PlanarTaskScratch, q: &[f64]) {
        // Φ_s⁰ = blockdiag(Φ_κ, I_k ⊗ [ηᵀ 1]).
        let (p0, nk, k) = (self.params_per_model(), self.kappa.params(), self.eta.len());
        ws.phi0.fill(0.0);
        for comp in 0..2 {
            ws.phi0[comp * p0..comp * p0 + nk]
                .copy_from_slice(&ws.phi_kappa[comp * nk..(comp + 1) * nk]);
        }
        for i in 0..k {
            let row = &mut ws.phi0[(2 + i) * p0 + nk + i * (k + 1)..][..k + 1];
            for (slot, &j) in row.iter_mut().zip(&self.eta) {
                *slot = q[j];
            }
            row[k] = 1.0;
        }
    }

    /// `Φ_s = [ρ̄_1 Φ_s⁰, …]` (or `Φ_s⁰` without fields).
    fn blend(&self, ws: &mut PlanarTaskScratch) {
        let (m, p0) = (self.secondary_dim(), self.params_per_model());
        match &self.fields {
            None => ws.phi_s.copy_from_slice(&ws.phi0),
            Some(_) => {
                let p = self.num_params();
                for r in 0..m {
                    let src = &ws.phi0[r * p0..(r + 1) * p0];
                    for (mi, &rho) in ws.weights.iter().enumerate() {
                        let dst = &mut ws.phi_s[r * p + mi * p0..r * p + (mi + 1) * p0];
                        for (d, s) in dst.iter_mut().zip(src) {
                            *d = rho * s;
                        }
                    }
                }
            }
        }
    }
}

/// The planar-task policy of §4.2: the secondary tasks of [`PlanarTaskFeatures`] and
/// parameters `w_π = (w_κ, w_γ)`, common to all demonstrations; the constraint `A(x)`, `b(x)`
/// is given per evaluation (learnt per demonstration when fitting; a new one, such as the
/// force-based `A_o` of eq 44, at run time).
///
/// Under a constraint, `π(x) = (E_b - A⁺) b(x) + E_κ κ(x) + E_γ γ(x)` (eq 37; eq 38 when
/// `b = 0`), with `[E_b E_κ E_γ]` the inverse of `T = [A; J^z; J^η]` (eq 35) from
/// [`PriorityInverse`]: `T⁻¹` when `T` is square, the prioritised least-squares inverse when it
/// is tall (e.g. three η joints on a 7-DoF arm), so that `A E_κ = A E_γ = 0` and `N π = π`
/// always hold.
#[derive(Debug, Clone)]
pub struct PlanarTaskPolicy {
    features: PlanarTaskFeatures,
    w: Vec<f64>,
    ranks: Vec<usize>,
}

/// Scratch of a [`PlanarTaskPolicy`] under a constraint: the features, the constraint, `T⁻¹`
/// and vectors.
#[derive(Debug)]
pub struct PlanarTaskWorkspace<W> {
    features: PlanarTaskScratch,
    constraint: ConstraintWorkspace<W>,
    inverse: PriorityInverse,
    secondary: Vec<f64>,
    tmp: Vec<f64>,
}

impl<W> PlanarTaskWorkspace<W> {
    /// The features' buffers of the last evaluation.
    pub fn features(&self) -> &PlanarTaskScratch {
        &self.features
    }

    /// The constraint's buffers of the last evaluation.
    pub fn constraint(&self) -> &ConstraintWorkspace<W> {
        &self.constraint
    }

    /// `[E_b E_s]` of the last evaluation.
    pub fn inverse(&self) -> &PriorityInverse {
        &self.inverse
    }

    /// `[κ; γ]` of the last [`PlanarTaskPolicy::evaluate`].
    pub fn secondary(&self) -> &[f64] {
        &self.secondary
    }
}

fn check_constraint<R: ConstraintRegressor>(
    features: &PlanarTaskFeatures,
    constraint: &ConstraintModel<R>,
) -> Result<()> {
    let n = features.dof();
    if constraint.regressor().action_dim() != n {
        return Err(PolicyError::DimensionMismatch {
            what: "constraint action length against the chain's dof",
            expected: n,
            found: constraint.regressor().action_dim(),
        });
    }
    if let Some(d) = constraint.regressor().state_dim()
        && d != n
    {
        return Err(PolicyError::DimensionMismatch {
            what: "constraint state length against the chain's dof (x = q)",
            expected: n,
            found: d,
        });
    }
    Ok(())
}

impl PlanarTaskPolicy {
    /// Lemma 3 (eq 36): `w_π = argmin Σ_i ‖E_s(x_i) Φ_s(x_i) w - y_i‖² + λ‖w‖²` with
    /// `y_i = N_i u_i - (E_b - A⁺) b̃_i` and `b̃_i = A(x_i) u_i`, over all demonstrations (in
    /// parallel), each under its own constraint (`constraints[d]` for `demos[d]`, or one
    /// constraint for all), solved by the rank-revealing least squares of the normal
    /// equations. This equals minimising `J2` (eq 24) over the policies of eq 37
    /// (Appendix C).
    ///
    /// With Note 1's orthonormal `Â`, `(E_b - A⁺) b̃ = -E_s J_s Âᵀ Â u`, which is how it is
    /// computed (the scaling of `A`'s rows does not matter).
    ///
    /// # Errors
    /// [`PolicyError::Empty`], dimension mismatches (also a constraint count that is neither 1
    /// nor the demonstration count), [`PolicyError::TooFewSamples`],
    /// [`PolicyError::InvalidOption`] (ridge), and at a named sample: a singular `T`, NaN
    /// samples, kinematic or constraint errors.
    pub fn fit<R: ConstraintRegressor>(
        features: PlanarTaskFeatures,
        demos: &[Samples<'_>],
        constraints: &[&ConstraintModel<R>],
        opts: FitOptions,
    ) -> Result<Self> {
        let mut shell = Self::checked_shell(features, demos, constraints, opts)?;
        shell.solve_all(demos, constraints, opts, false, None, None)?;
        Ok(shell)
    }

    /// Lemma 3 with the tool's motion first: `κ` is fitted as if there were no `η` rows
    /// (Lemma 3 under `T = [A; J^z]`), then `γ` by Lemma 3 with `κ` held fixed. With `η`
    /// regressors that explain little of the demonstrated redundancy (affine `γ` in a few
    /// joints against a person's posture), the joint fit of [`fit`](Self::fit) lets the
    /// unexplained part bias `κ` through the joint-space weighting of eq 36; here `κ` is the
    /// fit of the demonstrated tool motion alone and `γ` takes what is left. `J2` is then at
    /// least the joint fit's (which is its minimum), and `J^z π = κ` either way. Local models
    /// (`local`: [`fit_local`](Self::fit_local)'s per-field problems) or the global fit.
    ///
    /// # Errors
    /// As [`fit`](Self::fit) (or [`fit_local`](Self::fit_local)).
    pub fn fit_prioritised<R: ConstraintRegressor>(
        features: PlanarTaskFeatures,
        demos: &[Samples<'_>],
        constraints: &[&ConstraintModel<R>],
        opts: FitOptions,
        local: bool,
    ) -> Result<Self> {
        if local && features.fields().is_none() {
            return Err(PolicyError::InvalidOption {
                name: "receptive fields of a local fit",
                value: 0.0,
                hint: "the local fit needs locally weighted features (PlanarTaskFeatures::with_fields)",
            });
        }
        let kappa_only = features.without_eta();
        // About each demonstration's own circle: offsets between the demonstrations' circles
        // are not attraction onto the common one.
        let own_circles = match kappa_only.kappa {
            KappaBasis::Circle { .. } => Some(
                demos
                    .iter()
                    .map(|d| kappa_only.fit_circle(std::slice::from_ref(d)))
                    .collect::<Result<Vec<_>>>()?,
            ),
            _ => None,
        };
        let mut first = Self::checked_shell(kappa_only, demos, constraints, opts)?;
        first.solve_all(
            demos,
            constraints,
            opts,
            local,
            None,
            own_circles.as_deref(),
        )?;
        if let Some(own) = &own_circles {
            let wanders = demos
                .iter()
                .zip(own)
                .map(|(d, basis)| first.features.wander(d, *basis))
                .collect::<Result<Vec<_>>>()?;
            first.attract(&wanders);
        }
        let mut shell = Self::checked_shell(features, demos, constraints, opts)?;
        if shell.features.eta.is_empty() {
            return Ok(first);
        }
        shell.solve_all(demos, constraints, opts, local, Some(&first.w), None)?;
        Ok(shell)
    }

    /// Makes the circle of eq 39 attract: `w_r ≥ |w_t| / (ρ Θ_c)` in every model, where `Θ_c`
    /// is the loop phase over which the demonstrated distance to each demonstration's own
    /// circle decorrelates (its autocorrelation falls below 1/e; `wanders` from
    /// [`PlanarTaskFeatures::wander`] or [`CircleWander`](crate::CircleWander), one per
    /// demonstration), so that the run returns to the circle on the scale over which the
    /// demonstrator wandered off it. Least squares alone cannot give this: for a smooth
    /// stationary wander `f(t)`, `Σ f ḟ ≈ 0`, so the fitted `w_r` is noise about 0 (and a
    /// repelling circle when negative). `w_t` is kept: the two columns of `Φ_κ` are orthogonal
    /// at every `v`. Other bases are left as they are.
    pub fn attract(&mut self, wanders: &[DemoWander]) {
        let KappaBasis::Circle { radius, .. } = self.features.kappa else {
            return;
        };
        let Some(theta_c) = DemoWander::decorrelation_phase(wanders) else {
            return;
        };
        let p0 = self.features.params_per_model();
        for m in 0..self.w.len() / p0 {
            let (w_t, w_r) = (self.w[m * p0], self.w[m * p0 + 1]);
            self.w[m * p0 + 1] = w_r.max(w_t.abs() / (radius * theta_c));
        }
    }

    fn checked_shell<R: ConstraintRegressor>(
        features: PlanarTaskFeatures,
        demos: &[Samples<'_>],
        constraints: &[&ConstraintModel<R>],
        opts: FitOptions,
    ) -> Result<Self> {
        for c in constraints {
            check_constraint(&features, c)?;
        }
        if !(constraints.len() == 1 || constraints.len() == demos.len()) {
            return Err(PolicyError::DimensionMismatch {
                what: "constraints for the demonstrations (one, or one per demonstration)",
                expected: demos.len(),
                found: constraints.len(),
            });
        }
        if !(opts.ridge.is_finite() && opts.ridge >= 0.0) {
            return Err(PolicyError::InvalidOption {
                name: "ridge",
                value: opts.ridge,
                hint: "the ridge must be finite and non-negative",
            });
        }
        let n = features.dof();
        let p = features.num_params();
        let total: usize = demos.iter().map(Samples::len).sum();
        if total == 0 {
            return Err(PolicyError::Empty {
                what: "planar-task policy fit",
            });
        }
        for d in demos {
            check_samples(n, d)?;
        }
        let rows = total * n;
        if rows < p && opts.ridge == 0.0 {
            return Err(PolicyError::TooFewSamples {
                what: "planar-task policy fit".into(),
                rows,
                params: p,
            });
        }
        Ok(Self {
            features,
            w: vec![0.0; p],
            ranks: Vec::new(),
        })
    }

    /// The *local* fit of locally weighted planar-task models (as the earlier MATLAB
    /// implementations fit their local models): each model `m` solves Lemma 3's problem
    /// weighted by its unnormalised receptive-field weight,
    /// `min Σ_i ρ_m(x_i) ‖E_s Φ_s⁰(x_i) w_m - y_i‖²` (samples with `ρ_m < 1e-12` skipped), the
    /// models in parallel; the policy blends them with the normalised weights. One pass over
    /// the data, and `M` small solves instead of one of size `M p₀`: the fit that scales to 25
    /// models on 12 x 2000 samples. A model whose field saw too little data gets a rank below
    /// its parameter count (see [`ranks`](Self::ranks)) and the minimum-norm solution, never
    /// NaN.
    ///
    /// # Errors
    /// As [`fit`](Self::fit), and [`PolicyError::InvalidOption`] for features without
    /// receptive fields.
    pub fn fit_local<R: ConstraintRegressor>(
        features: PlanarTaskFeatures,
        demos: &[Samples<'_>],
        constraints: &[&ConstraintModel<R>],
        opts: FitOptions,
    ) -> Result<Self> {
        if features.fields().is_none() {
            return Err(PolicyError::InvalidOption {
                name: "receptive fields of a local fit",
                value: 0.0,
                hint: "the local fit needs locally weighted features (PlanarTaskFeatures::with_fields)",
            });
        }
        let mut shell = Self::checked_shell(features, demos, constraints, opts)?;
        shell.solve_all(demos, constraints, opts, true, None, None)?;
        Ok(shell)
    }

    /// Solves Lemma 3's normal equations; with `kappa` (the `κ` parameters of every model, from
    /// a fit without `η` rows), only the `γ` parameters, `κ` held fixed; with `bases`, each
    /// demonstration's regressors use its own `κ` basis.
    fn solve_all<R: ConstraintRegressor>(
        &mut self,
        demos: &[Samples<'_>],
        constraints: &[&ConstraintModel<R>],
        opts: FitOptions,
        local: bool,
        kappa: Option<&[f64]>,
        bases: Option<&[KappaBasis]>,
    ) -> Result<()> {
        let parts: Vec<Vec<NormalEquations>> = demos
            .par_iter()
            .enumerate()
            .map(|(i, d)| {
                let constraint = constraints[i.min(constraints.len() - 1)];
                match bases {
                    Some(b) => {
                        let mut own = self.features.clone();
                        own.kappa = b[i];
                        Self::lemma3_equations(&own, constraint, d, local)
                    }
                    None => Self::lemma3_equations(&self.features, constraint, d, local),
                }
            })
            .collect::<Result<_>>()?;
        let mut merged: Option<Vec<NormalEquations>> = None;
        for part in parts {
            match merged.as_mut() {
                None => merged = Some(part),
                Some(all) => {
                    for (a, b) in all.iter_mut().zip(&part) {
                        a.merge(b)?;
                    }
                }
            }
        }
        let solved = Self::from_lemma3_equations(
            self.features.clone(),
            &merged.unwrap_or_default(),
            opts,
            local,
            kappa,
        )?;
        self.w = solved.w;
        self.ranks = solved.ranks;
        Ok(())
    }

    /// Lemma 3's normal equations (eq 36) of the samples `d` of one demonstration under its
    /// `constraint`: one set for the global fit (`local = false`), or one per receptive field,
    /// weighted by its unnormalised weight, for the local fit (samples with weight below
    /// `1e-12` skipped). Sums over samples, so those of a recording's blocks merge
    /// ([`NormalEquations::merge`]) into the demonstration's, and those of all demonstrations
    /// into the fit's ([`from_lemma3_equations`](Self::from_lemma3_equations)).
    ///
    /// # Errors
    /// Dimension mismatches (samples or constraint against the chain), and at a named
    /// sample: a singular `T`, NaN samples, kinematic or constraint errors.
    pub fn lemma3_equations<R: ConstraintRegressor>(
        features: &PlanarTaskFeatures,
        constraint: &ConstraintModel<R>,
        d: &Samples<'_>,
        local: bool,
    ) -> Result<Vec<NormalEquations>> {
        Self::lemma3_equations_inner(features, constraint, d, local, None)
    }

    /// [`lemma3_equations`](Self::lemma3_equations), appending each sample's plane
    /// coordinates to `path` on the way: what [`PlanarTaskFeatures::plane_path`] gives,
    /// without evaluating the kinematics again.
    ///
    /// # Errors
    /// As [`lemma3_equations`](Self::lemma3_equations).
    pub fn lemma3_equations_along<R: ConstraintRegressor>(
        features: &PlanarTaskFeatures,
        constraint: &ConstraintModel<R>,
        d: &Samples<'_>,
        local: bool,
        path: &mut Vec<[f64; 2]>,
    ) -> Result<Vec<NormalEquations>> {
        Self::lemma3_equations_inner(features, constraint, d, local, Some(path))
    }

    fn lemma3_equations_inner<R: ConstraintRegressor>(
        features: &PlanarTaskFeatures,
        constraint: &ConstraintModel<R>,
        d: &Samples<'_>,
        local: bool,
        path: Option<&mut Vec<[f64; 2]>>,
    ) -> Result<Vec<NormalEquations>> {
        check_constraint(features, constraint)?;
        let n = features.dof();
        check_samples(n, d)?;
        if local && features.fields().is_none() {
            return Err(no_fields());
        }
        let p = if local {
            features.params_per_model()
        } else {
            features.num_params()
        };
        let shell = Self {
            features: features.clone(),
            w: Vec::new(),
            ranks: Vec::new(),
        };
        shell
            .accumulate(constraint, d, local, path)?
            .into_iter()
            .map(|(g, r)| NormalEquations::from_parts(p, g, r, d.len() * n))
            .collect()
    }

    /// The policy solving Lemma 3's merged normal equations (of
    /// [`lemma3_equations`](Self::lemma3_equations), one set for the global fit or one per
    /// receptive field for the local fit): what [`fit`](Self::fit) or
    /// [`fit_local`](Self::fit_local) give on all the samples at once, to rounding. With
    /// `kappa` (the `κ` parameters of every model, from a fit of
    /// [`without_eta`](PlanarTaskFeatures::without_eta) features), only the `γ` parameters are
    /// solved, `κ` held fixed: the second step of
    /// [`fit_prioritised`](Self::fit_prioritised).
    ///
    /// # Errors
    /// [`PolicyError::Empty`] without rows, [`PolicyError::DimensionMismatch`] for equations of
    /// other counts or sizes (or `kappa` of another length), [`PolicyError::TooFewSamples`],
    /// [`PolicyError::InvalidOption`] (ridge; features without fields for a local fit).
    pub fn from_lemma3_equations(
        features: PlanarTaskFeatures,
        equations: &[NormalEquations],
        opts: FitOptions,
        local: bool,
        kappa: Option<&[f64]>,
    ) -> Result<Self> {
        if !(opts.ridge.is_finite() && opts.ridge >= 0.0) {
            return Err(PolicyError::InvalidOption {
                name: "ridge",
                value: opts.ridge,
                hint: "the ridge must be finite and non-negative",
            });
        }
        if local && features.fields().is_none() {
            return Err(no_fields());
        }
        let (models, p) = if local {
            (features.models(), features.params_per_model())
        } else {
            (1, features.num_params())
        };
        if equations.len() != models {
            return Err(PolicyError::DimensionMismatch {
                what: "sets of Lemma 3 normal equations (one, or one per local model)",
                expected: models,
                found: equations.len(),
            });
        }
        if let Some(e) = equations.iter().find(|e| e.params() != p) {
            return Err(PolicyError::DimensionMismatch {
                what: "parameters of Lemma 3 normal equations",
                expected: p,
                found: e.params(),
            });
        }
        let (p0, nk) = (features.params_per_model(), features.kappa_basis().params());
        if let Some(k) = kappa
            && k.len() != features.models() * nk
        {
            return Err(PolicyError::DimensionMismatch {
                what: "fixed κ parameters (κ parameters per model times models)",
                expected: features.models() * nk,
                found: k.len(),
            });
        }
        let rows = equations.first().map_or(0, NormalEquations::rows);
        if rows == 0 {
            return Err(PolicyError::Empty {
                what: "planar-task policy fit",
            });
        }
        if rows < features.num_params() && opts.ridge == 0.0 {
            return Err(PolicyError::TooFewSamples {
                what: "planar-task policy fit".into(),
                rows,
                params: features.num_params(),
            });
        }
        let solved: Vec<(Vec<f64>, usize)> = equations
            .par_iter()
            .enumerate()
            .map(|(mi, e)| {
                let (g, r) = (e.g(), e.r());
                let Some(kappa) = kappa else {
                    return solve(p, g, r, opts);
                };
                // κ fixed (per model: the first `nk` of its `p0` parameters), γ solved from
                // the γ rows of the normal equations: G_γγ w_γ = r_γ - G_γκ w_κ.
                let mut w = vec![0.0; p];
                let mut fixed = vec![false; p];
                for m in 0..p / p0 {
                    let src = if local { mi } else { m };
                    for c in 0..nk {
                        w[m * p0 + c] = kappa[src * nk + c];
                        fixed[m * p0 + c] = true;
                    }
                }
                let sym = |i: usize, j: usize| if i <= j { g[i * p + j] } else { g[j * p + i] };
                let free: Vec<usize> = (0..p).filter(|&i| !fixed[i]).collect();
                let q = free.len();
                let mut gg = vec![0.0; q * q];
                let mut rg = vec![0.0; q];
                for (a, &i) in free.iter().enumerate() {
                    for (b, &j) in free.iter().enumerate() {
                        gg[a * q + b] = sym(i, j);
                    }
                    rg[a] = r[i]
                        - (0..p)
                            .filter(|&j| fixed[j])
                            .map(|j| sym(i, j) * w[j])
                            .sum::<f64>();
                }
                let (wg, rank) = solve(q, &gg, &rg, opts)?;
                for (a, &i) in free.iter().enumerate() {
                    w[i] = wg[a];
                }
                Ok((w, rank + (p - q)))
            })
            .collect::<Result<_>>()?;
        let mut out = Self {
            features,
            w: Vec::with_capacity(models * p),
            ranks: Vec::with_capacity(models),
        };
        for (w, rank) in solved {
            out.w.extend(w);
            out.ranks.push(rank);
        }
        Ok(out)
    }

    /// Normal equations of one demonstration: one set for the global fit (`local = false`),
    /// or one per receptive field, weighted by its unnormalised weight, for the local fit.
    fn accumulate<R: ConstraintRegressor>(
        &self,
        constraint: &ConstraintModel<R>,
        d: &Samples<'_>,
        local: bool,
        mut path: Option<&mut Vec<[f64; 2]>>,
    ) -> Result<Vec<(Vec<f64>, Vec<f64>)>> {
        let (n, m) = (self.features.dof(), self.features.secondary_dim());
        let p = if local {
            self.features.params_per_model()
        } else {
            self.features.num_params()
        };
        let models = if local { self.features.models() } else { 1 };
        let mut ws = self.workspace(constraint);
        let sparse = !local && self.features.models() > 2;
        let mut normals: Vec<Normal> = (0..models)
            .map(|_| Normal::new(n, p).sparse(sparse))
            .collect();
        let (mut q, mut u, mut y, mut design) =
            (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n * p]);
        let mut jsu = vec![0.0; m];
        for k in 0..d.len() {
            for i in 0..n {
                q[i] = d.x()[(i, k)];
                u[i] = d.u()[(i, k)];
            }
            if let Some(i) = u.iter().position(|v| !v.is_finite()) {
                return Err(PolicyError::NonFinite {
                    what: "u",
                    index: i,
                    value: u[i],
                }
                .at_sample(k));
            }
            self.prepare_with(constraint, &mut ws, &q, !local)
                .map_err(|e| e.at_sample(k))?;
            if let Some(p) = path.as_deref_mut() {
                p.push(ws.features.v);
            }
            // y = N u + E_s J_s Âᵀ Â u = u - ÂᵀÂu + E_s J_s (ÂᵀÂ u).
            let r = ws.constraint.rank();
            let a = &ws.constraint.a_orthonormal()[..r * n];
            ws.tmp.fill(0.0);
            for row in a.chunks_exact(n) {
                let c: f64 = row.iter().zip(&u).map(|(x, y)| x * y).sum();
                for (t, x) in ws.tmp.iter_mut().zip(row) {
                    *t += c * x;
                }
            }
            for (i, v) in jsu.iter_mut().enumerate() {
                *v = dot(&ws.features.j_s[i * n..(i + 1) * n], &ws.tmp);
            }
            ws.inverse.apply_secondary(&jsu, &mut y);
            for i in 0..n {
                y[i] += u[i] - ws.tmp[i];
            }
            // design = E_s Φ_s (n x p), or E_s Φ_s⁰ for the local fit.
            let es = ws.inverse.e_s();
            let phi = if local {
                &ws.features.phi0
            } else {
                &ws.features.phi_s
            };
            for i in 0..n {
                let row = &mut design[i * p..(i + 1) * p];
                row.fill(0.0);
                for c in 0..m {
                    let e = es[i * m + c];
                    if e != 0.0 {
                        for (dst, s) in row.iter_mut().zip(&phi[c * p..(c + 1) * p]) {
                            *dst += e * s;
                        }
                    }
                }
            }
            if local {
                let fields = self.features.fields.as_ref().expect("local fit has fields");
                for (mi, normal) in normals.iter_mut().enumerate() {
                    let rho = fields.weight(mi, &q);
                    if rho >= 1e-12 {
                        normal.add_rows(&design, &y, rho);
                    }
                }
            } else {
                normals[0].add_rows(&design, &y, 1.0);
            }
        }
        Ok(normals.into_iter().map(Normal::into_parts).collect())
    }

    /// A policy with given parameters `w_π`.
    ///
    /// # Errors
    /// Dimension mismatches or non-finite parameters.
    pub fn from_parameters(features: PlanarTaskFeatures, w: Vec<f64>) -> Result<Self> {
        if w.len() != features.num_params() {
            return Err(PolicyError::DimensionMismatch {
                what: "planar-task policy parameters",
                expected: features.num_params(),
                found: w.len(),
            });
        }
        if let Some(i) = w.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFinite {
                what: "planar-task policy parameters",
                index: i,
                value: w[i],
            });
        }
        Ok(Self {
            features,
            w,
            ranks: Vec::new(),
        })
    }

    /// The secondary tasks and regressors.
    pub fn features(&self) -> &PlanarTaskFeatures {
        &self.features
    }

    /// `w_π = (w_κ, w_γ)` per local model.
    pub fn parameters(&self) -> &[f64] {
        &self.w
    }

    /// Rank of the global fit's normal equations, or the sum over the local models' (0 for
    /// [`from_parameters`](Self::from_parameters)).
    pub fn rank(&self) -> usize {
        self.ranks.iter().sum()
    }

    /// Rank of each solve: one entry for [`fit`](Self::fit), one per local model for
    /// [`fit_local`](Self::fit_local) (below its parameter count: part of that model was not
    /// determined by the data and got the minimum-norm value).
    pub fn ranks(&self) -> &[usize] {
        &self.ranks
    }

    /// Scratch for evaluating under `constraint`.
    pub fn workspace<R: ConstraintRegressor>(
        &self,
        constraint: &ConstraintModel<R>,
    ) -> PlanarTaskWorkspace<R::Workspace> {
        let (n, m) = (self.features.dof(), self.features.secondary_dim());
        PlanarTaskWorkspace {
            features: self.features.workspace(),
            constraint: constraint.workspace(),
            inverse: PriorityInverse::new(constraint.s(), m, n),
            secondary: vec![0.0; m],
            tmp: vec![0.0; n],
        }
    }

    /// Evaluates the constraint, the secondary tasks and `T⁻¹` at `q`.
    fn prepare<R: ConstraintRegressor>(
        &self,
        constraint: &ConstraintModel<R>,
        ws: &mut PlanarTaskWorkspace<R::Workspace>,
        q: &[f64],
    ) -> Result<()> {
        self.prepare_with(constraint, ws, q, true)
    }

    /// [`prepare`](Self::prepare), forming the blended `Φ_s` only when `blended`
    /// (otherwise only `Φ_s⁰`, for the local fit).
    fn prepare_with<R: ConstraintRegressor>(
        &self,
        constraint: &ConstraintModel<R>,
        ws: &mut PlanarTaskWorkspace<R::Workspace>,
        q: &[f64],
        blended: bool,
    ) -> Result<()> {
        let n = self.features.dof();
        if q.len() != n {
            return Err(PolicyError::DimensionMismatch {
                what: "joint state length against the chain's dof",
                expected: n,
                found: q.len(),
            });
        }
        constraint.evaluate(&mut ws.constraint, q)?;
        // A constraint on the same chain's tool features has just evaluated them at `q`.
        let digest = self.features.chain.kinematics_digest();
        match constraint.kinematics(&ws.constraint) {
            Some((chain, data)) if chain.kinematics_digest() == digest => {
                self.features
                    .secondary_tasks_from(&mut ws.features, q, data)?;
            }
            _ => self.features.secondary_tasks(&mut ws.features, q)?,
        }
        if blended {
            self.features.regressors(&mut ws.features, q);
        } else {
            self.features.local_regressors(&mut ws.features, q);
        }
        let r = ws.constraint.rank();
        ws.inverse.compute_scheduled(
            ws.constraint.a_orthonormal(),
            r,
            &ws.features.j_s,
            self.features.damping,
        )?;
        Ok(())
    }

    /// Writes `[κ(x); γ(x)] = Φ_s(x) w` (the learnt tool speed on the surface and redundancy
    /// speeds, Figs 5-6) into `out` (length `m`), for a controller that builds its own
    /// `T_o` (eqs 42-43). No constraint is involved. No allocation.
    ///
    /// # Errors
    /// Dimension mismatches, kinematic errors.
    pub fn secondary(&self, ws: &mut PlanarTaskScratch, q: &[f64], out: &mut [f64]) -> Result<()> {
        let m = self.features.secondary_dim();
        if out.len() != m || q.len() != self.features.dof() {
            return Err(PolicyError::DimensionMismatch {
                what: "secondary output (m) or joint state (n) length",
                expected: if out.len() != m {
                    m
                } else {
                    self.features.dof()
                },
                found: if out.len() != m { out.len() } else { q.len() },
            });
        }
        self.features.evaluate_secondary(ws, q, &self.w, out)
    }

    /// Writes `π(x)` of eq 37 (eq 38 when the constraint has no task) under `constraint`
    /// into `out` (length `n`); `ws` then also holds `[κ; γ]`, `T⁻¹` and the constraint. No
    /// allocation.
    ///
    /// # Errors
    /// Dimension mismatches, a singular `T`, kinematic or constraint errors (NaN state); `out`
    /// is then zeroed.
    pub fn evaluate<R: ConstraintRegressor>(
        &self,
        constraint: &ConstraintModel<R>,
        ws: &mut PlanarTaskWorkspace<R::Workspace>,
        q: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        let res = self.evaluate_inner(constraint, ws, q, out);
        if res.is_err() {
            out.fill(0.0);
        }
        res
    }

    fn evaluate_inner<R: ConstraintRegressor>(
        &self,
        constraint: &ConstraintModel<R>,
        ws: &mut PlanarTaskWorkspace<R::Workspace>,
        q: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        let n = self.features.dof();
        if out.len() != n {
            return Err(PolicyError::DimensionMismatch {
                what: "policy output length",
                expected: n,
                found: out.len(),
            });
        }
        self.prepare(constraint, ws, q)?;
        let (m, p) = (self.features.secondary_dim(), self.features.num_params());
        for i in 0..m {
            ws.secondary[i] = dot(&ws.features.phi_s[i * p..(i + 1) * p], &self.w);
        }
        // (E_b - A⁺) b = -E_s J_s Âᵀ b̂: apply E_s to [κ; γ] - J_s Âᵀ b̂.
        let r = ws.constraint.rank();
        let a = &ws.constraint.a_orthonormal()[..r * n];
        let b = &ws.constraint.b_orthonormal()[..r];
        ws.tmp.fill(0.0);
        for (row, &bk) in a.chunks_exact(n).zip(b) {
            for (t, x) in ws.tmp.iter_mut().zip(row) {
                *t += bk * x;
            }
        }
        for i in 0..m {
            ws.secondary[i] -= dot(&ws.features.j_s[i * n..(i + 1) * n], &ws.tmp);
        }
        ws.inverse.apply_secondary(&ws.secondary, out);
        for i in 0..m {
            ws.secondary[i] += dot(&ws.features.j_s[i * n..(i + 1) * n], &ws.tmp);
        }
        Ok(())
    }

    /// This policy under `constraint`, as a [`Policy`] (for [`costs`](crate::costs) and the
    /// metrics).
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] when the constraint is not over the chain's joints.
    pub fn under<'a, R: ConstraintRegressor>(
        &'a self,
        constraint: &'a ConstraintModel<R>,
    ) -> Result<Constrained<'a, R>> {
        check_constraint(&self.features, constraint)?;
        Ok(Constrained {
            policy: self,
            constraint,
        })
    }
}

/// A [`PlanarTaskPolicy`] bound to one constraint ([`PlanarTaskPolicy::under`]).
#[derive(Debug, Clone, Copy)]
pub struct Constrained<'a, R> {
    policy: &'a PlanarTaskPolicy,
    constraint: &'a ConstraintModel<R>,
}

impl<R: ConstraintRegressor> Constrained<'_, R> {
    /// [`costs`](crate::costs) of this policy under its constraint, to the bit, evaluating the
    /// constraint once per sample (the policy's evaluation already holds it) instead of twice.
    ///
    /// # Errors
    /// As [`costs`](crate::costs).
    pub fn costs(&self, samples: &Samples<'_>) -> Result<Costs> {
        let (d, n, t) = (samples.state_dim(), samples.action_dim(), samples.len());
        if t == 0 {
            return Err(PolicyError::Empty { what: "costs" });
        }
        let mut ws = self.workspace();
        let mut acc = CostSums::new(d, n);
        for k in 0..t {
            acc.load(samples, k);
            let CostSums { x, pi, .. } = &mut acc;
            self.policy.evaluate(self.constraint, &mut ws, x, pi)?;
            acc.add(&ws.constraint);
        }
        Ok(acc.costs(t))
    }
}

impl<R: ConstraintRegressor> Policy for Constrained<'_, R> {
    type Workspace = PlanarTaskWorkspace<R::Workspace>;
    fn state_dim(&self) -> usize {
        self.policy.features.dof()
    }
    fn action_dim(&self) -> usize {
        self.policy.features.dof()
    }
    fn workspace(&self) -> Self::Workspace {
        self.policy.workspace(self.constraint)
    }
    fn evaluate(&self, ws: &mut Self::Workspace, x: &[f64], out: &mut [f64]) -> Result<()> {
        self.policy.evaluate(self.constraint, ws, x, out)
    }
}

/// Samples of `n`-joint states and actions.
fn check_samples(n: usize, d: &Samples<'_>) -> Result<()> {
    if d.action_dim() != n || d.state_dim() != n {
        return Err(PolicyError::DimensionMismatch {
            what: "sample state/action length against the chain's dof",
            expected: n,
            found: if d.action_dim() != n {
                d.action_dim()
            } else {
                d.state_dim()
            },
        });
    }
    Ok(())
}

fn no_fields() -> PolicyError {
    PolicyError::InvalidOption {
        name: "receptive fields of a local fit",
        value: 0.0,
        hint: "the local fit needs locally weighted features (PlanarTaskFeatures::with_fields)",
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

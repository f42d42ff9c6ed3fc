//! The learnt constraint `A(x) = w_A Φ_A(x)`, `b(x) = w_b Φ_b(x)` (eqs 15-16, estimated by eqs
//! 17-21) and everything it gives on data: Note 1's orthonormal rows, `N(x)`, `b̃ = A u`, the
//! task / null-space split (eqs 22-23) and the cost `J1` (eq 13).

use std::borrow::Cow;
use std::fmt;

use capl_linalg::faer::Mat;
use capl_linalg::{
    EigenGap, OrthonormalRows, RankTolerance, eigen_gap, gap_ratios, orthonormalise_constraint,
};

use crate::error::{ConstraintError, Result};
use crate::normals::{PLANAR_ROW_TOLERANCE, PlanarNormals};
use crate::regressor::ConstraintRegressor;
use crate::samples::Samples;
use crate::statistics::{Evaluator, SampleStatistics, check_dims};

/// How the constraint is estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimationOptions {
    /// The constraint count `s` (rows of `A`). `None`: chosen from the data — the number of
    /// rows they support ([`ConstraintDiagnosis::supported`]) when
    /// [`max_constraints`](Self::max_constraints) is given, otherwise the largest eigenvalue
    /// gap, which then must reach [`min_gap_ratio`](Self::min_gap_ratio). With `Some(s)` the
    /// gap is still analysed, and the diagnosis says whether the data agree (§3.2, §4.1).
    pub constraints: Option<usize>,
    /// The most constraints the task can have (e.g. 3 for a tool on a flat surface, §4.1),
    /// used when [`constraints`](Self::constraints) is `None`: `s` is then the number of rows
    /// the data support up to this maximum, or the maximum itself when no clear gap separates
    /// any rows (the diagnosis says so).
    pub max_constraints: Option<usize>,
    /// Ratio `λ_{s+1} / λ_s` that counts as a clear gap (default 10: an order of magnitude).
    pub min_gap_ratio: f64,
    /// Excitation tolerance of the normalisation `Q_a = mean Φ_A Φ_Aᵀ` (eq 20): regressor
    /// directions excited less than this (default `Relative(1e-6)` of the best-excited one, i.e.
    /// amplitudes below 1e-3 of it) carry no information and are dropped, as reported by
    /// [`ConstraintDiagnosis::dropped_rank`]. Without this, combinations such as the two of
    /// `J_T` that vanish while the tool stays exactly normal to a plane (§4.1 data from a
    /// simulator) give `0/0` eigenvalues that compete with the true constraints.
    pub excitation: RankTolerance,
    /// Rank tolerance of the remaining numerical decisions of the GEVP (default
    /// [`RankTolerance::Default`]).
    pub tolerance: RankTolerance,
    /// Rank tolerance when orthonormalising `A(x)` per sample (Note 1; default relative 1e-10).
    pub projection_tolerance: RankTolerance,
}

impl Default for EstimationOptions {
    fn default() -> Self {
        Self {
            constraints: None,
            max_constraints: None,
            min_gap_ratio: 10.0,
            excitation: RankTolerance::Relative(1e-6),
            tolerance: RankTolerance::Default,
            projection_tolerance: RankTolerance::Relative(1e-10),
        }
    }
}

impl EstimationOptions {
    /// Defaults with a given constraint count `s`.
    pub fn with_constraints(s: usize) -> Self {
        Self {
            constraints: Some(s),
            ..Self::default()
        }
    }
}

/// How well the data hold one candidate constraint row `θ = [w_A w_b]` (a generalised
/// eigenvector), against how much arbitrary motion violates it.
///
/// Both responses are relative, so rows of any scale compare: `data` is the RMS residual
/// `w_A Φ_A u - w_b Φ_b` over the samples divided by `‖w_A‖ · RMS ‖Φ_A u‖`; `random` is the
/// RMS of `w_A Φ_A v` for arbitrary (isotropic) joint motion `v` divided by
/// `‖w_A‖ · RMS ‖Φ_A v‖`, i.e. `√(w_A Q_a w_Aᵀ / (‖w_A‖² tr Q_a))` (eq 20's `Q_a`). A row
/// with a tiny `random` responds to no motion: the data cannot show it to be a constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowStrength {
    /// Relative RMS residual of the row on the data.
    pub data: f64,
    /// Relative RMS response of the row to arbitrary motion.
    pub random: f64,
    /// `data / random`: the fraction of arbitrary motion's violation that the data show (0:
    /// held exactly; near 1: no constraint at all). It is `√(λ tr Q_a / tr R_A)` for the
    /// row's eigenvalue `λ`, with `R_A = mean Φ_A u uᵀ Φ_Aᵀ`.
    pub ratio: f64,
}

impl RowStrength {
    /// The strength of an eigenpair with eigenvalue `lambda` whose `w_A` part has squared
    /// norm `w_norm_sq` and `w_A Q_a w_Aᵀ = 1` (the GEVP's normalisation), given `tr Q_a` and
    /// `tr R_A`.
    pub(crate) fn of(lambda: f64, w_norm_sq: f64, tr_q: f64, tr_r: f64) -> Self {
        let lambda = lambda.max(0.0);
        let (w, q, r) = (
            w_norm_sq.max(f64::MIN_POSITIVE),
            tr_q.max(f64::MIN_POSITIVE),
            tr_r.max(f64::MIN_POSITIVE),
        );
        Self {
            data: (lambda / (w * r)).sqrt(),
            random: (1.0 / (w * q)).sqrt().min(1.0),
            ratio: (lambda * q / r).sqrt(),
        }
    }
}

/// The data of an estimate, for the diagnosis: the finite eigenvalues (ascending), the squared
/// norms of their eigenvectors' `w_A` parts, `tr Q_a`, `tr R_A` and what was left out.
#[derive(Debug, Clone)]
pub(crate) struct Spectrum {
    pub(crate) eigenvalues: Vec<f64>,
    pub(crate) w_norm_sq: Vec<f64>,
    pub(crate) tr_q: f64,
    pub(crate) tr_r: f64,
    pub(crate) dropped_rank: usize,
    pub(crate) identities: usize,
    pub(crate) identity_response: Vec<f64>,
    pub(crate) identities_unknown: bool,
    pub(crate) samples: usize,
}

/// What the eigenvalues say about the estimate (§3.2 last paragraph, §4.1).
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintDiagnosis {
    /// The regressor's name ([`ConstraintRegressor::name`]).
    pub regressor: Cow<'static, str>,
    /// The constraint count used.
    pub s: usize,
    /// Whether `s` was given (`true`) or chosen from the gap.
    pub s_given: bool,
    /// Whether `s` was the caller's default rather than the user's choice, e.g. what the
    /// data support up to a task's maximum (reports only; set by callers, `false` from the
    /// estimation).
    pub s_defaulted: bool,
    /// All finite generalised eigenvalues, ascending: each is the mean squared residual
    /// `(1/T) Σ (θᵀ h)²` of its eigenvector under the normalisation `θᵀ Q θ = 1`.
    pub eigenvalues: Vec<f64>,
    /// The eigen-gap analysis against `s`.
    pub gap: EigenGap,
    /// Regressor directions never excited by the data (`w_A - rank Q_a`).
    pub dropped_rank: usize,
    /// Identities of the regressors at these states left out before the fit: combinations
    /// of `Φ_A`'s rows that respond to (almost) no motion, such as `x_Tᵀ ẋ_T = 0` of the
    /// planar regressors (eq 29). A candidate is a direction of `Q_a` among the regressors'
    /// structural identities (the left null space of `Φ_A(x)`) below a clear gap of `Q_a`'s
    /// spectrum. The candidates are left out when a row the fit would return responds to
    /// arbitrary motion no more than they do (within `√min_gap_ratio`): such a row is an
    /// identity, not a constraint. They are not counted as constraints (nor as missing ones).
    pub identities: usize,
    /// The relative response to arbitrary motion ([`RowStrength::random`]) of each identity
    /// left out.
    pub identity_response: Vec<f64>,
    /// The statistics carry no count of the regressors' identities (statistics files written
    /// before it was kept), so none were left out: the learnt rows may include identities.
    pub identities_unknown: bool,
    /// The strength of every eigenpair, in the order of [`eigenvalues`](Self::eigenvalues):
    /// the first `s` are the learnt rows'.
    pub strengths: Vec<RowStrength>,
    /// The number of rows the data support: the largest `k` (up to the task's maximum, or to
    /// a given `s`) after which the next eigenvalue is at least `min_gap_ratio` times larger,
    /// i.e. the `k` rows are held clearly better than any other combination; 0 when no such
    /// gap exists.
    pub supported: usize,
    /// For eq 29's planar-surface regressors: the surface normals the learnt rows imply
    /// (from the height row and from the tilt rows) and how far the rows of one flat surface
    /// lie from them; `None` for other regressors.
    pub planar: Option<PlanarNormals>,
    /// Samples used.
    pub samples: usize,
    /// `true` for `b = 0` (scaled SVD), `false` for the GEVP with a task.
    pub task_free: bool,
}

impl fmt::Display for ConstraintDiagnosis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "constraint '{}' from {} samples ({}): s = {} ({})",
            self.regressor,
            self.samples,
            if self.task_free {
                "b = 0, scaled SVD"
            } else {
                "b ≠ 0, constraint GEVP"
            },
            self.s,
            match (self.s_given, self.s_defaulted) {
                (true, false) => "given",
                (_, true) if self.supported == 0 || self.s_given =>
                    "the task's maximum for this chain: no clear eigenvalue gap below it",
                (_, true) => "what the data support, up to the task's maximum for this chain",
                (false, false) => "from the eigenvalue gap",
            }
        )?;
        let shown: Vec<String> = self
            .eigenvalues
            .iter()
            .take(self.s + 3)
            .map(|l| format!("{l:.3e}"))
            .collect();
        writeln!(
            f,
            "smallest eigenvalues: [{}{}]",
            shown.join(", "),
            if self.eigenvalues.len() > shown.len() {
                ", …"
            } else {
                ""
            }
        )?;
        if self.identities > 0 {
            let resp: Vec<String> = self
                .identity_response
                .iter()
                .map(|r| format!("{r:.1e}"))
                .collect();
            writeln!(
                f,
                "{} identities of the regressors at these states left out (they respond to almost \
                 no motion: relative response {}), not counted as constraints",
                self.identities,
                resp.join(", ")
            )?;
        }
        if self.identities_unknown {
            writeln!(
                f,
                "the statistics carry no count of the regressors' identities (written by an \
                 earlier capl): none were left out, so a learnt row may be one; compute the \
                 statistics again"
            )?;
        }
        if !self.strengths.is_empty() {
            let rows: Vec<String> = self
                .strengths
                .iter()
                .take(self.s)
                .map(|r| format!("{:.1} %", 100.0 * r.ratio))
                .collect();
            let next = self
                .strengths
                .get(self.s)
                .map(|r| format!("; the next candidate {:.1} %", 100.0 * r.ratio))
                .unwrap_or_default();
            writeln!(
                f,
                "row strength (the data's violation as a share of arbitrary motion's): {}{}",
                rows.join(", "),
                next
            )?;
            if self.supported < self.s {
                writeln!(
                    f,
                    "the data support {} of the {} rows: row(s) {}..={} are held no clearly better \
                     than other combinations, so they are not identifiable from these \
                     demonstrations",
                    self.supported,
                    self.s,
                    self.supported + 1,
                    self.s
                )?;
            }
        }
        if let Some(p) = &self.planar {
            let v = |n: &[f64; 3]| format!("[{:.4}, {:.4}, {:.4}]", n[0], n[1], n[2]);
            write!(f, "surface normal from the height row {}", v(&p.position))?;
            if let (Some(t), Some(a)) = (&p.tilt, p.angle) {
                write!(
                    f,
                    ", from the tilt rows {} ({:.2}° apart)",
                    v(t),
                    a.to_degrees()
                )?;
            }
            writeln!(f)?;
            if self.s >= 2 && !p.tilt_identified() {
                let [d1, d2] = p.structured_tilt_distance;
                writeln!(
                    f,
                    "the orientation constraints are not identifiable from these data: the tilt \
                     rows of the height row's normal lie {d1:.2} and {d2:.2} (of a unit row; \
                     within {PLANAR_ROW_TOLERANCE} counts as held) outside the learnt rows, \
                     which hold other rotations the demonstration also kept; demonstrate with \
                     the tool turning about its axis (by some ±30°) while wiping"
                )?;
            }
        }
        let fewer = self.gap.suggested.is_some_and(|k| k < self.s);
        if !self.strengths.is_empty() && (self.supported < self.s || fewer) {
            // The gap reading's advice (more regressors) does not apply to rows the data
            // cannot identify, nor when a clear gap follows the s-th row as well: say only
            // what the eigenvalues show.
            let g = self.gap;
            match g.suggested {
                Some(k) if self.supported >= self.s => write!(
                    f,
                    "the largest eigenvalue gap follows row {k} (ratio {:.3e}); the gap after \
                     row {} is clear too (ratio {:.3e})",
                    g.largest_ratio,
                    self.s,
                    g.ratio_at_expected.unwrap_or(f64::NAN)
                )?,
                Some(k) => write!(
                    f,
                    "{k} significantly small eigenvalue(s) (largest gap ratio {:.3e})",
                    g.largest_ratio
                )?,
                None => write!(
                    f,
                    "no clear eigen-gap (largest ratio {:.3e})",
                    g.largest_ratio
                )?,
            }
        } else {
            write!(f, "{}", self.gap)?;
        }
        if self.dropped_rank > 0 {
            write!(
                f,
                "\n{} regressor direction(s) never excited by the data: the regressors are \
                 redundant or the demonstrations lack variety",
                self.dropped_rank
            )?;
        }
        Ok(())
    }
}

/// A learnt constraint: `A(x) = w_A Φ_A(x)` (`s x n`) and `b(x) = w_b Φ_b(x)` (`s`).
///
/// Rows of `[w_A w_b]` are the `s` generalised eigenvectors of the smallest eigenvalues
/// (Lemma 2, eqs 18-20), `Q`-orthonormal (`w_A Q_a w_Aᵀ = I`, so the rows of `A(x)` have unit
/// RMS norm over the training data), each row's sign chosen so that its largest-magnitude
/// `w_A` entry is positive. Evaluation on new data goes through a [`ConstraintWorkspace`] and
/// does not allocate per sample.
#[derive(Debug, Clone)]
pub struct ConstraintModel<R> {
    regressor: R,
    w_a: Mat<f64>,
    w_b: Mat<f64>,
    diagnosis: ConstraintDiagnosis,
    projection_tolerance: RankTolerance,
}

impl<R: ConstraintRegressor> ConstraintModel<R> {
    /// Learns the constraint from accumulated statistics (e.g. merged across threads, files or
    /// windows).
    ///
    /// # Errors
    /// [`ConstraintError::Empty`], [`ConstraintError::TooFewSamples`] (with the minimum),
    /// [`ConstraintError::ZeroActions`], [`ConstraintError::ConstantActions`],
    /// [`ConstraintError::NoClearGap`] when `s` is not given and the eigenvalues show no gap,
    /// [`ConstraintError::InvalidConstraintCount`], [`ConstraintError::InvalidOption`] or a
    /// kernel error (e.g. no excited regressor direction at all).
    pub fn from_statistics(
        regressor: R,
        stats: &SampleStatistics,
        opts: EstimationOptions,
    ) -> Result<Self> {
        Self::check_gap_ratio(&opts)?;
        if stats.gevp().w_a() != regressor.w_a() || stats.gevp().w_b() != regressor.w_b() {
            return Err(ConstraintError::DimensionMismatch {
                what: "statistics (w_A + w_b) against the regressor",
                expected: regressor.w_a() + regressor.w_b(),
                found: stats.gevp().dim(),
            });
        }
        stats.ensure_informative()?;
        let q_a = stats.gevp().q_a_mean()?;
        let r = stats.gevp().r_mean()?;
        let tr_q: f64 = (0..q_a.nrows()).map(|i| q_a[(i, i)]).sum();
        let tr_r: f64 = (0..q_a.nrows()).map(|i| r[(i, i)]).sum();
        let (candidates, beyond) =
            identities_of(&q_a, stats.identities().unwrap_or(0), opts.min_gap_ratio)?;
        let mut eig = stats
            .gevp()
            .solve_excluding(opts.excitation, opts.tolerance, 0)?;
        // The candidates are left out when they would be taken as constraints: when one of
        // the rows a fit could return responds to arbitrary motion no more than the candidates
        // do (within √min_gap_ratio), or is nearer their response than the next direction's
        // (below the geometric mean of the two, across the gap). Otherwise the data resolve
        // them and they stay in: a true row keeps its small components along them.
        let mut identities = 0;
        let unexcited = eig.dropped_rank;
        if let Some(level) = candidates
            .iter()
            .copied()
            .reduce(f64::max)
            .map(|r| (r * opts.min_gap_ratio.sqrt()).max((r * beyond).sqrt()))
        {
            let rows = opts
                .constraints
                .or(opts.max_constraints)
                .unwrap_or(regressor.action_dim())
                .min(eig.eigenvalues.len());
            let identity_like = (0..rows).any(|k| {
                let w: f64 = (0..eig.w_a).map(|j| eig.eigenvectors[(j, k)].powi(2)).sum();
                RowStrength::of(eig.eigenvalues[k], w, tr_q, tr_r).random <= level
            });
            if identity_like {
                identities = candidates.len();
                eig = stats
                    .gevp()
                    .solve_excluding(opts.excitation, opts.tolerance, identities)?;
            }
        }
        // Candidates below the excitation tolerance have no eigenpair either way: they are
        // identities too, not directions the data failed to excite.
        if identities == 0 {
            identities = candidates.len().min(unexcited);
        }
        let identity_response: Vec<f64> = candidates.iter().take(identities).copied().collect();
        let w_a = eig.w_a;
        let w_norm_sq = (0..eig.eigenvalues.len())
            .map(|k| (0..w_a).map(|j| eig.eigenvectors[(j, k)].powi(2)).sum())
            .collect();
        let excited = eig.w_a - eig.dropped_rank;
        let spectrum = Spectrum {
            eigenvalues: eig.eigenvalues.clone(),
            w_norm_sq,
            tr_q,
            tr_r,
            // Directions below the excitation tolerance, apart from the identities.
            dropped_rank: (w_a - excited).saturating_sub(identities),
            identities: identities.min(w_a - excited),
            identity_response,
            identities_unknown: stats.identities().is_none()
                && !regressor.form().is_state_independent(),
            samples: stats.samples(),
        };
        Self::from_eigen(regressor, spectrum, opts, |s| {
            (eig.w_a_matrix(s), eig.w_b_matrix(s))
        })
    }

    /// Errors unless `opts.min_gap_ratio` is a usable eigen-gap ratio.
    pub(crate) fn check_gap_ratio(opts: &EstimationOptions) -> Result<()> {
        if opts.min_gap_ratio.is_finite() && opts.min_gap_ratio >= 1.0 {
            Ok(())
        } else {
            Err(ConstraintError::InvalidOption {
                name: "min_gap_ratio",
                value: opts.min_gap_ratio,
                hint: "the eigen-gap ratio must be finite and at least 1",
            })
        }
    }

    /// The common end of every estimate: the constraint count from the eigenvalues (given or
    /// from the gap), the `s` eigenvectors of the smallest eigenvalues from `take(s)` (as
    /// `(w_A, w_b)`, `s x w_A` and `s x w_b`), each row's sign fixed so that its largest `w_A`
    /// entry is positive, and the diagnosis.
    pub(crate) fn from_eigen(
        regressor: R,
        spectrum: Spectrum,
        opts: EstimationOptions,
        take: impl FnOnce(usize) -> (Mat<f64>, Mat<f64>),
    ) -> Result<Self> {
        let Spectrum {
            eigenvalues,
            w_norm_sq,
            tr_q,
            tr_r,
            dropped_rank,
            identities,
            identity_response,
            identities_unknown,
            samples,
        } = spectrum;
        let n = regressor.action_dim();
        let strengths: Vec<RowStrength> = eigenvalues
            .iter()
            .zip(&w_norm_sq)
            .map(|(&l, &w)| RowStrength::of(l, w, tr_q, tr_r))
            .collect();
        let cap = opts
            .constraints
            .or(opts.max_constraints)
            .unwrap_or(eigenvalues.len())
            .min(n);
        let supported = supported_rows(&eigenvalues, cap, opts.min_gap_ratio);
        // With a task's maximum, what the data support (the maximum when nothing is clear).
        let up_to_max = opts
            .max_constraints
            .map(|m| if supported > 0 { supported } else { m });
        let gap = eigen_gap(
            &eigenvalues,
            opts.constraints.or(up_to_max),
            opts.min_gap_ratio,
        )?;
        let s = match (opts.constraints.or(up_to_max), gap.suggested) {
            (Some(s), _) => s,
            (None, Some(k)) => k,
            (None, None) => {
                return Err(ConstraintError::NoClearGap {
                    eigenvalues,
                    largest_ratio: gap.largest_ratio,
                    min_ratio: opts.min_gap_ratio,
                });
            }
        };
        if s == 0 || s > eigenvalues.len() || s > n {
            return Err(ConstraintError::InvalidConstraintCount {
                s,
                available: eigenvalues.len(),
                n,
            });
        }
        let (mut w_a, mut w_b) = take(s);
        for i in 0..s {
            let (mut arg, mut best) = (0, 0.0f64);
            for j in 0..w_a.ncols() {
                if w_a[(i, j)].abs() > best {
                    (arg, best) = (j, w_a[(i, j)].abs());
                }
            }
            if w_a[(i, arg)] < 0.0 {
                for j in 0..w_a.ncols() {
                    w_a[(i, j)] = -w_a[(i, j)];
                }
                for j in 0..w_b.ncols() {
                    w_b[(i, j)] = -w_b[(i, j)];
                }
            }
        }
        let diagnosis = ConstraintDiagnosis {
            regressor: regressor.name(),
            s,
            s_given: opts.constraints.is_some(),
            s_defaulted: false,
            eigenvalues,
            gap,
            dropped_rank,
            identities,
            identity_response,
            identities_unknown,
            strengths,
            supported,
            planar: if regressor.is_planar_surface() {
                PlanarNormals::of(&w_a).ok()
            } else {
                None
            },
            samples,
            task_free: regressor.w_b() == 0,
        };
        Ok(Self {
            regressor,
            w_a,
            w_b,
            diagnosis,
            projection_tolerance: opts.projection_tolerance,
        })
    }

    /// Builds a model from known parameters (e.g. loaded from a file, or a ground truth):
    /// `w_a` is `s x w_A`, `w_b` is `s x w_b`. The diagnosis then has no eigenvalues.
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] for parameters that do not fit the regressor,
    /// [`ConstraintError::InvalidOption`] for non-finite parameters.
    pub fn from_parameters(
        regressor: R,
        w_a: Mat<f64>,
        w_b: Mat<f64>,
        projection_tolerance: RankTolerance,
    ) -> Result<Self> {
        let s = w_a.nrows();
        for (what, expected, found) in [
            (
                "columns of w_A against the regressor's w_A",
                regressor.w_a(),
                w_a.ncols(),
            ),
            (
                "columns of w_b against the regressor's w_b",
                regressor.w_b(),
                w_b.ncols(),
            ),
            ("rows of w_b against rows of w_A", s, w_b.nrows()),
        ] {
            if expected != found {
                return Err(ConstraintError::DimensionMismatch {
                    what,
                    expected,
                    found,
                });
            }
        }
        for m in [&w_a, &w_b] {
            for j in 0..m.ncols() {
                for i in 0..m.nrows() {
                    if !m[(i, j)].is_finite() {
                        return Err(ConstraintError::InvalidOption {
                            name: "constraint parameter",
                            value: m[(i, j)],
                            hint: "parameters must be finite",
                        });
                    }
                }
            }
        }
        let diagnosis = ConstraintDiagnosis {
            regressor: regressor.name(),
            s,
            s_given: true,
            s_defaulted: false,
            eigenvalues: Vec::new(),
            gap: eigen_gap(&[], Some(s), 1.0)?,
            dropped_rank: 0,
            identities: 0,
            identity_response: Vec::new(),
            identities_unknown: false,
            strengths: Vec::new(),
            supported: 0,
            planar: None,
            samples: 0,
            task_free: regressor.w_b() == 0,
        };
        Ok(Self {
            regressor,
            w_a,
            w_b,
            diagnosis,
            projection_tolerance,
        })
    }

    /// The model with another diagnosis (a model assembled from parameters that were learnt
    /// keeps the diagnosis of the fit behind them).
    pub(crate) fn with_diagnosis(mut self, diagnosis: ConstraintDiagnosis) -> Self {
        self.diagnosis = diagnosis;
        self
    }

    /// The regressor.
    pub fn regressor(&self) -> &R {
        &self.regressor
    }

    /// The constraint count `s`.
    pub fn s(&self) -> usize {
        self.w_a.nrows()
    }

    /// `w_A` (`s x w_A`, eq 15).
    pub fn w_a(&self) -> &Mat<f64> {
        &self.w_a
    }

    /// `w_b` (`s x w_b`, eq 16; zero columns for `b = 0`).
    pub fn w_b(&self) -> &Mat<f64> {
        &self.w_b
    }

    /// All eigenvalues (ascending); the first `s` were used.
    pub fn eigenvalues(&self) -> &[f64] {
        &self.diagnosis.eigenvalues
    }

    /// The eigenvalue diagnosis (`Display` explains it).
    pub fn diagnosis(&self) -> &ConstraintDiagnosis {
        &self.diagnosis
    }

    /// Scratch for evaluating this model; create one per thread and reuse it.
    pub fn workspace(&self) -> ConstraintWorkspace<R::Workspace> {
        let (s, n) = (self.s(), self.regressor.action_dim());
        ConstraintWorkspace {
            ev: Evaluator::new(&self.regressor, self.regressor.state_dim().unwrap_or(0)),
            s,
            n,
            a: vec![0.0; s * n],
            b: vec![0.0; s],
            a_hat: vec![0.0; s * n],
            b_hat: vec![0.0; s],
            rank: 0,
        }
    }

    /// Evaluates `A(x)`, `b(x)` and their orthonormalised form (Note 1) at state `x` into `ws`.
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] for a state of the wrong length,
    /// [`ConstraintError::NonFinite`] for a NaN state, the regressor's error, or
    /// [`ConstraintError::Linalg`] when the regressor produced NaN.
    pub fn evaluate(&self, ws: &mut ConstraintWorkspace<R::Workspace>, x: &[f64]) -> Result<()> {
        if let Some(d) = self.regressor.state_dim() {
            if x.len() != d {
                return Err(ConstraintError::DimensionMismatch {
                    what: "state length against the regressor",
                    expected: d,
                    found: x.len(),
                });
            }
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(ConstraintError::NonFinite {
                what: "x",
                row: i,
                sample: 0,
                value: x[i],
            });
        }
        let ev = &mut ws.ev;
        ev.x.clear();
        ev.x.extend_from_slice(x);
        self.regressor
            .evaluate(&mut ev.ws, &ev.x, ev.phi_a.as_mut(), &mut ev.phi_b)?;
        self.finish(ws)
    }

    /// The chain and its tool features at the state of the last successful
    /// [`evaluate`](Self::evaluate) into `ws`, when the regressor computes them
    /// ([`ConstraintRegressor::kinematics`]).
    pub fn kinematics<'w>(
        &'w self,
        ws: &'w ConstraintWorkspace<R::Workspace>,
    ) -> Option<(
        &'w capl_kinematics::SerialChain,
        &'w capl_kinematics::ChainData,
    )> {
        self.regressor.kinematics(&ws.ev.ws)
    }

    /// `A = w_A Φ_A`, `b = w_b Φ_b`, then Note 1, from the regressors already in `ws.ev`.
    fn finish(&self, ws: &mut ConstraintWorkspace<R::Workspace>) -> Result<()> {
        let (s, n) = (ws.s, ws.n);
        let (wa_cols, wb_cols) = (self.w_a.ncols(), self.w_b.ncols());
        for i in 0..s {
            for j in 0..n {
                let mut acc = 0.0;
                for k in 0..wa_cols {
                    acc += self.w_a[(i, k)] * ws.ev.phi_a[(k, j)];
                }
                ws.a[i * n + j] = acc;
            }
            let mut acc = 0.0;
            for k in 0..wb_cols {
                acc += self.w_b[(i, k)] * ws.ev.phi_b[k];
            }
            ws.b[i] = acc;
        }
        ws.a_hat.copy_from_slice(&ws.a);
        ws.b_hat.copy_from_slice(&ws.b);
        ws.rank =
            orthonormalise_constraint(&mut ws.a_hat, &mut ws.b_hat, n, self.projection_tolerance)?;
        Ok(())
    }

    /// `J1` (eq 13) of this constraint on `samples`: the mean of `‖Â(x) u - b̂(x)‖²` with
    /// Note 1's orthonormal rows, so that Lemma 1's `J = J1 + J2` holds and `J1` is in the
    /// units of `‖u‖²`.
    ///
    /// # Errors
    /// [`ConstraintError::Empty`] without samples, [`ConstraintError::DimensionMismatch`], or an
    /// evaluation error.
    pub fn j1(&self, samples: &Samples<'_>) -> Result<f64> {
        check_dims(&self.regressor, samples)?;
        if samples.is_empty() {
            return Err(ConstraintError::Empty { what: "J1" });
        }
        let mut ws = self.workspace();
        let mut sum = 0.0;
        for t in 0..samples.len() {
            ws.ev.load(&self.regressor, samples, t)?;
            self.finish(&mut ws)?;
            sum += ws.residual_sq(&ws.ev.u);
        }
        Ok(sum / samples.len() as f64)
    }

    /// Splits every action of `samples` into its task and null-space parts (eqs 22-23):
    /// returns `(ts_u, ns_u)`, both `n x T`, with `ns_u = N(x) u` and `ts_u = u - ns_u`.
    ///
    /// # Errors
    /// As [`j1`](Self::j1).
    pub fn split(&self, samples: &Samples<'_>) -> Result<(Mat<f64>, Mat<f64>)> {
        check_dims(&self.regressor, samples)?;
        let (n, t) = (samples.action_dim(), samples.len());
        let mut ts = Mat::zeros(n, t);
        let mut ns = Mat::zeros(n, t);
        let mut ws = self.workspace();
        let (mut ts_buf, mut ns_buf) = (vec![0.0; n], vec![0.0; n]);
        for k in 0..t {
            ws.ev.load(&self.regressor, samples, k)?;
            self.finish(&mut ws)?;
            let u = std::mem::take(&mut ws.ev.u);
            ws.split(&u, &mut ts_buf, &mut ns_buf);
            ws.ev.u = u;
            for i in 0..n {
                ts[(i, k)] = ts_buf[i];
                ns[(i, k)] = ns_buf[i];
            }
        }
        Ok((ts, ns))
    }
}

/// Reusable buffers for evaluating a [`ConstraintModel`] at one state (no allocation per call).
///
/// After [`ConstraintModel::evaluate`] it holds `A(x)`, `b(x)` and the orthonormalised `Â`, `b̂`
/// (Note 1), from which it gives `N(x)`, `b̃ = A u`, the action split and the residual.
pub struct ConstraintWorkspace<W> {
    ev: Evaluator<W>,
    s: usize,
    n: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    a_hat: Vec<f64>,
    b_hat: Vec<f64>,
    rank: usize,
}

impl<W> fmt::Debug for ConstraintWorkspace<W> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ConstraintWorkspace")
            .field("s", &self.s)
            .field("n", &self.n)
            .field("rank", &self.rank)
            .finish_non_exhaustive()
    }
}

impl<W> ConstraintWorkspace<W> {
    /// `A(x) = w_A Φ_A(x)`, `s x n` row-major (eq 15).
    pub fn a(&self) -> &[f64] {
        &self.a
    }

    /// `b(x) = w_b Φ_b(x)` (eq 16).
    pub fn b(&self) -> &[f64] {
        &self.b
    }

    /// `Â`: the first [`rank`](Self::rank) rows are orthonormal and span the rows of `A(x)`
    /// (Note 1); `s x n` row-major, remaining rows zero.
    pub fn a_orthonormal(&self) -> &[f64] {
        &self.a_hat
    }

    /// `b̂ = R⁻ᵀ b`, matching [`a_orthonormal`](Self::a_orthonormal).
    pub fn b_orthonormal(&self) -> &[f64] {
        &self.b_hat
    }

    /// Numerical rank of `A(x)`.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Action length `n`.
    pub fn action_dim(&self) -> usize {
        self.n
    }

    /// `Â u = b̂`: the orthonormal rows and task, on which every projection below is computed
    /// ([`OrthonormalRows`], the one kernel for them).
    pub fn orthonormal(&self) -> OrthonormalRows<'_> {
        OrthonormalRows::new(&self.a_hat, &self.b_hat[..self.rank], self.n)
    }

    /// Writes `N(x) = I - A⁺A = I - ÂᵀÂ` (eq 2) into `out`, `n x n` row-major.
    ///
    /// # Panics
    /// When `out.len() != n²`.
    pub fn null_space_projector(&self, out: &mut [f64]) {
        self.orthonormal().null_space_projector(out);
    }

    /// Writes `b̃ = A(x) u` (§3.2: the task that makes the constraint hold exactly) into `out`.
    ///
    /// # Panics
    /// When `u.len() != n` or `out.len() != s`.
    pub fn b_tilde(&self, u: &[f64], out: &mut [f64]) {
        let n = self.n;
        assert_eq!(u.len(), n, "action length");
        for (i, o) in out.iter_mut().enumerate() {
            *o = dot(&self.a[i * n..(i + 1) * n], u);
        }
    }

    /// Writes `ns_u = N(x) u` and `ts_u = u - ns_u` (eqs 22-23). Computed as
    /// `ns_u = u - Âᵀ(Â u)` without forming `N`.
    ///
    /// # Panics
    /// When a buffer is not of length `n`.
    pub fn split(&mut self, u: &[f64], ts_u: &mut [f64], ns_u: &mut [f64]) {
        self.orthonormal().split(u, ts_u, ns_u);
    }

    /// Writes the task-space action `A⁺ b = Âᵀ b̂` (eq 3 with the learnt `b`) into `out`.
    ///
    /// # Panics
    /// When `out.len() != n`.
    pub fn task_action(&self, out: &mut [f64]) {
        self.orthonormal().task_action(out);
    }

    /// `‖Â u - b̂‖²`: this sample's term of `J1` (eq 13) with orthonormal rows.
    ///
    /// # Panics
    /// When `u.len() != n`.
    pub fn residual_sq(&self, u: &[f64]) -> f64 {
        self.orthonormal().residual_sq(u)
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The number of rows the data support among the `cap` smallest eigenvalues: the largest
/// `k ≤ cap` with `λ_{k+1} / λ_k ≥ min_gap_ratio` (0 when there is none, or no eigenvalue
/// after the `cap`-th to compare with).
pub(crate) fn supported_rows(eigenvalues: &[f64], cap: usize, min_gap_ratio: f64) -> usize {
    let ratios = gap_ratios(eigenvalues);
    (1..=cap.min(ratios.len()))
        .rev()
        .find(|&k| ratios[k - 1] >= min_gap_ratio)
        .unwrap_or(0)
}

/// The candidate identities of a fit, least excited first, as their relative responses
/// `√(μ / tr Q_a)` to arbitrary motion: among the `structural` least excited directions of
/// `Q_a` (at most the left null space's dimension at the observed states), those below the
/// largest clear gap of `Q_a`'s spectrum there (a ratio of at least `min_gap_ratio` to the next
/// direction's excitation), and the response of the next direction, beyond the gap. Exactly
/// unexcited directions count too.
///
/// The per-state count alone would be too many when the regressors change with the state
/// (what is an identity at one pose is excited at another); the gap alone could take a
/// direction that is merely scaled small for one. Both together take what every state
/// leaves (nearly) unexcited; the caller leaves them out only when they would be taken as
/// constraints.
fn identities_of(q_a: &Mat<f64>, structural: usize, min_gap_ratio: f64) -> Result<(Vec<f64>, f64)> {
    let w_a = q_a.nrows();
    let structural = structural.min(w_a.saturating_sub(1));
    if structural == 0 {
        return Ok((Vec::new(), 0.0));
    }
    let sym = Mat::from_fn(w_a, w_a, |i, j| 0.5 * (q_a[(i, j)] + q_a[(j, i)]));
    let mu = sym
        .self_adjoint_eigenvalues(capl_linalg::faer::Side::Lower)
        .map_err(|_| capl_linalg::LinalgError::NoConvergence {
            what: "eigenvalues of Q_a (identities of the regressors)",
        })?;
    let mut mu: Vec<f64> = mu.into_iter().map(|v| v.max(0.0)).collect();
    mu.sort_by(f64::total_cmp);
    let tr: f64 = mu.iter().sum();
    let ratios = gap_ratios(&mu);
    let k = (1..=structural)
        .rev()
        .find(|&k| ratios[k - 1] >= min_gap_ratio)
        .unwrap_or(0);
    let response = |m: f64| (m / tr.max(f64::MIN_POSITIVE)).sqrt();
    Ok((
        mu[..k].iter().map(|&m| response(m)).collect(),
        response(mu[k]),
    ))
}

//! Streaming accumulation of the constraint statistics (eq 21) from samples through a
//! regressor, per demonstration, per window or per chunk, mergeable in any grouping.

use capl_linalg::faer::Mat;
use capl_linalg::{BlockWorkspace, ConstraintStatistics, LinalgError};
use rayon::prelude::*;

use crate::error::{ConstraintError, Result};
use crate::regressor::ConstraintRegressor;
use crate::samples::{Samples, col_slice, col_to};

/// Samples per parallel chunk. Fixed, so results do not depend on the thread count.
const CHUNK: usize = 8192;

/// The sufficient statistics of a set of samples for constraint learning: the GEVP statistics
/// `Σ h hᵀ`, `Σ Φ_A Φ_Aᵀ` (eqs 18, 20, 21) plus a summary of the actions (their energy
/// `Σ ‖u‖²`, and whether they are all zero or all identical, which no constraint can be learnt
/// from).
#[derive(Debug, Clone, PartialEq)]
pub struct SampleStatistics {
    h: ConstraintStatistics,
    actions: ActionSummary,
    identities: Option<usize>,
}

/// What no constraint can be learnt from: the action energy `Σ ‖u‖²`, and whether every action
/// equals the first.
#[derive(Debug, Clone, PartialEq)]
struct ActionSummary {
    sq_sum: f64,
    first: Vec<f64>,
    all_equal: bool,
}

impl ActionSummary {
    fn new() -> Self {
        Self {
            sq_sum: 0.0,
            first: Vec::new(),
            all_equal: true,
        }
    }

    fn note(&mut self, u: &[f64]) {
        self.sq_sum += u.iter().map(|v| v * v).sum::<f64>();
        if self.first.is_empty() {
            self.first.extend_from_slice(u);
        } else if self.all_equal && self.first != u {
            self.all_equal = false;
        }
    }

    fn merge(&mut self, other: &Self) {
        self.sq_sum += other.sq_sum;
        if self.first.is_empty() {
            self.first.clone_from(&other.first);
            self.all_equal = other.all_equal;
        } else if !other.first.is_empty() {
            self.all_equal = self.all_equal && other.all_equal && self.first == other.first;
        }
    }
}

/// Per-thread buffers for evaluating a regressor on samples, created once.
pub(crate) struct Evaluator<W> {
    pub(crate) ws: W,
    pub(crate) x: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) phi_a: Mat<f64>,
    pub(crate) phi_b: Vec<f64>,
    /// Block buffers of the statistics, sized on first use (evaluation alone never needs them).
    block: BlockWorkspace,
    /// The regressor's identities ([`left_null_dim`]) at the first state this evaluator
    /// pushed: probed once per evaluator, so the per-sample loop never decomposes `Φ_A`.
    identities: Option<usize>,
}

impl<W> Evaluator<W> {
    pub(crate) fn new<R: ConstraintRegressor<Workspace = W>>(reg: &R, state_dim: usize) -> Self {
        Self {
            ws: reg.workspace(),
            x: vec![0.0; state_dim],
            u: vec![0.0; reg.action_dim()],
            phi_a: Mat::zeros(reg.w_a(), reg.action_dim()),
            phi_b: vec![0.0; reg.w_b()],
            block: BlockWorkspace::default(),
            identities: None,
        }
    }

    /// Loads sample `t` into `x`, `u` and evaluates `Φ_A`, `Φ_b`.
    pub(crate) fn load<R: ConstraintRegressor<Workspace = W>>(
        &mut self,
        reg: &R,
        samples: &Samples<'_>,
        t: usize,
    ) -> Result<()> {
        if self.x.len() != samples.state_dim() {
            // Regressors without a fixed state length: sized on first use, then reused.
            self.x.resize(samples.state_dim(), 0.0);
        }
        col_to(samples.x_at(t), &mut self.x);
        col_to(samples.u_at(t), &mut self.u);
        reg.evaluate(&mut self.ws, &self.x, self.phi_a.as_mut(), &mut self.phi_b)
    }
}

/// Errors unless the samples fit the regressor's state and action sizes.
pub(crate) fn check_dims<R: ConstraintRegressor>(reg: &R, samples: &Samples<'_>) -> Result<()> {
    if samples.action_dim() != reg.action_dim() {
        return Err(ConstraintError::DimensionMismatch {
            what: "action length against the regressor",
            expected: reg.action_dim(),
            found: samples.action_dim(),
        });
    }
    if let Some(d) = reg.state_dim() {
        if samples.state_dim() != d {
            return Err(ConstraintError::DimensionMismatch {
                what: "state length against the regressor",
                expected: d,
                found: samples.state_dim(),
            });
        }
    }
    Ok(())
}

/// A [`SampleStatistics`] as plain numbers, to store and restore exactly: the GEVP statistics'
/// parts and the action summary.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleStatisticsParts {
    /// The GEVP statistics (`Σ h hᵀ`, `Σ Φ_A Φ_Aᵀ`).
    pub h: capl_linalg::StatisticsParts,
    /// `Σ ‖u‖²`.
    pub action_sq_sum: f64,
    /// The first action (empty without samples).
    pub first_action: Vec<f64>,
    /// Whether every action equals the first.
    pub all_equal: bool,
    /// The regressor's identities at the probed states ([`SampleStatistics::identities`]);
    /// `None` when no state was probed (statistics files written before it was kept).
    pub identities: Option<usize>,
}

impl SampleStatistics {
    /// The statistics as plain numbers ([`SampleStatisticsParts`]).
    pub fn to_parts(&self) -> SampleStatisticsParts {
        SampleStatisticsParts {
            h: self.h.to_parts(),
            action_sq_sum: self.actions.sq_sum,
            first_action: self.actions.first.clone(),
            all_equal: self.actions.all_equal,
            identities: self.identities,
        }
    }

    /// Statistics from stored parts, the same to the bit.
    ///
    /// # Errors
    /// [`ConstraintError::Linalg`] for parts that do not fit together or are not finite.
    pub fn from_parts(p: SampleStatisticsParts) -> Result<Self> {
        if !p.action_sq_sum.is_finite() || p.first_action.iter().any(|v| !v.is_finite()) {
            return Err(ConstraintError::InvalidOption {
                name: "stored action summary",
                value: p.action_sq_sum,
                hint: "finite sums, as statistics files hold them",
            });
        }
        Ok(Self {
            h: ConstraintStatistics::from_parts(p.h)?,
            actions: ActionSummary {
                sq_sum: p.action_sq_sum,
                first: p.first_action,
                all_equal: p.all_equal,
            },
            identities: p.identities,
        })
    }

    /// Empty statistics for `reg`.
    ///
    /// # Errors
    /// [`ConstraintError::Linalg`] when `reg.w_a()` is zero.
    pub fn new<R: ConstraintRegressor>(reg: &R) -> Result<Self> {
        Ok(Self {
            h: ConstraintStatistics::new(reg.w_a(), reg.w_b())?,
            actions: ActionSummary::new(),
            identities: None,
        })
    }

    /// Statistics of all `samples` through `reg`, accumulated in parallel over fixed chunks of
    /// 8192 samples and merged in order (so the result does not depend on the thread count).
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] when the samples do not fit the regressor,
    /// [`ConstraintError::RegressorNonFinite`] (with the sample index) when the regressor
    /// produces NaN, or the regressor's own error.
    pub fn from_samples<R: ConstraintRegressor>(reg: &R, samples: &Samples<'_>) -> Result<Self> {
        check_dims(reg, samples)?;
        let t = samples.len();
        if t <= CHUNK {
            let mut out = Self::new(reg)?;
            let mut ev = Evaluator::new(reg, samples.state_dim());
            out.push_range(reg, &mut ev, samples, 0, t)?;
            return Ok(out);
        }
        let chunks: Vec<Self> = (0..t.div_ceil(CHUNK))
            .into_par_iter()
            .map_init(
                || Evaluator::new(reg, samples.state_dim()),
                |ev, c| {
                    let mut out = Self::new(reg)?;
                    out.push_range(reg, ev, samples, c * CHUNK, ((c + 1) * CHUNK).min(t))?;
                    Ok(out)
                },
            )
            .collect::<Result<_>>()?;
        let mut it = chunks.into_iter();
        let mut out = it.next().map_or_else(|| Self::new(reg), Ok)?;
        for c in it {
            out.merge(&c)?;
        }
        Ok(out)
    }

    /// Adds samples `start..end` using the caller's evaluator (no allocation per sample).
    pub(crate) fn push_range<R: ConstraintRegressor>(
        &mut self,
        reg: &R,
        ev: &mut Evaluator<R::Workspace>,
        samples: &Samples<'_>,
        start: usize,
        end: usize,
    ) -> Result<()> {
        let map_err = |e: LinalgError, t: usize| match e {
            LinalgError::NonFinite { what, .. } => ConstraintError::RegressorNonFinite {
                regressor: reg.name().into_owned(),
                what: if what == "Φ_b" { "Φ_b" } else { "Φ_A" },
                sample: t,
            },
            other => other.into(),
        };
        if reg.form().is_state_independent() {
            if start < end {
                ev.load(reg, samples, start)?;
                let k = *ev
                    .identities
                    .get_or_insert_with(|| left_null_dim(ev.phi_a.as_ref()));
                self.note_identities(k);
                let before = self.h.samples() as usize;
                self.h
                    .push_samples_fixed_phi(
                        ev.phi_a.as_ref(),
                        &ev.phi_b,
                        samples.u().subcols(start, end - start),
                    )
                    .map_err(|e| {
                        let done = self.h.samples() as usize - before;
                        map_err(e, start + done)
                    })?;
                for t in start..end {
                    match samples.u_at(t).try_as_col_major() {
                        Some(c) => self.actions.note(c.as_slice()),
                        None => {
                            col_to(samples.u_at(t), &mut ev.u);
                            self.actions.note(&ev.u);
                        }
                    }
                }
            }
            return Ok(());
        }
        // Block sums through matrix products (`BlockWorkspace`); the buffers are taken out of
        // the evaluator for the loop (sized once per evaluator) and put back.
        let (w_a, w_b, n) = (reg.w_a(), reg.w_b(), reg.action_dim());
        let mut block = std::mem::take(&mut ev.block);
        if !block.fits(w_a, w_b, n) {
            block = BlockWorkspace::new(w_a, w_b, n);
        }
        let result = (|| {
            let mut push = self.h.block_push(&mut block)?;
            if ev.x.len() != samples.state_dim() {
                ev.x.resize(samples.state_dim(), 0.0);
            }
            let Evaluator {
                ws,
                x: x_buf,
                u: u_buf,
                phi_a,
                phi_b,
                identities,
                ..
            } = &mut *ev;
            for t in start..end {
                // x and u read in place when the samples' columns are contiguous (no copy).
                let x = col_slice(samples.x_at(t), x_buf);
                reg.evaluate(ws, x, phi_a.as_mut(), phi_b)?;
                if identities.is_none() {
                    *identities = Some(left_null_dim(phi_a.as_ref()));
                }
                let u = col_slice(samples.u_at(t), u_buf);
                push.push_sample(phi_a.as_ref(), u, phi_b)
                    .map_err(|e| map_err(e, t))?;
                self.actions.note(u);
            }
            Ok(())
        })();
        ev.block = block;
        if start < end {
            if let Some(k) = ev.identities {
                self.note_identities(k);
            }
        }
        result
    }

    /// Notes a probed count of the regressor's identities (see
    /// [`identities`](Self::identities)): the smallest count seen is kept.
    fn note_identities(&mut self, k: usize) {
        self.identities = Some(self.identities.map_or(k, |m| m.min(k)));
    }

    /// The regressor's identities at the observed states: the dimension of the left null
    /// space of `Φ_A(x)` (combinations `w` with `w Φ_A(x) = 0`, which every motion satisfies),
    /// the smallest over the states probed (the first state of each pass over samples, and
    /// merged statistics keep the smallest: the generic count, not a singular pose's). `None`
    /// before any sample.
    ///
    /// For the planar regressors `J_T` (eq 29) of an arm with a wrist this is 3 (`x_Tᵀ ẋ_T`,
    /// `y_Tᵀ ẏ_T` and `x_Tᵀ ẏ_T + y_Tᵀ ẋ_T` vanish for every motion); for `Φ_A = I` it is 0.
    pub fn identities(&self) -> Option<usize> {
        self.identities
    }

    /// Adds the statistics of disjoint data (another demonstration, window or chunk).
    ///
    /// # Errors
    /// [`ConstraintError::Linalg`] when the regressor sizes differ.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        self.h.merge(&other.h)?;
        self.actions.merge(&other.actions);
        self.identities = match (self.identities, other.identities) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        Ok(())
    }

    /// The GEVP statistics.
    pub fn gevp(&self) -> &ConstraintStatistics {
        &self.h
    }

    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.h.samples() as usize
    }

    /// Mean squared action `(1/T) Σ ‖u‖²` (0 without samples).
    pub fn mean_action_sq(&self) -> f64 {
        if self.samples() == 0 {
            0.0
        } else {
            self.actions.sq_sum / self.samples() as f64
        }
    }

    /// Errors when nothing can be learnt: no samples, fewer samples than unknowns, all-zero or
    /// all-identical actions.
    pub(crate) fn ensure_informative(&self) -> Result<()> {
        let t = self.samples();
        if t == 0 {
            return Err(ConstraintError::Empty {
                what: "constraint estimation",
            });
        }
        let d = self.h.dim();
        if t < d {
            return Err(ConstraintError::TooFewSamples {
                what: "constraint estimation",
                samples: t,
                minimum: d,
            });
        }
        if self.actions.sq_sum == 0.0 {
            return Err(ConstraintError::ZeroActions { samples: t });
        }
        if self.actions.all_equal {
            return Err(ConstraintError::ConstantActions { samples: t });
        }
        Ok(())
    }
}

/// Relative singular-value tolerance below which a direction of `Φ_A(x)` counts as exactly
/// unexcited at that state: well above the rounding of a regressor's evaluation (about
/// `1e-16` of its largest singular value), far below any physical response.
const IDENTITY_TOLERANCE: f64 = 1e-9;

/// `w_A - rank Φ_A(x)`: the dimension of the combinations of the regressor's rows that no
/// motion excites at this state.
pub(crate) fn left_null_dim(phi_a: capl_linalg::faer::MatRef<'_, f64>) -> usize {
    let (w_a, n) = (phi_a.nrows(), phi_a.ncols());
    if w_a == 0 {
        return 0;
    }
    let Ok(sv) = phi_a.singular_values() else {
        return 0;
    };
    let largest = sv.iter().copied().fold(0.0f64, f64::max);
    if largest <= 0.0 {
        return w_a;
    }
    let rank = sv
        .iter()
        .filter(|&&v| v > IDENTITY_TOLERANCE * largest)
        .count();
    w_a - rank.min(w_a.min(n))
}

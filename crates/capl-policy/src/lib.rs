//! Null-space policy learning, the second stage of constraint-aware policy learning (Armesto et
//! al., IJRR 2018, §3.3-3.4), and the DPL baseline (eq 6).
//!
//! With each sample's null-space projector `N_i` (from a constraint learnt by
//! `capl-constraint`, or known), a linear-in-parameter policy `π(x) = Ψ(x) w` is fitted by
//! minimising `J2 = Σ_i ‖N_i u_i - N_i Ψ(x_i) w‖²` (eq 24): one policy common to demonstrations
//! under different constraints.
//!
//! | concept | paper | item |
//! |---|---|---|
//! | regressors `Ψ(x)` | eq 26 | [`PolicyFeatures`], [`LinearFeatures`] |
//! | locally weighted models | eq 25 | [`LocallyWeightedFeatures`] (global fit [`LinearPolicy::fit`], local fit [`LinearPolicy::fit_local`]) |
//! | samples with projectors; DPL's `N = I` | eqs 22, 24, 6 | [`ProjectedSamples`] |
//! | the fit's sums, merged across chunks, files or machines | eq 24 | [`NormalEquations`], [`LinearPolicy::normal_equations`], [`LinearPolicy::fit_normal_equations`] |
//! | one pass under a state-independent constraint: the fit and costs from moments | eqs 11, 14, 24 | [`LinearMoments`] |
//! | `J`, `J1`, `J2`; NUPE, NPPE, NCPE | eqs 11, 13, 14 | [`costs`], [`nupe`], [`nppe`], [`ncpe`] |
//! | planar-task policy: plane frame, `J^z`, `κ`, `γ`, `T⁻¹`, Lemma 3, eq 37 | §4.2, eqs 32-39 | [`PlanarTaskPolicy`], [`PlanarTaskFeatures`], [`PlaneFrame`], [`KappaBasis`] |
//! | the planar-task policy from sums: the circle's moments, coverage and wander, Lemma 3's equations | eqs 36, 39 | [`CircleMoments`], [`CircleCoverage`], [`CircleWander`], [`PlanarTaskPolicy::lemma3_equations`] (and [`lemma3_equations_along`](PlanarTaskPolicy::lemma3_equations_along) with the plane path), [`PlanarTaskPolicy::from_lemma3_equations`] |
//! | model files: versioned JSON, atomic, robot checks | — | [`LearnedPolicy`] |

mod circle;
pub mod error;
mod features;
mod metrics;
mod model_file;
mod moments;
mod planar;
mod policy;
mod projected;

/// Re-exported from capl-constraint, where the regressors live (the model file names them).
pub use capl_constraint::{AnyRegressor, AnyRegressorWorkspace};
pub use circle::{CircleCoverage, CircleMoments, CircleWander, DemoWander};
pub use error::{PolicyError, Result};
pub use features::{
    LinearFeatures, LocallyWeightedFeatures, LocallyWeightedScratch, PolicyFeatures, RbfFeatures,
};
pub use metrics::{Costs, costs, ncpe, nppe, nupe};
pub use model_file::{
    ConstraintSpec, DemoCosts, FieldsSpec, LearnedPolicy, LoadedPolicy, LoadedUnder,
    LoadedUnderWorkspace, MODEL_FORMAT, MODEL_SIZE_LIMIT, MODEL_VALUE_LIMIT, MODEL_VERSION,
    PolicySpec, RegressorSpec, RobotInfo, TrainingSummary, constraint_spec, local_constraint_spec,
};
pub use moments::LinearMoments;
pub use planar::{
    Constrained, KappaBasis, PlanarTaskFeatures, PlanarTaskPolicy, PlanarTaskScratch,
    PlanarTaskWorkspace, PlaneFrame,
};
pub use policy::{FitOptions, LinearPolicy, NormalEquations, Policy, PolicyWorkspace};
pub use projected::ProjectedSamples;

//! Closed-form learning of Pfaffian constraints `A(x) u = b(x)` from demonstrations (Armesto et
//! al., "Constraint-aware learning of policies by demonstration", IJRR 2018, §3.2, §4.1, §7.2).
//!
//! The first learning stage of constraint-aware policy learning: from states `x` and actions `u`
//! (joint positions and velocities), estimate `A(x) = w_A Φ_A(x)` and `b(x) = w_b Φ_b(x)`
//! (eqs 15-16) by the generalised eigenvalue problem of Lemma 2 (eqs 17-21), or the scaled SVD
//! when `b = 0`; then split every action into task and null-space parts (eqs 22-23) for the
//! policy fit of `capl-policy`.
//!
//! | concept | paper | item |
//! |---|---|---|
//! | regressors `Φ_A`, `Φ_b` | eqs 15-16 | [`ConstraintRegressor`] |
//! | the built-in regressors as one type (what a model file names) | - | [`AnyRegressor`] |
//! | `Φ_A = I`, no task | §6.1 | [`Constant`] |
//! | `Φ_A = J_T`, `Φ_b = [p_T; x_T; y_T; 1]` | eqs 29-30 | [`PlanarSurface`] |
//! | locally weighted regressors, receptive fields | §3.4, eq 25 | [`LocallyWeighted`], [`ReceptiveFields`] |
//! | streaming, mergeable statistics | eqs 18, 20, 21 | [`SampleStatistics`] |
//! | the estimate, `N(x)`, split, `J1` | eqs 13, 22-23, Note 1 | [`ConstraintModel`], [`ConstraintWorkspace`] |
//! | constraint count and diagnosis, each row's strength | §3.2, §4.1 | [`ConstraintDiagnosis`], [`RowStrength`] |
//! | the surface normals of a planar constraint | eq 29 | [`PlanarNormals`] |
//! | similarity `J_{1,k,l}` | eq 46 | [`similarity_matrix`] (or [`similarity_from_statistics`]), [`window_similarity`] |
//! | automatic segmentation (beyond the paper) | §7.2 | [`segment`], [`merge_segments`], [`segment_and_merge`], [`boundary_score`] |
//!
//! The crate works on plain samples ([`Samples`]: borrowed `faer` matrices, one column per
//! sample); it knows nothing of file formats.
//!
//! ```
//! use capl_constraint::{Constant, ConstraintModel, EstimationOptions, Samples};
//! use capl_linalg::faer::Mat;
//!
//! // A particle on the plane through the origin with normal n = (0, -sin 60°, cos 60°) (§6.1).
//! let (s60, c60) = (60f64.to_radians().sin(), 60f64.to_radians().cos());
//! let (e1, e2) = ([1.0, 0.0, 0.0], [0.0, c60, s60]); // orthonormal basis of the plane
//! let x = Mat::from_fn(3, 500, |i, t| {
//!     let th = t as f64 / 500.0 * std::f64::consts::TAU;
//!     th.cos() * e1[i] + th.sin() * e2[i]
//! });
//! let u = Mat::from_fn(3, 500, |i, t| {
//!     let th = t as f64 / 500.0 * std::f64::consts::TAU;
//!     (-th.sin() * e1[i] + th.cos() * e2[i]) * std::f64::consts::TAU / 5.0
//! });
//! let demo = Samples::new(x.as_ref(), u.as_ref()).unwrap();
//! let model = ConstraintModel::fit(Constant::new(3), &[demo], EstimationOptions::default()).unwrap();
//! assert_eq!(model.s(), 1); // one constraint, found from the eigenvalue gap
//! let w = model.w_a(); // the normal, signed so that its largest entry is positive
//! assert!((w[(0, 1)] - s60).abs() < 1e-9 && (w[(0, 2)] + c60).abs() < 1e-9);
//! ```

mod any;
mod constant;
pub mod error;
mod fields;
mod fit;
mod local;
mod model;
mod normals;
mod regressor;
mod robust;
mod samples;
mod segment;
mod similarity;
mod statistics;

pub use any::{AnyRegressor, AnyRegressorWorkspace};
pub use error::{ConstraintError, Result};
pub use fields::{KMeansOptions, ReceptiveFields};
pub use local::{LocalFit, LocallyWeighted, LocallyWeightedWorkspace, fit_local};
pub use model::{
    ConstraintDiagnosis, ConstraintModel, ConstraintWorkspace, EstimationOptions, RowStrength,
};
pub use normals::{PLANAR_ROW_TOLERANCE, PlanarNormals};
pub use regressor::{
    Constant, ConstraintRegressor, FnRegressor, PlanarSurface, RegressorFn, RegressorForm,
};
pub use robust::{RobustLoss, RobustOptions, RobustReport, fit_robust};
pub use samples::Samples;
pub use segment::{
    BoundaryScore, GROUP_RELATIVE, Segment, SegmentOptions, Segmentation, StreamThresholds,
    WindowLabel, WindowReason, boundary_score, merge_segments, segment, segment_and_merge,
    window_reasons,
};
pub use similarity::{
    SimilarityMatrix, WindowOptions, WindowSimilarity, similarity_from_statistics,
    similarity_matrix, window_similarity,
};
pub use statistics::{SampleStatistics, SampleStatisticsParts};

//! `results.json` as types: what each experiment measured, written by serde and read by the
//! summary and the tests through fields (a renamed or missing result is a compile error, not
//! a NaN). Non-finite values are written as `null`.

use std::collections::BTreeMap;

use serde::Serialize;

/// Everything `reproduce-paper` measured.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Results {
    /// The `--seed`.
    pub(crate) seed: u64,
    /// capl's version.
    pub(crate) capl_version: String,
    /// Whether `--quick` shortened the runs.
    pub(crate) quick: bool,
    /// §6.1.
    pub(crate) particle: Particle,
    /// §6.2.
    pub(crate) wiping_sim: WipingSim,
    /// §7.1, Table 1.
    pub(crate) human: Table1,
    pub(crate) constraint_rows: ConstraintRows,
    /// §7.1: the common policy run on every training table.
    pub(crate) training_planes: TrainingPlanes,
    /// The same on other seeds.
    pub(crate) training_planes_other_seeds: Vec<SeedRuns>,
    /// Demonstrations no single state-dependent policy reproduces, by case.
    pub(crate) stress_cases: BTreeMap<String, Runs>,
    /// NCPE on held-out tables.
    pub(crate) leave_tables_out: LeaveTablesOut,
    /// The unseen curved panel (§7.1, Figs 8 and 11).
    pub(crate) curved: Curved,
    /// §7.2.
    pub(crate) similarity: Similarity,
    /// §7.2's segmentation on other seeds.
    pub(crate) similarity_other_seeds: Vec<SimilaritySeed>,
    /// Wall time per stage and `total` (ms).
    pub(crate) timings_ms: BTreeMap<String, f64>,
}

/// §6.1: learnt plane normals and rollout radius errors.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Particle {
    /// Learnt normals of the two training planes.
    pub(crate) normals: Vec<[f64; 3]>,
    /// Largest entry error against the true normals.
    pub(crate) normal_max_abs_error: f64,
    /// Worst radius RMSE over the planes, per method.
    pub(crate) capl_radius_rmse: f64,
    pub(crate) dpl_radius_rmse: f64,
    pub(crate) dpl_lwm_radius_rmse: f64,
    /// Radius RMSE per plane and method.
    pub(crate) radius_rmse_per_plane: RadiusPerPlane,
}

/// Radius RMSE of each method on each plane (two training planes and an unseen one).
#[derive(Debug, Default, Serialize)]
pub(crate) struct RadiusPerPlane {
    pub(crate) planes: Vec<[f64; 3]>,
    pub(crate) capl: Vec<f64>,
    pub(crate) dpl: Vec<f64>,
    pub(crate) dpl_lwm: Vec<f64>,
}

/// §6.2: the costs of the first demonstration and its constraint's eigenvalues.
#[derive(Debug, Default, Serialize)]
pub(crate) struct WipingSim {
    pub(crate) j1: f64,
    pub(crate) j2: f64,
    pub(crate) j: f64,
    pub(crate) samples: usize,
    pub(crate) eigenvalues: Vec<f64>,
}

/// One row of Table 1.
#[derive(Debug, Default, Serialize)]
pub(crate) struct CostRow {
    pub(crate) demo: String,
    pub(crate) j: f64,
    pub(crate) j1: f64,
    pub(crate) j2: f64,
    pub(crate) samples: usize,
}

/// §7.1, Table 1.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Table1 {
    pub(crate) table: Vec<CostRow>,
    pub(crate) j1_below_j2_everywhere: bool,
    pub(crate) j1_over_j2_max: f64,
    pub(crate) kappa: String,
    pub(crate) model_file: String,
}

/// One table's learnt constraint rows against the true table (eq 29).
#[derive(Debug, Default, Serialize)]
pub(crate) struct RowDistances {
    pub(crate) demo: String,
    /// Distances of the unit true rows `[n 0 0]`, `[0 n 0]`, `[0 0 n]` from the learnt span.
    pub(crate) height: f64,
    pub(crate) tilt: [f64; 2],
    /// Angle (degrees) of the height row's normal from the true normal.
    pub(crate) height_normal_deg: f64,
    /// Identities of the regressors left out.
    pub(crate) identities: usize,
    /// Whether the learnt rows hold the tilt rows of the height row's normal.
    pub(crate) tilt_identified: bool,
}

/// The §7.1 tables' constraint rows, as demonstrated (the tool's yaw nearly fixed) and with
/// the tool turning about its axis.
#[derive(Debug, Default, Serialize)]
pub(crate) struct ConstraintRows {
    pub(crate) fixed_yaw: Vec<RowDistances>,
    pub(crate) tool_turning_deg: f64,
    pub(crate) turning: Vec<RowDistances>,
}

/// One table's closed-loop run against its demonstration.
#[derive(Debug, Default, Serialize)]
pub(crate) struct TableResult {
    pub(crate) demo: String,
    pub(crate) demonstrated_radius_m: f64,
    pub(crate) demonstrated_roundness: f64,
    pub(crate) loop_radius_m: Option<f64>,
    pub(crate) loop_roundness: Option<f64>,
    pub(crate) radius_error: Option<f64>,
    pub(crate) centre_error_m: Option<f64>,
    pub(crate) pass: bool,
}

/// The policy on every training table.
#[derive(Debug, Default, Serialize)]
pub(crate) struct TrainingPlanes {
    pub(crate) tables: Vec<TableResult>,
    /// Tables meeting the loop target.
    pub(crate) pass: usize,
    pub(crate) max_radius_error: f64,
    pub(crate) max_centre_error_m: f64,
}

/// How many tables of a run met the loop target, and the worst errors.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Runs {
    pub(crate) pass: usize,
    pub(crate) tables: usize,
    pub(crate) max_radius_error: f64,
    pub(crate) max_centre_error_m: f64,
}

/// [`Runs`] on another seed.
#[derive(Debug, Default, Serialize)]
pub(crate) struct SeedRuns {
    pub(crate) seed: u64,
    #[serde(flatten)]
    pub(crate) runs: Runs,
}

/// One held-out table's NCPE.
#[derive(Debug, Default, Serialize)]
pub(crate) struct HeldOut {
    pub(crate) demo: String,
    pub(crate) ncpe: f64,
}

/// NCPE on held-out tables.
#[derive(Debug, Default, Serialize)]
pub(crate) struct LeaveTablesOut {
    pub(crate) ncpe: Vec<HeldOut>,
    pub(crate) mean: f64,
    pub(crate) worst: f64,
}

/// The run on the unseen curved panel.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Curved {
    pub(crate) force_rmse_n: f64,
    pub(crate) misalignment_rms_deg: f64,
    pub(crate) contact_fraction: f64,
    pub(crate) approach_s: f64,
    pub(crate) loop_radius_m: f64,
    pub(crate) loop_radius_variation: f64,
    pub(crate) robot_clamps: usize,
    pub(crate) surface: String,
}

/// §7.2: similarity of the demonstrations and the segmentation of the stream.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Similarity {
    pub(crate) diagonal_max: f64,
    pub(crate) off_diagonal_min: f64,
    pub(crate) off_diagonal_median: f64,
    pub(crate) windows: usize,
    pub(crate) segments_found: usize,
    pub(crate) segments_true: usize,
    pub(crate) boundary_precision: f64,
    pub(crate) boundary_recall: f64,
    pub(crate) boundary_tolerance_samples: usize,
    pub(crate) threshold: f64,
    pub(crate) max_own_residual: f64,
    pub(crate) min_windows: usize,
    pub(crate) class_ratio: Option<f64>,
}

/// §7.2's segmentation on another seed.
#[derive(Debug, Default, Serialize)]
pub(crate) struct SimilaritySeed {
    pub(crate) seed: u64,
    pub(crate) segments_found: usize,
    pub(crate) boundary_precision: f64,
    pub(crate) boundary_recall: f64,
}

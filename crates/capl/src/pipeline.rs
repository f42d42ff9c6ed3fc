//! The steps every experiment and the CLI share, one module per concept and one way each:
//!
//! | module | step |
//! |---|---|
//! | [`robots`] | the shipped robot models |
//! | `samples` | demonstrations as borrowed `n x T` views ([`DemoMats`]) and tool-path quantities |
//! | `learn` | demonstrations to constraints, a policy and a model file ([`learn()`], [`learn_constraints`], [`learn_planar_policy`]) |
//! | `evaluate` | a model file against held-out data ([`evaluate()`]); what a constraint stands for ([`surface_normal`]) |
//! | `stream` | ROS 2 recordings and capl datasets of any length to a model in passes that keep only sums ([`learn_recordings`], [`learn_streamed`]; `stream_planar` the planar-surface task's passes) |
//! | `stats_file` | those sums in files, one job per recording, merged by another ([`recording_stats`], [`streamed_stats`] of datasets too, [`learn_from_stats`], [`StatsFile`]) |
//! | `segment` | window similarity and segmentation of a recording ([`segment_stream`]) |
//! | `execute` | a closed-loop run in capl-sim and what it measured ([`execute()`], [`RunLog`], [`fit_loop`]) |
//!
//! ```text
//! dataset ─ demo_mats ─ learn_constraints ─ learn_planar_policy ─ cost_table
//!     ─ planar_model_file / LearnedPolicy::save ─ load ─ execute (capl-sim) ─ RunLog
//! ```

/// Runs `$body` with `$reg` the constraint regressors of a joint-space task (`Constant` for
/// [`TaskKind::Constant`], eq 29's `PlanarSurface` otherwise; with or without the task term)
/// and `$spec` their model-file name: one place for the choice, whose regressor types differ.
macro_rules! with_task_regressor {
    ($task:expr, $with_task:expr, $chain:expr, |$reg:ident, $spec:ident| $body:expr) => {
        match $task {
            $crate::pipeline::TaskKind::Constant => {
                let n = $chain.dof();
                let $reg = if $with_task {
                    capl_constraint::Constant::with_constant_task(n)
                } else {
                    capl_constraint::Constant::new(n)
                };
                let $spec = capl_policy::RegressorSpec::Constant {
                    n,
                    task: $with_task,
                };
                $body
            }
            _ => {
                let $reg = if $with_task {
                    capl_constraint::PlanarSurface::new($chain.clone())
                } else {
                    capl_constraint::PlanarSurface::without_task($chain.clone())
                };
                let $spec = capl_policy::RegressorSpec::PlanarSurface { task: $with_task };
                $body
            }
        }
    };
}

mod evaluate;
mod execute;
pub(crate) use execute::plane_basis;
mod learn;
pub mod robots;
mod samples;
mod segment;
mod stats_file;
mod stream;
mod stream_planar;

pub use evaluate::{ConstraintSource, Evaluation, evaluate, ncpe_under, surface_normal};
pub use execute::{
    ClosedLoop, DEFAULT_TOOL, LOOP_SETTLE_S, LoopFit, ROBOT_SETTINGS, RunLog, SERVOS, execute,
    fit_loop, panel_below,
};
pub use learn::{
    ACTION_RANK_TOLERANCE, DEGENERATE_J2_FRACTION, KappaChoice, LearnConfig, Learned,
    PlanarPolicyConfig, TaskKind, cost_table, learn, learn_constraints, learn_planar_policy,
    planar_model_file, surface_constraints,
};
pub use samples::{DemoMats, demo_mats, mean_tool_axis, mean_tool_position, tool_path};
pub use segment::{
    SEGMENT_LABEL, StreamSegmentOptions, StreamSegmentation, annotate_segments, segment_mats,
    segment_stream,
};
pub use stats_file::{
    AfterRounds, PassRecording, RecordingPolicySums, RecordingSums, Round, STATS_FORMAT,
    STATS_SIZE_LIMIT, STATS_VERSION, StatsFile, StatsSettings, StoredEquations, StoredPass,
    StoredStatistics, learn_from_stats, merge_stats, recording_stats, streamed_stats,
};
pub use stream::{
    Progress, Recording, StreamLearned, StreamOptions, learn_recordings, learn_streamed,
    recording_import,
};

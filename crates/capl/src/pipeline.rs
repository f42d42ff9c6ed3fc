//! The steps every experiment and the CLI share, one module per concept and one way each:
//!
//! | module | step |
//! |---|---|
//! | [`robots`] | the shipped robot models |
//! | `samples` | demonstrations as borrowed `n x T` views ([`DemoMats`]) and tool-path quantities |
//! | `learn` | demonstrations to constraints, a policy and a model file ([`learn`], [`learn_constraints`], [`learn_planar_policy`]) |
//! | `evaluate` | a model file against held-out data ([`evaluate`]); what a constraint stands for ([`surface_normal`]) |
//! | `stream` | ROS 2 recordings of any length to a model in passes that keep only sums ([`learn_recordings`]) |
//! | `stats_file` | those sums in files, one job per recording, merged by another ([`recording_stats`], [`learn_from_stats`], [`StatsFile`]) |
//! | `segment` | window similarity and segmentation of a recording ([`segment_stream`]) |
//! | `execute` | a closed-loop run in capl-sim and what it measured ([`execute`], [`RunLog`], [`fit_loop`]) |
//!
//! ```text
//! dataset ─ demo_mats ─ learn_constraints ─ learn_planar_policy ─ cost_table
//!     ─ planar_model_file / LearnedPolicy::save ─ load ─ execute (capl-sim) ─ RunLog
//! ```

mod evaluate;
mod execute;
mod learn;
pub mod robots;
mod samples;
mod segment;
mod stats_file;
mod stream;
mod stream_planar;

pub use evaluate::{ConstraintSource, Evaluation, evaluate, ncpe_under, surface_normal};
pub use execute::{ClosedLoop, LOOP_SETTLE_S, LoopFit, RunLog, execute, fit_loop, panel_below};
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
    RecordingSums, STATS_FORMAT, STATS_SIZE_LIMIT, STATS_VERSION, StatsFile, StatsSettings,
    StoredStatistics, learn_from_stats, recording_stats,
};
pub use stream::{Progress, StreamLearned, StreamOptions, learn_recordings, recording_import};

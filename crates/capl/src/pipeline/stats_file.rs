//! Statistics files (`.capl-stats`): the first pass's sums of a set of recordings, written by
//! one job per file and merged by another, so that a fleet's recordings are learnt from on any
//! engine that maps files and reduces by merging, and only the sums travel. Versioned JSON
//! (numbers round-trip exactly), with the chain's URDF hash and the settings the sums depend on;
//! atomic writes.

use std::path::{Path, PathBuf};

use capl_constraint::{SampleStatistics, SampleStatisticsParts};
use capl_kinematics::SerialChain;
use capl_linalg::StatisticsParts;
use capl_policy::{LinearMoments, RobotInfo};
use serde::{Deserialize, Serialize};

use super::learn::{LearnConfig, Learned, TaskKind};
use super::stream::{
    ConstraintSums, Progress, Reservoir, StreamOptions, constraint_pass, fit_from_sums, name_of,
    recording_import,
};
use crate::error::{PipelineError, Result};

/// The `format` of a statistics file.
pub const STATS_FORMAT: &str = "capl-stats";

/// The layout version written; files of other versions are refused by name.
pub const STATS_VERSION: u32 = 1;

/// Largest statistics file read (1 GiB).
pub const STATS_SIZE_LIMIT: u64 = 1 << 30;

/// What the sums depend on besides the data: they merge only with sums made the same way.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatsSettings {
    /// The task ([`TaskKind::name`]): its constraint regressors made the statistics.
    pub task: String,
    /// Whether the regressors include the task `b(x)`.
    pub with_task: bool,
    /// Local models of the policy (0: one global model; the reservoir is kept only for them).
    pub local_models: usize,
    /// States kept per recording for their k-means.
    pub reservoir: usize,
    /// k-means and reservoir seed.
    pub seed: u64,
    /// The recordings' JointState topic.
    pub joint_topic: String,
}

/// A statistics file: the first pass's sums of each recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsFile {
    /// [`STATS_FORMAT`].
    pub format: String,
    /// [`STATS_VERSION`].
    pub version: u32,
    /// The chain (URDF hash, joints) the sums were made with.
    pub robot: RobotInfo,
    /// How.
    pub settings: StatsSettings,
    /// Each recording's sums.
    pub recordings: Vec<RecordingSums>,
}

/// One recording's sums.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingSums {
    /// The demonstration's name (the file stem).
    pub name: String,
    /// The file read.
    pub file: String,
    /// Samples (after glitch filtering).
    pub samples: usize,
    /// The first sample's joint positions.
    pub first: Option<Vec<f64>>,
    /// `Σ u uᵀ` (`n x n`, row-major).
    pub action_moments: Vec<f64>,
    /// The constraint statistics (eq 21) as stored parts.
    pub statistics: StoredStatistics,
    /// The bounded sample of states for local models: `(key, index)` and the states.
    pub reservoir: Vec<(u64, u64)>,
    /// The reservoir's states, `n` per kept sample.
    pub reservoir_states: Vec<f64>,
    /// `Σ φ φᵀ`, `Σ u φᵀ`, `Σ u uᵀ` when the policy follows from them (state-independent
    /// constraint, one global model).
    pub linear: Option<[Vec<f64>; 3]>,
}

/// [`SampleStatisticsParts`] in a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredStatistics {
    /// Rows of `Φ_A`.
    pub w_a: usize,
    /// Length of `Φ_b`.
    pub w_b: usize,
    /// Samples.
    pub samples: u64,
    /// Samples of the pending block.
    pub pending: u64,
    /// `Σ h hᵀ`: sum, compensation, pending block (packed upper triangles).
    pub r: [Vec<f64>; 3],
    /// `Σ Φ_A Φ_Aᵀ`: likewise.
    pub q_a: [Vec<f64>; 3],
    /// `Σ ‖u‖²`.
    pub action_sq_sum: f64,
    /// The first action.
    pub first_action: Vec<f64>,
    /// Whether every action equals the first.
    pub all_equal: bool,
}

impl StoredStatistics {
    fn of(s: &SampleStatistics) -> Self {
        let p = s.to_parts();
        Self {
            w_a: p.h.w_a,
            w_b: p.h.w_b,
            samples: p.h.samples,
            pending: p.h.pending,
            r: p.h.r,
            q_a: p.h.q_a,
            action_sq_sum: p.action_sq_sum,
            first_action: p.first_action,
            all_equal: p.all_equal,
        }
    }

    fn restore(self) -> Result<SampleStatistics> {
        Ok(SampleStatistics::from_parts(SampleStatisticsParts {
            h: StatisticsParts {
                w_a: self.w_a,
                w_b: self.w_b,
                samples: self.samples,
                pending: self.pending,
                r: self.r,
                q_a: self.q_a,
            },
            action_sq_sum: self.action_sq_sum,
            first_action: self.first_action,
            all_equal: self.all_equal,
        })?)
    }
}

fn settings_of(cfg: &LearnConfig, opts: &StreamOptions) -> StatsSettings {
    StatsSettings {
        task: cfg.task.name().to_owned(),
        with_task: cfg.with_task,
        local_models: cfg.local_models,
        reservoir: if cfg.local_models > 0 {
            opts.reservoir
        } else {
            0
        },
        seed: cfg.seed,
        joint_topic: opts.import.joint_topic.clone(),
    }
}

/// Whether the task's constraint cannot depend on the state (its policy then follows from
/// the first pass's moments with one global model).
fn state_independent(task: TaskKind) -> bool {
    task == TaskKind::Constant
}

/// The first pass over each recording (as [`super::learn_recordings`] makes it), as a
/// statistics file.
///
/// # Errors
/// [`PipelineError::Invalid`] for the tasks streaming does not do; the reading errors of each
/// file.
pub fn recording_stats(
    robot: &RobotInfo,
    chain: &SerialChain,
    paths: &[PathBuf],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StatsFile> {
    super::stream::check_supported(cfg)?;
    let n = chain.dof();
    let import = recording_import(chain, &opts.import);
    let settings = settings_of(cfg, opts);
    let linear = cfg.local_models == 0 && state_independent(cfg.task);
    let mut recordings = Vec::with_capacity(paths.len());
    progress(Progress::Pass {
        pass: 1,
        passes: 1,
        what: "constraint statistics",
        samples: None,
    });
    for (i, p) in paths.iter().enumerate() {
        let file = u32::try_from(i).unwrap_or(u32::MAX);
        let (sums, _) = with_task_regressor!(cfg.task, cfg.with_task, chain, |reg, _spec| {
            constraint_pass(
                &reg,
                p,
                file,
                n,
                settings.reservoir,
                linear,
                cfg.seed,
                &import,
                None,
                progress,
            )?
        });
        let (ids, states) = sums.reservoir.parts();
        recordings.push(RecordingSums {
            name: name_of(p),
            file: p.display().to_string(),
            samples: sums.samples,
            first: sums.first.clone(),
            action_moments: sums.moments.clone(),
            statistics: StoredStatistics::of(&sums.stats),
            reservoir: ids,
            reservoir_states: states,
            linear: sums.linear.as_ref().map(|l| {
                let (zz, uz, uu) = l.sums();
                [zz.to_vec(), uz.to_vec(), uu.to_vec()]
            }),
        });
    }
    Ok(StatsFile {
        format: STATS_FORMAT.to_owned(),
        version: STATS_VERSION,
        robot: robot.clone(),
        settings,
        recordings,
    })
}

impl StatsFile {
    /// Writes the file (atomic).
    ///
    /// # Errors
    /// [`PipelineError::Invalid`] naming the file when it cannot be written.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let bytes = serde_json::to_vec(self).map_err(|e| PipelineError::Invalid(e.to_string()))?;
        capl_io::write_file(path.as_ref(), &bytes)
            .map_err(|e| PipelineError::Invalid(e.to_string()))
    }

    /// Reads a statistics file, refusing other formats, versions and oversized files by name.
    ///
    /// # Errors
    /// [`PipelineError::Invalid`] naming the file and what is wrong.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bad = |why: String| PipelineError::Invalid(format!("'{}': {why}", path.display()));
        let size = std::fs::metadata(path)
            .map_err(|e| bad(format!("cannot read it ({e})")))?
            .len();
        if size > STATS_SIZE_LIMIT {
            return Err(bad(format!(
                "{size} bytes, above the {STATS_SIZE_LIMIT}-byte limit of statistics files"
            )));
        }
        let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read it ({e})")))?;
        let head: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| bad(format!("not a capl statistics file ({e})")))?;
        if head["format"] != STATS_FORMAT {
            return Err(bad(format!(
                "format {} is not {STATS_FORMAT} (write statistics with `capl stats`)",
                head["format"]
            )));
        }
        if head["version"] != STATS_VERSION {
            return Err(bad(format!(
                "version {} of {STATS_FORMAT}; this capl reads version {STATS_VERSION}: \
                 rewrite it with this capl's `capl stats`",
                head["version"]
            )));
        }
        serde_json::from_value(head).map_err(|e| bad(format!("damaged statistics ({e})")))
    }
}

/// Merges statistics files and learns from them what [`super::learn_recordings`] learns
/// from the recordings they summarise: the constraints and, when the first pass's sums
/// determine it (the constant task with one global model), the policy and its costs.
///
/// # Errors
/// [`PipelineError::Invalid`] for files made on another robot (URDF hash) or with other
/// settings than `cfg`'s, and for a task whose policy needs a pass over the recordings under
/// the learnt constraints (learn from the recordings); then as [`super::learn_recordings`].
pub fn learn_from_stats(
    robot: &RobotInfo,
    chain: &SerialChain,
    files: &[(PathBuf, StatsFile)],
    cfg: &LearnConfig,
) -> Result<Learned> {
    let Some((first_path, first)) = files.first() else {
        return Err(PipelineError::Invalid("no statistics files".into()));
    };
    super::stream::check_supported(cfg)?;
    let want = StatsSettings {
        reservoir: first.settings.reservoir,
        joint_topic: first.settings.joint_topic.clone(),
        ..settings_of(cfg, &StreamOptions::default())
    };
    for (p, f) in files {
        if f.robot.urdf_sha256 != robot.urdf_sha256 || f.robot.joint_names != robot.joint_names {
            return Err(PipelineError::Invalid(format!(
                "'{}' was made on robot '{}' ({}, URDF sha256 {}), not this chain's ({}, {})",
                p.display(),
                f.robot.name,
                f.robot.urdf_file,
                f.robot.urdf_sha256,
                robot.urdf_file,
                robot.urdf_sha256
            )));
        }
        if f.settings != want {
            return Err(PipelineError::Invalid(format!(
                "'{}' holds sums made with {:?}, which do not merge with {:?} ('{}', or this \
                 learn's options): make them again with the same --task, --with-task, \
                 --local-models and --seed",
                p.display(),
                f.settings,
                want,
                first_path.display()
            )));
        }
    }
    if !(cfg.local_models == 0 && state_independent(cfg.task)) {
        return Err(PipelineError::Invalid(format!(
            "the {} task{} needs a pass over the recordings under the learnt constraints for \
             its policy, which statistics files do not hold yet: learn from the recordings \
             (`capl learn BAGS...`), or use --task constant with one global model",
            cfg.task.name(),
            if cfg.local_models > 0 {
                " with local models"
            } else {
                ""
            }
        )));
    }
    let n = chain.dof();
    let mut sums = Vec::new();
    for (p, f) in files {
        for (k, r) in f.recordings.iter().enumerate() {
            let at = |why: String| {
                PipelineError::Invalid(format!(
                    "'{}', recording {k} ('{}'): {why}",
                    p.display(),
                    r.name
                ))
            };
            let file = u32::try_from(sums.len()).unwrap_or(u32::MAX);
            let stats = r
                .statistics
                .clone()
                .restore()
                .map_err(|e| at(e.to_string()))?;
            if r.action_moments.len() != n * n {
                return Err(at(format!(
                    "{} action moments for {n} joints",
                    r.action_moments.len()
                )));
            }
            let linear = match &r.linear {
                Some([zz, uz, uu]) => Some(
                    LinearMoments::from_sums(n, n, r.samples, zz.clone(), uz.clone(), uu.clone())
                        .map_err(|e| at(e.to_string()))?,
                ),
                None => None,
            };
            let reservoir = Reservoir::from_parts(
                want.reservoir,
                n,
                file,
                r.reservoir.clone(),
                r.reservoir_states.clone(),
            )
            .map_err(at)?;
            sums.push((
                r.name.clone(),
                ConstraintSums {
                    stats,
                    moments: r.action_moments.clone(),
                    samples: r.samples,
                    first: r.first.clone(),
                    reservoir,
                    linear,
                    tool: None,
                },
            ));
        }
    }
    let import = capl_dataset::Ros2Import::default();
    with_task_regressor!(cfg.task, cfg.with_task, chain, |reg, spec| {
        fit_from_sums(reg, spec, robot, chain, &[], sums, cfg, &import, &|_| {})
    })
}

//! Statistics files (`.capl-stats`): one round's sums of a set of recordings, written by one
//! job per file and merged by another, so that a fleet's recordings are learnt from on any
//! engine that maps files and reduces by merging, and only the sums travel. Round 1 holds the
//! constraint statistics; a task whose policy needs each recording's constraint first takes a
//! round 2 (the policy's normal equations under it) and, for local models or a task `b ≠ 0`, a
//! round 3 (the costs), each made after the earlier rounds' files, whose digest it records.
//! Versioned JSON (numbers round-trip exactly), with the chain's URDF hash and the settings the
//! sums depend on; atomic writes.

use std::path::{Path, PathBuf};

use capl_constraint::{ConstraintRegressor, SampleStatistics, SampleStatisticsParts};
use capl_dataset::StreamReport;
use capl_kinematics::SerialChain;
use capl_linalg::StatisticsParts;
use capl_policy::{DemoCosts, LinearMoments, NormalEquations, RegressorSpec, RobotInfo};
use serde::{Deserialize, Serialize};

use super::learn::{LearnConfig, Learned, TaskKind};
use super::stream::{
    ConstraintSums, JointPlan, PolicyPart, PolicySums, Progress, Recording, Reservoir,
    StreamOptions, ToolSums, constraint_pass, costs_of_parts, fit_joint_policy, for_chain,
    joint_cost_part, joint_plan, model_of, one_round_model, policy_part,
};
use super::stream_planar::{PassSums, planar_first_pass, planar_from_sums};
use crate::error::{PipelineError, Result};

/// The `format` of a statistics file.
pub const STATS_FORMAT: &str = "capl-stats";

/// The layout version written; files of other versions are refused by name.
pub const STATS_VERSION: u32 = 2;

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

/// A round of passes over the recordings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Round {
    /// Round 1: the constraint statistics (eq 21) and what else the first pass keeps.
    Constraint,
    /// Round 2: the policy's normal equations (eq 24) under each recording's constraint.
    Policy,
    /// Round 3: each recording's costs (eqs 11, 13, 14) under the learnt policy.
    Costs,
    /// A pass of the planar-surface task after its first (the file's [`StatsFile::pass`]
    /// says which).
    Pass,
}

impl Round {
    /// 1 to 3 (0 for a planar-surface pass, whose number is in its file's pass).
    fn number(self) -> usize {
        match self {
            Self::Constraint => 1,
            Self::Policy => 2,
            Self::Costs => 3,
            Self::Pass => 0,
        }
    }
}

/// What a later round's sums were made after: the earlier rounds' sums (a digest of them, in
/// the order given) and the learn options the reduce between used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AfterRounds {
    /// SHA-256 (hex) of the settings, these options and the earlier rounds' sums.
    pub digest: String,
    /// The constraint count `s` given (`--constraints`), if any.
    pub constraints: Option<usize>,
    /// The policy fit's ridge.
    pub ridge: f64,
}

/// A statistics file: one round's sums of each recording.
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
    /// The round whose sums the file holds.
    pub round: Round,
    /// For rounds 2 and 3: the earlier rounds the sums were made after.
    pub after: Option<AfterRounds>,
    /// Round 1: each recording's sums.
    #[serde(default)]
    pub recordings: Vec<RecordingSums>,
    /// Round 2: each recording's policy sums.
    #[serde(default)]
    pub policy: Vec<RecordingPolicySums>,
    /// Round 3: each recording's costs.
    #[serde(default)]
    pub costs: Vec<DemoCosts>,
    /// A planar-surface pass after the first: its sums of each recording it needs.
    #[serde(default)]
    pub pass: Option<StoredPass>,
}

/// One pass of the planar-surface task after its first (moments of the plane coordinates, the
/// κ equations with the loop checks and the wander, further wander lags, the γ equations or
/// the costs), as the pass's key names it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredPass {
    /// Which pass (`moments`, `kappa:circle`, `kappa:cubic`, `kappa:linear`, `wander:K`,
    /// `gamma`, `costs`).
    pub key: String,
    /// What it accumulates.
    pub what: String,
    /// Its number among the task's passes (the first is 1).
    pub number: usize,
    /// Its sums of each recording it needs that this job read (none when the pass does not
    /// need this job's recordings).
    pub recordings: Vec<PassRecording>,
}

/// One recording's sums of a [`StoredPass`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PassRecording {
    /// The demonstration's name (the file stem).
    pub name: String,
    /// Samples (as its first round read).
    pub samples: usize,
    /// The pass's sums.
    pub sums: serde_json::Value,
}

impl StatsFile {
    /// The round's number: 1 to 3 for [`Round`]'s first three, the pass's for a
    /// planar-surface pass.
    pub fn round_number(&self) -> usize {
        match self.round {
            Round::Constraint => 1,
            Round::Policy => 2,
            Round::Costs => 3,
            Round::Pass => self.pass.as_ref().map_or(0, |p| p.number),
        }
    }

    /// The recordings (name, samples) whose sums the file holds.
    pub fn summaries(&self) -> Vec<(&str, usize)> {
        match self.round {
            Round::Pass => self
                .pass
                .iter()
                .flat_map(|p| &p.recordings)
                .map(|r| (r.name.as_str(), r.samples))
                .collect(),
            Round::Constraint => self
                .recordings
                .iter()
                .map(|r| (r.name.as_str(), r.samples))
                .collect(),
            Round::Policy => self
                .policy
                .iter()
                .map(|r| (r.name.as_str(), r.samples))
                .collect(),
            Round::Costs => self
                .costs
                .iter()
                .map(|r| (r.name.as_str(), r.samples))
                .collect(),
        }
    }
}

/// One recording's first-round sums.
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
    /// `Σ p_T` and `Σ z_T` (the planar-surface task's plane frame and origin).
    #[serde(default)]
    pub tool: Option<[[f64; 3]; 2]>,
}

/// One recording's second-round sums.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingPolicySums {
    /// The demonstration's name (the file stem).
    pub name: String,
    /// The file read.
    pub file: String,
    /// Samples (as its first round read).
    pub samples: usize,
    /// Whether these are the equations of local models (one set per model; none for a
    /// recording without samples) or of one global model (one set).
    pub local: bool,
    /// The normal equations `G`, `r` (eq 24) under the recording's constraint.
    pub equations: Vec<StoredEquations>,
    /// `Σ ‖N u‖²` (one global model).
    pub nu_sq: f64,
    /// `Σ ‖u - N u‖²` (one global model).
    pub pu_sq: f64,
}

/// [`NormalEquations`] in a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredEquations {
    /// Parameters `p`.
    pub params: usize,
    /// `G` (`p x p` row-major, upper triangle).
    pub g: Vec<f64>,
    /// `r`.
    pub r: Vec<f64>,
    /// Scalar equations summed.
    pub rows: usize,
}

impl StoredEquations {
    fn of(e: &NormalEquations) -> Self {
        Self {
            params: e.params(),
            g: e.g().to_vec(),
            r: e.r().to_vec(),
            rows: e.rows(),
        }
    }

    fn restore(&self) -> Result<NormalEquations> {
        Ok(NormalEquations::from_parts(
            self.params,
            self.g.clone(),
            self.r.clone(),
            self.rows,
        )?)
    }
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
    /// The regressor's identities at the probed states (absent in files written before it was
    /// kept: no identity is then excluded).
    #[serde(default)]
    pub identities: Option<usize>,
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
            identities: p.identities,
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
            identities: self.identities,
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

/// A round's pass over each recording (as [`super::learn_recordings`] makes it), as a
/// statistics file: with no `after` files, the first round (the constraint statistics); after
/// the first round's files (every recording's, in the order the final learn will be given
/// them), the second (the policy's normal equations under each recording's constraint,
/// recomputed from those files); after the first two rounds' files, the third (the costs).
///
/// # Errors
/// [`PipelineError::Invalid`] for the tasks and options streaming does not do, for `after`
/// files that do not fit together (another robot, settings, missing or doubled recordings,
/// sums made after other files) or whose task needs no further round, and for a recording
/// not among them; the reading errors of each file.
///
/// Returns the file and, for the first round, each recording's read (glitches dropped,
/// damaged chunks left out: a later round reads the same samples, or refuses the recording as
/// changed).
pub fn recording_stats(
    robot: &RobotInfo,
    chain: &SerialChain,
    paths: &[PathBuf],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    after: &[(PathBuf, StatsFile)],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(StatsFile, Vec<(PathBuf, StreamReport)>)> {
    let recs: Vec<Recording> = paths
        .iter()
        .map(|p| Recording::ros2(p, &opts.import))
        .collect();
    streamed_stats(robot, chain, &recs, cfg, opts, after, progress)
}

/// [`recording_stats`] of any demonstrations read streaming: ROS 2 recordings and capl
/// datasets' demonstrations ([`Recording::of_dataset`]), each read as its own
/// [`Recording::import`] says; a later round matches them to the earlier rounds' by name.
///
/// # Errors
/// As [`recording_stats`].
pub fn streamed_stats(
    robot: &RobotInfo,
    chain: &SerialChain,
    recordings: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    after: &[(PathBuf, StatsFile)],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(StatsFile, Vec<(PathBuf, StreamReport)>)> {
    super::stream::check_supported(cfg)?;
    if recordings.is_empty() {
        return Err(PipelineError::Invalid(
            "no recordings to make statistics of".into(),
        ));
    }
    let recs = for_chain(chain, recordings);
    if !after.is_empty() {
        let file = if cfg.task == TaskKind::PlanarSurface {
            planar_pass(robot, chain, &recs, cfg, opts, after, progress)?
        } else {
            later_round(robot, chain, &recs, cfg, opts, after, progress)?
        };
        return Ok((file, Vec::new()));
    }
    let n = chain.dof();
    let settings = settings_of(cfg, opts);
    let linear = cfg.local_models == 0 && state_independent(cfg.task);
    let mut recordings = Vec::with_capacity(recs.len());
    let mut reports = Vec::with_capacity(recs.len());
    progress(Progress::Pass {
        pass: 1,
        passes: 1,
        what: "constraint statistics",
        samples: None,
    });
    for (i, rec) in recs.iter().enumerate() {
        let file = u32::try_from(i).unwrap_or(u32::MAX);
        let (sums, report) = if cfg.task == TaskKind::PlanarSurface {
            planar_first_pass(chain, rec, i, cfg, opts, progress)?
        } else {
            with_task_regressor!(cfg.task, cfg.with_task, chain, |reg, _spec| {
                constraint_pass(
                    &reg,
                    rec,
                    file,
                    n,
                    settings.reservoir,
                    linear,
                    cfg.seed,
                    None,
                    progress,
                )?
            })
        };
        let (ids, states) = sums.reservoir.parts();
        recordings.push(RecordingSums {
            name: rec.name.clone(),
            file: rec.path.display().to_string(),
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
            tool: sums.tool.map(|t| [t.position, t.axis]),
        });
        reports.push((rec.path.clone(), report));
    }
    let file = StatsFile {
        format: STATS_FORMAT.to_owned(),
        version: STATS_VERSION,
        robot: robot.clone(),
        settings,
        round: Round::Constraint,
        after: None,
        recordings,
        policy: Vec::new(),
        costs: Vec::new(),
        pass: None,
    };
    Ok((file, reports))
}

/// The earlier rounds' files gathered and each of `recs`' index among the first round's
/// recordings.
fn round_inputs(
    robot: &RobotInfo,
    chain: &SerialChain,
    recs: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    after: &[(PathBuf, StatsFile)],
) -> Result<(Gathered, Vec<usize>)> {
    let g = gather(robot, chain, after, cfg)?;
    unique_names(&g)?;
    let import = &opts.import;
    if import.joint_topic != g.settings.joint_topic {
        return Err(PipelineError::Invalid(format!(
            "the first round read topic '{}', this round '{}': give the same --joint-topic",
            g.settings.joint_topic, import.joint_topic
        )));
    }
    let indices = recs
        .iter()
        .map(|r| {
            let name = &r.name;
            g.first.iter().position(|(n, _)| n == name).ok_or_else(|| {
                PipelineError::Invalid(format!(
                    "'{}' (recording '{name}') is not among the first round's recordings of \
                     the files given: make its first-round sums with `capl stats`, and give \
                     every recording's",
                    r.path.display()
                ))
            })
        })
        .collect::<Result<_>>()?;
    Ok((g, indices))
}

/// Round 2 or 3 over `paths`, after the earlier rounds' files.
fn later_round(
    robot: &RobotInfo,
    chain: &SerialChain,
    recs: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    after: &[(PathBuf, StatsFile)],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StatsFile> {
    let (g, indices) = round_inputs(robot, chain, recs, cfg, opts, after)?;
    let (next, digest) = match (&g.policy, &g.costs) {
        (None, _) => (Round::Policy, g.digest1.clone()),
        (Some(_), None) => (Round::Costs, g.digest2.clone().unwrap_or_default()),
        (Some(_), Some(_)) => {
            return Err(PipelineError::Invalid(
                "the files given hold every round: learn from them (`capl learn --from-stats`)"
                    .into(),
            ));
        }
    };
    let mut policy = Vec::new();
    let mut costs = Vec::new();
    with_task_regressor!(cfg.task, cfg.with_task, chain, |reg, _spec| {
        let plan = joint_plan(&reg, chain, &g.first, cfg)?;
        if next.number() > plan.passes {
            return Err(PipelineError::Invalid(format!(
                "{} takes {} round(s), and the files given hold them: learn from them \
                 (`capl learn --from-stats`)",
                task_label(cfg),
                plan.passes
            )));
        }
        let fitted = match (next, &g.policy) {
            (Round::Costs, Some(parts)) => Some(fit_joint_policy(&plan, parts, cfg)?),
            _ => None,
        };
        progress(Progress::Pass {
            pass: next.number(),
            passes: plan.passes,
            what: if next == Round::Policy {
                "policy normal equations"
            } else {
                "costs"
            },
            samples: None,
        });
        for (rec, &i) in recs.iter().zip(&indices) {
            let name = g.first[i].0.clone();
            let expected = g.first[i].1.samples;
            match &fitted {
                None => policy.push(policy_sums_of(
                    &name,
                    &rec.path,
                    expected,
                    &policy_part(&plan, i, rec, expected, progress)?,
                )),
                Some(pol) => costs.push(joint_cost_part(
                    &plan, pol, i, &name, rec, expected, progress,
                )?),
            }
        }
        Ok::<(), PipelineError>(())
    })?;
    Ok(StatsFile {
        format: STATS_FORMAT.to_owned(),
        version: STATS_VERSION,
        robot: robot.clone(),
        settings: g.settings,
        round: next,
        after: Some(AfterRounds {
            digest,
            constraints: cfg.constraints,
            ridge: cfg.ridge,
        }),
        recordings: Vec::new(),
        policy,
        costs,
        pass: None,
    })
}

/// "the generic task with local models", as messages say it.
fn task_label(cfg: &LearnConfig) -> String {
    format!(
        "the {} task{}{}",
        cfg.task.name(),
        if cfg.with_task {
            " with a task b(x)"
        } else {
            ""
        },
        if cfg.local_models > 0 {
            " with local models"
        } else {
            ""
        }
    )
}

fn policy_sums_of(
    name: &str,
    path: &Path,
    samples: usize,
    part: &PolicyPart,
) -> RecordingPolicySums {
    let (local, equations, nu_sq, pu_sq) = match part {
        PolicyPart::Global(ps) => (
            false,
            vec![StoredEquations::of(&ps.equations)],
            ps.nu_sq,
            ps.pu_sq,
        ),
        PolicyPart::Local(ne) => (
            true,
            ne.iter().flatten().map(StoredEquations::of).collect(),
            0.0,
            0.0,
        ),
    };
    RecordingPolicySums {
        name: name.to_owned(),
        file: path.display().to_string(),
        samples,
        local,
        equations,
        nu_sq,
        pu_sq,
    }
}

fn policy_part_of(r: &RecordingPolicySums) -> Result<PolicyPart> {
    let equations = r
        .equations
        .iter()
        .map(StoredEquations::restore)
        .collect::<Result<Vec<_>>>()?;
    if r.local {
        return Ok(PolicyPart::Local(
            (!equations.is_empty()).then_some(equations),
        ));
    }
    let [equations] = <[NormalEquations; 1]>::try_from(equations).map_err(|e| {
        PipelineError::Invalid(format!(
            "{} sets of normal equations for one global model",
            e.len()
        ))
    })?;
    if !(r.nu_sq.is_finite() && r.pu_sq.is_finite()) {
        return Err(PipelineError::Invalid(
            "a residual sum is not finite".into(),
        ));
    }
    Ok(PolicyPart::Global(PolicySums {
        equations,
        nu_sq: r.nu_sq,
        pu_sq: r.pu_sq,
    }))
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

    /// Reads statistics files, each with its path (as [`learn_from_stats`] and
    /// [`recording_stats`] take them).
    ///
    /// # Errors
    /// [`load`](Self::load)'s, for the first file that fails.
    pub fn load_all(paths: &[PathBuf]) -> Result<Vec<(PathBuf, StatsFile)>> {
        paths
            .iter()
            .map(|p| Ok((p.clone(), Self::load(p)?)))
            .collect()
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

/// The sums of a set of statistics files, checked and in order: the first round's of each
/// recording (in the order given), and the later rounds' in that order, with the digests
/// that later rounds record.
struct Gathered {
    settings: StatsSettings,
    first: Vec<(String, ConstraintSums)>,
    digest1: String,
    policy: Option<Vec<PolicyPart>>,
    digest2: Option<String>,
    costs: Option<Vec<DemoCosts>>,
}

/// SHA-256 (hex) of `value`'s JSON.
fn digest_of(value: &impl Serialize) -> Result<String> {
    use sha2::Digest;
    let bytes = serde_json::to_vec(value).map_err(|e| PipelineError::Invalid(e.to_string()))?;
    Ok(sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

fn gather(
    robot: &RobotInfo,
    chain: &SerialChain,
    files: &[(PathBuf, StatsFile)],
    cfg: &LearnConfig,
) -> Result<Gathered> {
    let Some((first_path, first)) = files.first() else {
        return Err(PipelineError::Invalid("no statistics files".into()));
    };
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
        let others = usize::from(f.pass.is_some() != (f.round == Round::Pass));
        let held = match f.round {
            Round::Constraint => (f.policy.len() + f.costs.len() + others, f.after.is_some()),
            Round::Policy => (
                f.recordings.len() + f.costs.len() + others,
                f.after.is_none(),
            ),
            Round::Costs => (
                f.recordings.len() + f.policy.len() + others,
                f.after.is_none(),
            ),
            Round::Pass => (
                f.recordings.len() + f.policy.len() + f.costs.len() + others,
                f.after.is_none(),
            ),
        };
        if held != (0, false) {
            return Err(PipelineError::Invalid(format!(
                "'{}': a round-{} file holding other rounds' sums (damaged): make it again \
                 with `capl stats`",
                p.display(),
                f.round_number()
            )));
        }
    }
    let n = chain.dof();
    let mut sums: Vec<(String, ConstraintSums)> = Vec::new();
    let mut stored: Vec<&RecordingSums> = Vec::new();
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
                    tool: r.tool.map(|[position, axis]| ToolSums { position, axis }),
                },
            ));
            stored.push(r);
        }
    }
    if sums.is_empty() {
        return Err(PipelineError::Invalid(
            "none of the statistics files holds first-round sums (`capl stats` without \
             --after): give every recording's"
                .into(),
        ));
    }
    let digest1 = digest_of(&(&want, later_options(cfg), &stored))?;
    let names: Vec<&str> = sums.iter().map(|(n, _)| n.as_str()).collect();
    // Per recording (first-round order): its entry in the round's file, and that file.
    let later = |round: Round, expected: &str| -> Result<Option<Vec<(usize, &StatsFile)>>> {
        let mut at: Vec<Option<(usize, &Path, &StatsFile)>> = vec![None; names.len()];
        let mut any = false;
        for (p, f) in files.iter().filter(|(_, f)| f.round == round) {
            any = true;
            let after = f.after.as_ref().map(|a| a.digest.as_str()).unwrap_or("");
            if after != expected {
                let opts = f.after.as_ref().map_or(String::new(), |a| {
                    format!(
                        " (made with --constraints {:?}, ridge {})",
                        a.constraints, a.ridge
                    )
                });
                return Err(PipelineError::Invalid(format!(
                    "'{}' holds round-{} sums made after other earlier-round files or \
                     options{opts} than these: make it again with `capl stats FILE --after` \
                     the earlier rounds' files given here, in this order, and the same options",
                    p.display(),
                    round.number()
                )));
            }
            for (k, (name, samples)) in f.summaries().into_iter().enumerate() {
                let mut matches = names.iter().enumerate().filter(|(_, n)| **n == name);
                let (Some((i, _)), None) = (matches.next(), matches.next()) else {
                    return Err(PipelineError::Invalid(format!(
                        "'{}', recording {k} ('{name}'): {} recordings of that name in the \
                         first round's files (each needs one, under a name of its own)",
                        p.display(),
                        names.iter().filter(|n| **n == name).count()
                    )));
                };
                if samples != sums[i].1.samples {
                    return Err(PipelineError::Invalid(format!(
                        "'{}', recording '{name}': {samples} samples, its first round {}: \
                         the recording changed between rounds",
                        p.display(),
                        sums[i].1.samples
                    )));
                }
                if let Some((_, earlier, _)) = at[i] {
                    return Err(PipelineError::Invalid(format!(
                        "round-{} sums of '{name}' in both '{}' and '{}': give each once",
                        round.number(),
                        earlier.display(),
                        p.display()
                    )));
                }
                at[i] = Some((k, p.as_path(), f));
            }
        }
        if !any {
            return Ok(None);
        }
        let missing: Vec<&str> = names
            .iter()
            .zip(&at)
            .filter(|(_, a)| a.is_none())
            .map(|(n, _)| *n)
            .collect();
        if !missing.is_empty() {
            return Err(PipelineError::Invalid(format!(
                "round-{} sums of {} recording(s) missing ({}{}): give every recording's",
                round.number(),
                missing.len(),
                missing[..missing.len().min(5)].join(", "),
                if missing.len() > 5 { ", ..." } else { "" }
            )));
        }
        Ok(Some(
            at.into_iter().flatten().map(|(k, _, f)| (k, f)).collect(),
        ))
    };
    let (policy, digest2) = match later(Round::Policy, &digest1)? {
        None => (None, None),
        Some(at) => {
            let stored: Vec<&RecordingPolicySums> =
                at.iter().filter_map(|&(k, f)| f.policy.get(k)).collect();
            let parts = stored
                .iter()
                .map(|r| {
                    policy_part_of(r).map_err(|e| {
                        PipelineError::Invalid(format!("round-2 sums of '{}': {e}", r.name))
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            (Some(parts), Some(digest_of(&(&digest1, &stored))?))
        }
    };
    let costs = match &digest2 {
        None => {
            if files.iter().any(|(_, f)| f.round == Round::Costs) {
                return Err(PipelineError::Invalid(
                    "round-3 sums without the round-2 files they were made after: give both".into(),
                ));
            }
            None
        }
        Some(d2) => later(Round::Costs, d2)?.map(|at| {
            at.iter()
                .filter_map(|&(k, f)| f.costs.get(k).cloned())
                .collect()
        }),
    };
    Ok(Gathered {
        settings: want,
        first: sums,
        digest1,
        policy,
        digest2,
        costs,
    })
}

/// Merges statistics files and learns from them what [`super::learn_recordings`] learns
/// from the recordings they summarise. The files hold every round the task takes: the first
/// round's alone for the constant task with one global model; with the second round's
/// ([`recording_stats`] after the first round's files) for a constraint that depends on the
/// state or local models; with the third's too for local models or a task `b ≠ 0`.
///
/// # Errors
/// [`PipelineError::Invalid`] for files made on another robot (URDF hash), with other
/// settings than `cfg`'s or after other files, for missing or doubled recordings, and for a
/// round the task takes that the files do not hold (naming the command that makes it); then
/// as [`super::learn_recordings`].
pub fn learn_from_stats(
    robot: &RobotInfo,
    chain: &SerialChain,
    files: &[(PathBuf, StatsFile)],
    cfg: &LearnConfig,
) -> Result<Learned> {
    super::stream::check_supported(cfg)?;
    let g = gather(robot, chain, files, cfg)?;
    if cfg.task == TaskKind::PlanarSurface {
        unique_names(&g)?;
        let mut rounds = FileRounds::new(files, &g, Vec::new(), &|_| {});
        let learned = planar_from_sums(
            robot,
            chain,
            &g.first,
            cfg,
            StreamOptions::default().wander_lags,
            &|_| None,
            &mut rounds,
            &|_| {},
        )?;
        rounds.check_all_used()?;
        return match (learned, rounds.missing) {
            (Some(l), _) => Ok(l),
            (None, Some(m)) => Err(PipelineError::RoundNeeded(format!(
                "the planar-surface task's pass {} ({}) of {} is not in the files given: map \
                 each recording again with `capl stats FILE --after` these files (in this \
                 order, with the same options), then learn from all passes' files \
                 (`capl learn --from-stats`)",
                m.number,
                m.what,
                names_list(&m.names)
            ))),
            (None, None) => Err(PipelineError::Invalid("a pass gave no sums".into())),
        };
    }
    with_task_regressor!(cfg.task, cfg.with_task, chain, |reg, spec| {
        reduce(reg, spec, robot, chain, g, cfg)
    })
}

fn reduce<R: ConstraintRegressor + Clone>(
    reg: R,
    spec: RegressorSpec,
    robot: &RobotInfo,
    chain: &SerialChain,
    g: Gathered,
    cfg: &LearnConfig,
) -> Result<Learned> {
    let plan: JointPlan<R> = joint_plan(&reg, chain, &g.first, cfg)?;
    let held = 1 + usize::from(g.policy.is_some()) + usize::from(g.costs.is_some());
    if held > plan.passes {
        return Err(PipelineError::Invalid(format!(
            "{} takes {} round(s), and the files given hold {held}: leave out the later \
             rounds' files",
            task_label(cfg),
            plan.passes
        )));
    }
    if held < plan.passes {
        return Err(PipelineError::RoundNeeded(format!(
            "{} takes {} rounds (its policy needs each recording's constraint first{}), and \
             the files given hold {held}: map each recording again with `capl stats FILE \
             --after` these files (in this order, with the same options), then learn from \
             all rounds' files (`capl learn --from-stats`)",
            task_label(cfg),
            plan.passes,
            if plan.passes == 3 {
                ", its costs the policy"
            } else {
                ""
            }
        )));
    }
    let Some(parts) = g.policy else {
        return one_round_model(plan, spec, robot, &g.first, cfg);
    };
    let policy = fit_joint_policy(&plan, &parts, cfg)?;
    let table = match g.costs {
        Some(table) => table,
        None => costs_of_parts(&policy, &g.first, &parts)?,
    };
    model_of(robot, plan, spec, policy, table, &g.first, cfg)
}

/// The learn options later rounds depend on besides the settings: the constraint count, the
/// ridge and, for the planar-surface task, the κ basis, η joints and tool axis.
fn later_options(cfg: &LearnConfig) -> serde_json::Value {
    let mut v = serde_json::json!({"constraints": cfg.constraints, "ridge": cfg.ridge});
    if cfg.task == TaskKind::PlanarSurface {
        v["kappa"] = format!("{:?}", cfg.kappa_choice()).into();
        v["eta"] = cfg.eta.clone().into();
        v["tool_axis"] = serde_json::json!(cfg.tool_axis);
    }
    v
}

/// Refuses first-round recordings of one name: later rounds find their recordings by name.
fn unique_names(g: &Gathered) -> Result<()> {
    let mut seen = std::collections::HashSet::new();
    for (name, _) in &g.first {
        if !seen.insert(name.as_str()) {
            return Err(PipelineError::Invalid(format!(
                "two recordings named '{name}' in the first round's files: later rounds find \
                 recordings by name (the file stem), so rename one and make its sums again"
            )));
        }
    }
    Ok(())
}

/// "'a', 'b' and 3 more", as messages name recordings.
fn names_list(names: &[String]) -> String {
    let shown: Vec<String> = names.iter().take(5).map(|n| format!("'{n}'")).collect();
    match names.len() {
        0 => "no recording".into(),
        k if k > 5 => format!("{} and {} more", shown.join(", "), k - 5),
        _ => shown.join(", "),
    }
}

/// A pass the files lack: its number, what it accumulates and the recordings it needs.
struct MissingPass {
    number: usize,
    what: &'static str,
    names: Vec<String>,
}

/// The planar-surface passes after the first, from statistics files: each pass the files
/// hold (checked against the running digest of the passes before it), and, at the first they
/// do not, this job's recordings read (`mine`) or, for a merge, what is missing.
struct FileRounds<'a> {
    files: &'a [(PathBuf, StatsFile)],
    names: Vec<String>,
    samples: Vec<usize>,
    digest: String,
    number: usize,
    mine: Vec<usize>,
    progress: &'a (dyn Fn(Progress) + Sync),
    /// Which of `files` a pass took its sums from.
    used: Vec<bool>,
    wrote: Option<(StoredPass, String)>,
    missing: Option<MissingPass>,
}

impl<'a> FileRounds<'a> {
    fn new(
        files: &'a [(PathBuf, StatsFile)],
        g: &Gathered,
        mine: Vec<usize>,
        progress: &'a (dyn Fn(Progress) + Sync),
    ) -> Self {
        Self {
            files,
            names: g.first.iter().map(|(n, _)| n.clone()).collect(),
            samples: g.first.iter().map(|(_, d)| d.samples).collect(),
            digest: g.digest1.clone(),
            number: 1,
            mine,
            progress,
            used: vec![false; files.len()],
            wrote: None,
            missing: None,
        }
    }

    /// Refuses pass files no pass took sums from: made under other options (another κ basis,
    /// η joints), or after other files.
    fn check_all_used(&self) -> Result<()> {
        for ((p, f), used) in self.files.iter().zip(&self.used) {
            if let (Some(pass), false) = (&f.pass, used) {
                return Err(PipelineError::Invalid(format!(
                    "'{}' holds pass {} ({}) sums that these files and options do not lead \
                     to: made after other files or options (--kappa, --eta, --tool-axis, \
                     --constraints); make it again with `capl stats FILE --after` the files \
                     given here",
                    p.display(),
                    pass.number,
                    pass.what
                )));
            }
        }
        Ok(())
    }

    /// The stored sums of pass `key` for `which`, in order, checked.
    fn held(&mut self, key: &str, which: &[usize]) -> Result<Option<Vec<&'a serde_json::Value>>> {
        let mut at: Vec<Option<(&'a serde_json::Value, &'a Path)>> = vec![None; which.len()];
        let mut any = false;
        for (k, (p, f)) in self.files.iter().enumerate() {
            let Some(pass) = f.pass.as_ref().filter(|s| s.key == key) else {
                continue;
            };
            any = true;
            self.used[k] = true;
            if f.after.as_ref().map(|a| a.digest.as_str()) != Some(self.digest.as_str()) {
                return Err(PipelineError::Invalid(format!(
                    "'{}' holds pass {} ({}) sums made after other earlier files or options \
                     than these: make it again with `capl stats FILE --after` the earlier \
                     passes' files given here, in this order, and the same options",
                    p.display(),
                    pass.number,
                    pass.what
                )));
            }
            for r in &pass.recordings {
                let k = which
                    .iter()
                    .position(|&i| self.names[i] == r.name)
                    .ok_or_else(|| {
                        PipelineError::Invalid(format!(
                            "'{}': pass {} sums of '{}', which that pass does not need \
                             (damaged, or made after other files)",
                            p.display(),
                            pass.number,
                            r.name
                        ))
                    })?;
                if r.samples != self.samples[which[k]] {
                    return Err(PipelineError::Invalid(format!(
                        "'{}', recording '{}': {} samples, its first pass {}: the recording \
                         changed between passes",
                        p.display(),
                        r.name,
                        r.samples,
                        self.samples[which[k]]
                    )));
                }
                if let Some((_, earlier)) = at[k] {
                    return Err(PipelineError::Invalid(format!(
                        "pass {} sums of '{}' in both '{}' and '{}': give each once",
                        pass.number,
                        r.name,
                        earlier.display(),
                        p.display()
                    )));
                }
                at[k] = Some((&r.sums, p.as_path()));
            }
        }
        if !any {
            return Ok(None);
        }
        let missing: Vec<String> = which
            .iter()
            .zip(&at)
            .filter(|(_, a)| a.is_none())
            .map(|(&i, _)| self.names[i].clone())
            .collect();
        if !missing.is_empty() {
            return Err(PipelineError::Invalid(format!(
                "pass {} ({key}) sums of {} missing: give every recording's",
                self.number,
                names_list(&missing)
            )));
        }
        Ok(Some(at.into_iter().flatten().map(|(v, _)| v).collect()))
    }
}

impl PassSums for FileRounds<'_> {
    fn pass<T: Serialize + serde::de::DeserializeOwned>(
        &mut self,
        key: &str,
        what: &'static str,
        which: &[usize],
        pass: &dyn Fn(usize) -> Result<T>,
    ) -> Result<Option<Vec<T>>> {
        self.number += 1;
        if let Some(values) = self.held(key, which)? {
            let decoded = values
                .iter()
                .zip(which)
                .map(|(v, &i)| {
                    T::deserialize(*v).map_err(|e| {
                        PipelineError::Invalid(format!(
                            "pass {} sums of '{}' damaged ({e})",
                            self.number, self.names[i]
                        ))
                    })
                })
                .collect::<Result<Vec<T>>>()?;
            self.digest = digest_of(&(&self.digest, key, &values))?;
            return Ok(Some(decoded));
        }
        if self.mine.is_empty() {
            self.missing = Some(MissingPass {
                number: self.number,
                what,
                names: which.iter().map(|&i| self.names[i].clone()).collect(),
            });
            return Ok(None);
        }
        (self.progress)(Progress::Pass {
            pass: self.number,
            passes: self.number,
            what,
            samples: None,
        });
        let mut recordings = Vec::new();
        for &i in which.iter().filter(|i| self.mine.contains(i)) {
            let sums = serde_json::to_value(pass(i)?)
                .map_err(|e| PipelineError::Invalid(e.to_string()))?;
            recordings.push(PassRecording {
                name: self.names[i].clone(),
                samples: self.samples[i],
                sums,
            });
        }
        self.wrote = Some((
            StoredPass {
                key: key.to_owned(),
                what: what.to_owned(),
                number: self.number,
                recordings,
            },
            self.digest.clone(),
        ));
        Ok(None)
    }

    fn plan(&mut self, _more: usize) {}
}

/// The next planar-surface pass over `paths`, after the earlier passes' files.
fn planar_pass(
    robot: &RobotInfo,
    chain: &SerialChain,
    recs: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    after: &[(PathBuf, StatsFile)],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StatsFile> {
    let (g, indices) = round_inputs(robot, chain, recs, cfg, opts, after)?;
    let mine: Vec<(usize, &Recording)> = indices.iter().copied().zip(recs).collect();
    let mut rounds = FileRounds::new(after, &g, indices, progress);
    let rec_of = |i: usize| mine.iter().find(|(k, _)| *k == i).map(|(_, r)| *r);
    let learned = planar_from_sums(
        robot,
        chain,
        &g.first,
        cfg,
        opts.wander_lags,
        &rec_of,
        &mut rounds,
        progress,
    )?;
    rounds.check_all_used()?;
    let Some((pass, digest)) = rounds.wrote.filter(|_| learned.is_none()) else {
        return Err(PipelineError::Invalid(
            "the files given hold every pass: learn from them (`capl learn --from-stats`)".into(),
        ));
    };
    Ok(StatsFile {
        format: STATS_FORMAT.to_owned(),
        version: STATS_VERSION,
        robot: robot.clone(),
        settings: g.settings,
        round: Round::Pass,
        after: Some(AfterRounds {
            digest,
            constraints: cfg.constraints,
            ridge: cfg.ridge,
        }),
        recordings: Vec::new(),
        policy: Vec::new(),
        costs: Vec::new(),
        pass: Some(pass),
    })
}

/// Statistics files of one round merged into one, so that later rounds' jobs read few files:
/// first-round files with every recording's sums in the order given, each recording's sample
/// of states (for local models) cut to the states the merged sample keeps; files of a later
/// round (or planar-surface pass) made after the same files, with their recordings' sums
/// together. Learning from the merged file gives the model of learning from the files merged,
/// and files made after either merge with both.
///
/// # Errors
/// [`PipelineError::Invalid`] naming the file for one of another robot, settings or round
/// than the first's (or made after other files), or with a damaged sample of states.
pub fn merge_stats(files: &[(PathBuf, StatsFile)]) -> Result<StatsFile> {
    let Some((first_path, first)) = files.first() else {
        return Err(PipelineError::Invalid(
            "no statistics files to merge".into(),
        ));
    };
    let n = first.robot.joint_names.len();
    let cap = first.settings.reservoir;
    let mut recordings: Vec<RecordingSums> = Vec::new();
    let mut parts = Vec::new();
    let key = |f: &StatsFile| (f.round, f.pass.as_ref().map(|p| p.key.clone()));
    if first.round != Round::Constraint {
        let mut merged = first.clone();
        for (p, f) in &files[1..] {
            if key(f) != key(first)
                || f.after != first.after
                || f.robot != first.robot
                || f.settings != first.settings
            {
                return Err(PipelineError::Invalid(format!(
                    "'{}' holds other sums than '{}' (another round or pass, made after other \
                     files or options, or on another robot): merge files of one round",
                    p.display(),
                    first_path.display()
                )));
            }
            merged.policy.extend(f.policy.iter().cloned());
            merged.costs.extend(f.costs.iter().cloned());
            if let (Some(m), Some(x)) = (merged.pass.as_mut(), f.pass.as_ref()) {
                m.recordings.extend(x.recordings.iter().cloned());
            }
        }
        return Ok(merged);
    }
    for (p, f) in files {
        if f.round != Round::Constraint {
            return Err(PipelineError::Invalid(format!(
                "'{}' holds round-{} sums, '{}' the first round's: merge files of one round",
                p.display(),
                f.round_number(),
                first_path.display()
            )));
        }
        if f.robot.urdf_sha256 != first.robot.urdf_sha256
            || f.robot.joint_names != first.robot.joint_names
            || f.settings != first.settings
        {
            return Err(PipelineError::Invalid(format!(
                "'{}' was made on another robot or with other settings than '{}': merge files \
                 of one chain made with the same options",
                p.display(),
                first_path.display()
            )));
        }
        for r in &f.recordings {
            let file = u32::try_from(parts.len()).unwrap_or(u32::MAX);
            let part = Reservoir::from_parts(
                cap,
                n,
                file,
                r.reservoir.clone(),
                r.reservoir_states.clone(),
            )
            .map_err(|why| {
                PipelineError::Invalid(format!("'{}', recording '{}': {why}", p.display(), r.name))
            })?;
            parts.push(part);
            recordings.push(r.clone());
        }
    }
    for (r, part) in recordings.iter_mut().zip(Reservoir::cut(&parts)) {
        let (ids, states) = part.parts();
        r.reservoir = ids;
        r.reservoir_states = states;
    }
    Ok(StatsFile {
        recordings,
        ..first.clone()
    })
}

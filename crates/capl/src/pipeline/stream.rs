//! Learning from ROS 2 recordings too long to hold: each recording is one demonstration, read
//! block by block ([`capl_dataset::fold_joint_states`]) in passes that only keep sums. The
//! closed form needs nothing else: the constraint from its statistics `Σ h hᵀ`, `Σ Φ_A Φ_Aᵀ`
//! (eqs 18-21), then, with each demonstration's constraint known, the policy from its normal
//! equations (eq 24), then the costs (eqs 11, 13, 14). Memory is the model's and a few chunks',
//! whatever the recordings' length; the result is [`learn`](super::learn())'s on the imported
//! demonstrations, to rounding.

use std::path::{Path, PathBuf};

use capl_constraint::{
    ConstraintDiagnosis, ConstraintModel, ConstraintRegressor, EstimationOptions, SampleStatistics,
    Samples, similarity_from_statistics,
};
use capl_dataset::{JointBlock, Ros2Import, StreamReport, fold_joint_states};
use capl_kinematics::SerialChain;
use capl_linalg::faer::linalg::matmul::matmul;
use capl_linalg::faer::{Accum, Mat, MatRef, Par};
use capl_policy::{
    Costs, DemoCosts, FitOptions, LearnedPolicy, LinearFeatures, LinearMoments, LinearPolicy,
    LocallyWeightedFeatures, NormalEquations, PolicySpec, ProjectedSamples, RegressorSpec,
    RobotInfo, TrainingSummary, constraint_spec, costs,
};

use super::learn::{
    LearnConfig, Learned, TaskKind, finish, kmeans_on, refuse_unexcited_by, surface_constraints_at,
    training_note, warn_variety,
};
use crate::error::{PipelineError, Result};

/// Options of [`learn_recordings`].
#[derive(Debug, Clone, PartialEq)]
pub struct StreamOptions {
    /// How the recordings are read: topic, clock, glitches, damaged chunks (see
    /// [`recording_import`] for the chain's joint names and speed limits).
    pub import: Ros2Import,
    /// States kept for the k-means of local models: the samples of smallest seeded hash over
    /// all recordings (every state when there are fewer), in recording order.
    pub reservoir: usize,
    /// Lags of the planar-task policy's wander autocorrelation computed per pass over a
    /// recording (at least 1; a wander that has not decorrelated by then gets further passes,
    /// each of as many lags as computed so far).
    pub wander_lags: usize,
}

impl Default for StreamOptions {
    fn default() -> Self {
        Self {
            import: Ros2Import::default(),
            reservoir: 1 << 16,
            wander_lags: 2048,
        }
    }
}

/// What [`learn_recordings`] reports while it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// A pass over the recordings starts (`pass` of `passes`, from 1).
    Pass {
        /// This pass.
        pass: usize,
        /// Passes in all.
        passes: usize,
        /// What it accumulates.
        what: &'static str,
        /// Samples it will read, when known (after the first pass).
        samples: Option<usize>,
    },
    /// Samples read (called from the reading threads).
    Samples(usize),
}

/// What [`learn_recordings`] produced.
#[derive(Debug, Clone)]
pub struct StreamLearned {
    /// The model and its diagnoses, as [`learn`](super::learn()) gives them.
    pub learned: Learned,
    /// Each recording's read (of the first pass).
    pub reports: Vec<(PathBuf, StreamReport)>,
    /// Passes made over the recordings.
    pub passes: usize,
}

/// `base` with the chain's joint names (chain order) and, unless given, its velocity limits
/// as the glitch detection's speed limits: how a recording of this chain is read.
pub fn recording_import(chain: &SerialChain, base: &Ros2Import) -> Ros2Import {
    let mut o = base.clone();
    o.joint_names = Some(chain.joint_names().map(str::to_owned).collect());
    if o.glitches.speed_limits.is_none() {
        o.glitches.speed_limits = Some(chain.limits().map(|l| l.velocity).collect());
    }
    o
}

/// One demonstration to learn from streaming: a ROS 2 recording, or one demonstration of a
/// capl dataset (a topic of its file), with how it is read.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The MCAP file.
    pub path: PathBuf,
    /// The demonstration's name: a recording's file stem (as an import names it), a dataset
    /// demonstration's own.
    pub name: String,
    /// How it is read: its JointState topic, clock, glitches, damaged chunks. Learning sets
    /// the chain's joint names and speed limits ([`recording_import`]).
    pub import: Ros2Import,
}

impl Recording {
    /// The ROS 2 recording at `path`, read with `import`, named by its file stem.
    pub fn ros2(path: impl Into<PathBuf>, import: &Ros2Import) -> Self {
        let path = path.into();
        Self {
            name: name_of(&path),
            path,
            import: import.clone(),
        }
    }

    /// The demonstrations of `paths` in order: each ROS 2 recording read with `import`, and
    /// every demonstration of each capl dataset ([`Recording::of_dataset`]).
    ///
    /// # Errors
    /// As [`Recording::of_dataset`]; a file that cannot be opened.
    pub fn of_paths(
        paths: &[PathBuf],
        chain: &SerialChain,
        import: &Ros2Import,
    ) -> Result<Vec<Self>> {
        let mut recs = Vec::with_capacity(paths.len());
        for p in paths {
            if capl_dataset::is_capl_dataset(p)? {
                recs.extend(Self::of_dataset(p, chain)?);
            } else {
                recs.push(Self::ros2(p, import));
            }
        }
        Ok(recs)
    }

    /// Every demonstration of the capl dataset at `path`, each read from its own topic with
    /// the dataset's stamps and glitch detection off (a dataset's samples were filtered when
    /// they were imported): what [`learn`](super::learn()) learns from after
    /// [`demo_mats`](super::demo_mats), streamed. Reads only the start of the file.
    ///
    /// # Errors
    /// The dataset's reading errors; [`PipelineError::JointMismatch`] for a demonstration
    /// whose joints are not the chain's, in chain order.
    pub fn of_dataset(path: impl Into<PathBuf>, chain: &SerialChain) -> Result<Vec<Self>> {
        let path = path.into();
        let header = capl_dataset::read_dataset_header(&path)?;
        let names: Vec<&str> = chain.joint_names().collect();
        header
            .demonstrations
            .into_iter()
            .map(|d| {
                if d.joint_names != names {
                    return Err(PipelineError::JointMismatch {
                        demonstration: d.name,
                        expected: names.join(","),
                        found: d.joint_names.join(","),
                    });
                }
                Ok(Self {
                    path: path.clone(),
                    name: d.name,
                    import: Ros2Import {
                        joint_topic: d.joint_topic,
                        time_source: capl_dataset::TimeSource::HeaderStamp,
                        velocity: capl_dataset::VelocityChoice::FromMessage,
                        glitches: capl_dataset::GlitchOptions {
                            policy: capl_dataset::OutlierPolicy::Off,
                            ..capl_dataset::GlitchOptions::default()
                        },
                        ..Ros2Import::default()
                    },
                })
            })
            .collect()
    }

    /// `'file'`, and the demonstration's name when it is not the file's stem (one of a
    /// dataset's).
    pub fn label(&self) -> String {
        if self.name == name_of(&self.path) {
            format!("'{}'", self.path.display())
        } else {
            format!("'{}' ({})", self.path.display(), self.name)
        }
    }
}

/// Learns one constraint per recording and one policy common to all, as
/// [`learn`](super::learn()) does on the imported recordings, in passes over the files that keep
/// only sums: the constraint statistics (and action moments, first poses, a bounded sample of
/// states for local models), then the policy's normal equations, then the costs. Every task
/// ([`TaskKind::Constant`], [`TaskKind::Generic`], and [`TaskKind::PlanarSurface`] in the
/// passes of its own module), with one global or locally weighted policy.
///
/// # Errors
/// [`PipelineError::Invalid`] for what only the in-memory path does (robust estimation,
/// position-dependent constraints); the reading errors of each file (naming the file, chunk and
/// message), then [`learn`](super::learn())'s.
pub fn learn_recordings(
    robot: &RobotInfo,
    chain: &SerialChain,
    paths: &[PathBuf],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StreamLearned> {
    let recordings: Vec<Recording> = paths
        .iter()
        .map(|p| Recording::ros2(p, &opts.import))
        .collect();
    learn_streamed(robot, chain, &recordings, cfg, opts, progress)
}

/// [`learn_recordings`] on any demonstrations read streaming: ROS 2 recordings and capl
/// datasets' demonstrations ([`Recording::of_dataset`]), each read as its own
/// [`Recording::import`] says (`opts.import` is not used).
///
/// # Errors
/// As [`learn_recordings`].
pub fn learn_streamed(
    robot: &RobotInfo,
    chain: &SerialChain,
    recordings: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StreamLearned> {
    if recordings.is_empty() {
        return Err(PipelineError::Invalid("no recordings to learn from".into()));
    }
    check_supported(cfg)?;
    let recs = for_chain(chain, recordings);
    match cfg.task {
        TaskKind::PlanarSurface => {
            super::stream_planar::learn_planar(robot, chain, &recs, cfg, opts, progress)
        }
        task => with_task_regressor!(task, cfg.with_task, chain, |reg, spec| {
            joint_space(reg, spec, robot, chain, &recs, cfg, opts, progress)
        }),
    }
}

/// The recordings with the chain's joint names and speed limits ([`recording_import`]).
pub(super) fn for_chain(chain: &SerialChain, recordings: &[Recording]) -> Vec<Recording> {
    recordings
        .iter()
        .map(|r| Recording {
            import: recording_import(chain, &r.import),
            ..r.clone()
        })
        .collect()
}

/// Refuses what only the in-memory path does.
pub(super) fn check_supported(cfg: &LearnConfig) -> Result<()> {
    let unsupported = match cfg.task {
        _ if cfg.robust.is_some() => Some("robust estimation (--robust)"),
        _ if cfg.constraint_local_models > 0 => {
            Some("position-dependent constraints (--constraint-local-models)")
        }
        _ => None,
    };
    match unsupported {
        Some(what) => Err(PipelineError::Invalid(format!(
            "learning from recordings directly does not do {what} yet: import them \
             (`capl import`) and learn from the dataset"
        ))),
        None => Ok(()),
    }
}

/// A recording's name as a demonstration: its file stem (as an import names it).
pub(super) fn name_of(path: &Path) -> String {
    path.file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned())
}

/// The samples of a block as the learners' view.
pub(super) fn samples_of<'a>(b: &JointBlock<'a>) -> Result<Samples<'a>> {
    let q = MatRef::from_column_major_slice(b.q, b.n, b.len());
    let u = MatRef::from_column_major_slice(b.u, b.n, b.len());
    Ok(Samples::new(q, u)?)
}

/// Reads one recording, folding its blocks; errors name the file. A later pass gives
/// `expected`, the samples of the first: a recording that changed between passes (still being
/// written, or replaced) would mix sums of two recordings, and is refused.
pub(super) fn read<A: Send>(
    rec: &Recording,
    expected: Option<usize>,
    identity: impl Fn() -> A + Sync,
    fold: impl Fn(&mut A, &JointBlock<'_>) -> Result<()> + Sync,
    merge: impl Fn(&mut A, A),
) -> Result<(A, StreamReport)> {
    let (a, report) =
        fold_joint_states(&rec.path, &rec.import, identity, fold, merge).map_err(|e| {
            PipelineError::Step {
                step: format!("reading {}", rec.label()),
                source: Box::new(e),
            }
        })?;
    if let Some(first) = expected
        && first != report.samples
    {
        return Err(PipelineError::Invalid(format!(
            "{} changed between passes over it ({first} samples, then {}): learn from \
             recordings that are no longer being written",
            rec.label(),
            report.samples
        )));
    }
    Ok((a, report))
}

/// The first pass's sums of one recording.
#[derive(Debug, Clone)]
pub(super) struct ConstraintSums {
    pub(super) stats: SampleStatistics,
    /// `Σ u uᵀ` (`n x n`, row-major).
    pub(super) moments: Vec<f64>,
    pub(super) samples: usize,
    /// The first sample's joint positions.
    pub(super) first: Option<Vec<f64>>,
    pub(super) reservoir: Reservoir,
    /// `Σ φ φᵀ`, `Σ u φᵀ`, `Σ u uᵀ` (`φ = [q; 1]`), kept when the constraint cannot depend on
    /// the state: then the global policy's fit and costs need no further pass.
    pub(super) linear: Option<LinearMoments>,
    /// `Σ p_T` and `Σ z_T` over the samples, kept for the planar-task policy's plane frame
    /// and origin.
    pub(super) tool: Option<ToolSums>,
}

/// Sums of the tool's position and axis over samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct ToolSums {
    pub(super) position: [f64; 3],
    pub(super) axis: [f64; 3],
}

impl ConstraintSums {
    fn merge(&mut self, other: Self) -> Result<()> {
        self.stats.merge(&other.stats)?;
        self.moments
            .iter_mut()
            .zip(&other.moments)
            .for_each(|(a, b)| *a += b);
        self.samples += other.samples;
        if self.first.is_none() {
            self.first = other.first;
        }
        self.reservoir.merge(other.reservoir);
        if let (Some(a), Some(b)) = (self.linear.as_mut(), other.linear.as_ref()) {
            a.merge(b)?;
        }
        if let (Some(a), Some(b)) = (self.tool.as_mut(), other.tool.as_ref()) {
            for i in 0..3 {
                a.position[i] += b.position[i];
                a.axis[i] += b.axis[i];
            }
        }
        Ok(())
    }
}

/// A bounded sample of states: the `cap` of smallest key, the key a seeded hash of the
/// recording and sample index, so that any grouping of the merges keeps the same states.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Reservoir {
    cap: usize,
    n: usize,
    /// (key, recording, sample) per kept state.
    ids: Vec<(u64, u32, u64)>,
    states: Vec<f64>,
}

impl Reservoir {
    pub(super) fn new(cap: usize, n: usize) -> Self {
        Self {
            cap,
            n,
            ids: Vec::new(),
            states: Vec::new(),
        }
    }

    /// A recording's tag in the keys: FNV-1a of its name, so that keys do not depend on
    /// which job or list position read it.
    pub(super) fn tag(name: &str) -> u64 {
        name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    fn key(seed: u64, tag: u64, index: u64) -> u64 {
        // splitmix64 of the three.
        let mut z = seed
            ^ tag.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn offer(&mut self, seed: u64, tag: u64, file: u32, first: usize, q: &[f64]) {
        if self.cap == 0 {
            return;
        }
        let n = self.n;
        for (k, x) in q.chunks_exact(n).enumerate() {
            let index = (first + k) as u64;
            self.ids.push((Self::key(seed, tag, index), file, index));
            self.states.extend_from_slice(x);
        }
        self.trim();
    }

    /// `(key, sample index)` of each kept state, and the states.
    pub(super) fn parts(&self) -> (Vec<(u64, u64)>, Vec<f64>) {
        (
            self.ids.iter().map(|&(k, _, i)| (k, i)).collect(),
            self.states.clone(),
        )
    }

    /// A reservoir of recording `file` (its position in a merge) from stored [`parts`](Self::parts).
    pub(super) fn from_parts(
        cap: usize,
        n: usize,
        file: u32,
        ids: Vec<(u64, u64)>,
        states: Vec<f64>,
    ) -> std::result::Result<Self, String> {
        if states.len() != ids.len() * n || ids.len() > cap {
            return Err(format!(
                "a reservoir of {} states ({} numbers) does not fit {n} joints and {cap} states",
                ids.len(),
                states.len()
            ));
        }
        if states.iter().any(|v| !v.is_finite()) {
            return Err("a reservoir state is not finite".into());
        }
        Ok(Self {
            cap,
            n,
            ids: ids.into_iter().map(|(k, i)| (k, file, i)).collect(),
            states,
        })
    }

    fn merge(&mut self, other: Self) {
        self.ids.extend(other.ids);
        self.states.extend(other.states);
        self.trim();
    }

    /// Keeps the `cap` smallest keys (ties broken by recording and sample, so the set is
    /// unique).
    fn trim(&mut self) {
        if self.ids.len() <= self.cap {
            return;
        }
        let n = self.n;
        let mut order: Vec<usize> = (0..self.ids.len()).collect();
        order.select_nth_unstable_by_key(self.cap - 1, |&i| self.ids[i]);
        order.truncate(self.cap);
        order.sort_unstable();
        self.ids = order.iter().map(|&i| self.ids[i]).collect();
        self.states = order
            .iter()
            .flat_map(|&i| self.states[i * n..(i + 1) * n].iter().copied())
            .collect();
    }

    /// Each of `parts` cut to the states their merge keeps: merged again in any grouping, the
    /// cut parts keep the same states as the whole ones.
    pub(super) fn cut(parts: &[Reservoir]) -> Vec<Reservoir> {
        let (Some(first), true) = (parts.first(), parts.len() > 1) else {
            return parts.to_vec();
        };
        let mut all = Reservoir::new(first.cap, first.n);
        for p in parts {
            all.merge(p.clone());
        }
        let kept: std::collections::HashSet<(u32, u64)> =
            all.ids.iter().map(|&(_, f, i)| (f, i)).collect();
        parts
            .iter()
            .map(|p| {
                let mut out = Reservoir::new(p.cap, p.n);
                for (k, &(key, f, i)) in p.ids.iter().enumerate() {
                    if kept.contains(&(f, i)) {
                        out.ids.push((key, f, i));
                        out.states
                            .extend_from_slice(&p.states[k * p.n..(k + 1) * p.n]);
                    }
                }
                out
            })
            .collect()
    }

    /// The kept states in recording and sample order, one per column.
    pub(super) fn states(mut parts: Vec<Reservoir>) -> Mat<f64> {
        let n = parts.first().map_or(0, |r| r.n);
        let cap = parts.first().map_or(0, |r| r.cap);
        let mut all = Reservoir::new(cap, n);
        for p in parts.drain(..) {
            all.merge(p);
        }
        let mut order: Vec<usize> = (0..all.ids.len()).collect();
        order.sort_unstable_by_key(|&i| (all.ids[i].1, all.ids[i].2));
        Mat::from_fn(n, order.len(), |i, c| all.states[order[c] * n + i])
    }
}

/// Pass 1 over one recording: its constraint statistics through `reg` and the rest of
/// [`ConstraintSums`] (the tool sums with `tool`'s forward kinematics).
#[allow(clippy::too_many_arguments)] // the pass's inputs, passed through once
pub(super) fn constraint_pass<R: ConstraintRegressor + Sync>(
    reg: &R,
    rec: &Recording,
    file: u32,
    n: usize,
    reservoir: usize,
    linear: bool,
    seed: u64,
    tool: Option<&SerialChain>,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(ConstraintSums, StreamReport)> {
    let tag = Reservoir::tag(&rec.name);
    let empty = ConstraintSums {
        stats: SampleStatistics::new(reg)?,
        moments: vec![0.0; n * n],
        samples: 0,
        first: None,
        reservoir: Reservoir::new(reservoir, n),
        linear: linear.then(|| LinearMoments::new(n, n)),
        tool: tool.map(|_| ToolSums::default()),
    };
    let (sums, report) = read(
        rec,
        None,
        || empty.clone(),
        |acc: &mut ConstraintSums, b| {
            let samples = samples_of(b)?;
            let st = SampleStatistics::from_samples(reg, &samples)?;
            acc.stats.merge(&st)?;
            // Σ u uᵀ: one matrix product per block, added on and above the diagonal and
            // mirrored.
            let u = MatRef::from_column_major_slice(b.u, n, b.len());
            let mut uu = Mat::zeros(n, n);
            matmul(uu.as_mut(), Accum::Replace, u, u.transpose(), 1.0, Par::Seq);
            capl_linalg::clear_upper_simd_state();
            for i in 0..n {
                for j in i..n {
                    acc.moments[i * n + j] += uu[(i, j)];
                }
            }
            for i in 0..n {
                for j in i + 1..n {
                    acc.moments[j * n + i] = acc.moments[i * n + j];
                }
            }
            acc.samples += b.len();
            if b.first == 0 {
                acc.first = Some(b.q[..n].to_vec());
            }
            acc.reservoir.offer(seed, tag, file, b.first, b.q);
            if let Some(lm) = acc.linear.as_mut() {
                lm.push_block(b.q, b.u)?;
            }
            if let (Some(chain), Some(sums)) = (tool, acc.tool.as_mut()) {
                let mut data = chain.data();
                for q in b.q.chunks_exact(n) {
                    chain.forward_kinematics(q, &mut data)?;
                    let (p, z) = (data.tool_position(), data.z_t());
                    for i in 0..3 {
                        sums.position[i] += p[i];
                        sums.axis[i] += z[i];
                    }
                }
            }
            progress(Progress::Samples(b.len()));
            Ok(())
        },
        |a, b| {
            // Statistics of one regressor on both sides: the merge cannot fail.
            let _ = a.merge(b);
        },
    )?;
    Ok((sums, report))
}

/// The joint-space policy of the streaming path: linear `[q; 1]` features, one global model
/// or locally weighted ones.
pub(super) enum JointPolicy {
    Global(LinearPolicy<LinearFeatures>),
    Local(Box<LinearPolicy<LocallyWeightedFeatures<LinearFeatures>>>),
}

impl JointPolicy {
    fn spec(&self) -> PolicySpec {
        match self {
            Self::Global(p) => PolicySpec::linear(p),
            Self::Local(p) => PolicySpec::locally_weighted(p),
        }
    }
}

/// Each recording's constraint, the policy common to all, and their costs.
#[allow(clippy::too_many_arguments)] // the learn call's pieces, passed through once
fn joint_space<R: ConstraintRegressor + Clone + Sync>(
    reg: R,
    spec: RegressorSpec,
    robot: &RobotInfo,
    chain: &SerialChain,
    recs: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StreamLearned> {
    let n = chain.dof();
    // A constraint that cannot depend on the state and one global model: the policy's fit and
    // costs follow from the first pass's moments.
    let one_pass = cfg.local_models == 0
        && !matches!(reg.form(), capl_constraint::RegressorForm::StateDependent);
    let passes = passes_for(cfg, one_pass);
    progress(Progress::Pass {
        pass: 1,
        passes,
        what: "constraint statistics",
        samples: None,
    });
    let reservoir = if cfg.local_models > 0 {
        opts.reservoir
    } else {
        0
    };
    let mut firsts = Vec::with_capacity(recs.len());
    let mut reports = Vec::with_capacity(recs.len());
    for (i, r) in recs.iter().enumerate() {
        let file = u32::try_from(i).unwrap_or(u32::MAX);
        let (sums, report) = constraint_pass(
            &reg, r, file, n, reservoir, one_pass, cfg.seed, None, progress,
        )?;
        firsts.push((r.name.clone(), sums));
        reports.push((r.path.clone(), report));
    }
    let learned = fit_from_sums(reg, spec, robot, chain, recs, firsts, cfg, progress)?;
    Ok(StreamLearned {
        learned,
        reports,
        passes,
    })
}

/// Passes over the recordings: one when the policy follows from the first pass's moments; two
/// when the costs follow from the policy pass's sums (one global model, `b = 0`); else three.
fn passes_for(cfg: &LearnConfig, one_pass: bool) -> usize {
    if one_pass {
        1
    } else if cfg.local_models == 0 && !cfg.with_task {
        2
    } else {
        3
    }
}

/// Pass 2's sums of one recording for one global model: the normal equations and, for the
/// costs with `b = 0`, `Σ ‖N u‖²` and `Σ ‖u - N u‖²` (`J2`'s constant and `J1`).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PolicySums {
    pub(super) equations: NormalEquations,
    pub(super) nu_sq: f64,
    pub(super) pu_sq: f64,
}

impl PolicySums {
    fn merge(&mut self, other: Self) -> Result<()> {
        self.equations.merge(&other.equations)?;
        self.nu_sq += other.nu_sq;
        self.pu_sq += other.pu_sq;
        Ok(())
    }
}

/// The recordings' normalised similarity (rows: constraint of, columns: data of).
pub(super) type Similarity = Vec<Vec<f64>>;

/// Each recording's constraint from its first-pass sums (the count `s` as
/// [`learn`](super::learn()) chooses it, unexcited recordings refused) and the recordings'
/// similarity (empty when gap-chosen counts differ).
pub(super) fn constraints_of<R: ConstraintRegressor + Clone>(
    reg: &R,
    chain: &SerialChain,
    sums: &[(String, ConstraintSums)],
    cfg: &LearnConfig,
) -> Result<(Vec<ConstraintModel<R>>, Similarity)> {
    let n = chain.dof();
    let (s, max) = match (cfg.constraints, cfg.task) {
        (Some(s), _) => (Some(s), None),
        (None, TaskKind::Constant) => (None, None),
        (None, _) => {
            let first: Vec<Vec<f64>> = sums.iter().filter_map(|(_, s)| s.first.clone()).collect();
            (None, Some(surface_constraints_at(chain, &first)?))
        }
    };
    if let Some(s) = s.or(max) {
        for (name, d) in sums {
            refuse_unexcited_by(name, n, &d.moments, s)?;
        }
    }
    let est = EstimationOptions {
        constraints: s,
        max_constraints: max,
        ..EstimationOptions::default()
    };
    let constraints: Vec<ConstraintModel<R>> = sums
        .iter()
        .map(|(name, d)| {
            ConstraintModel::from_statistics(reg.clone(), &d.stats, est).map_err(|e| {
                PipelineError::Step {
                    step: format!("learning the constraint of '{name}'"),
                    source: Box::new(e.into()),
                }
            })
        })
        .collect::<Result<_>>()?;
    let stats: Vec<SampleStatistics> = sums.iter().map(|(_, d)| d.stats.clone()).collect();
    let common = constraints.first().map_or(0, ConstraintModel::s);
    let sim = match similarity_from_statistics(
        &stats,
        EstimationOptions {
            constraints: Some(est.constraints.unwrap_or(common)),
            ..est
        },
    ) {
        Ok(m) => {
            let k = m.normalised.nrows();
            (0..k)
                .map(|i| (0..k).map(|j| m.normalised[(i, j)]).collect())
                .collect()
        }
        Err(_) if est.constraints.is_none() => Vec::new(),
        Err(e) => return Err(e.into()),
    };
    Ok((constraints, sim))
}

/// What the reduce after the first round settles for a joint-space policy: each recording's
/// constraint, their similarity, the warnings so far and the policy's features (the local
/// models' k-means fields from the merged sample of states). The later rounds' sums of a
/// recording depend on nothing else, so this is what a job of a later round recomputes from
/// the first round's statistics files.
pub(super) struct JointPlan<R> {
    pub(super) constraints: Vec<ConstraintModel<R>>,
    sim: Similarity,
    warnings: Vec<String>,
    base: LinearFeatures,
    local: Option<LocallyWeightedFeatures<LinearFeatures>>,
    /// Rounds (passes over the recordings) in all: 1 when the policy follows from the first
    /// round's moments, 2 when the costs follow from the policy round's sums, else 3.
    pub(super) passes: usize,
}

/// The second round's sums of one recording: its policy normal equations under its own
/// constraint (one set per local model), with, for one global model, `Σ ‖N u‖²` and
/// `Σ ‖u - N u‖²` (the costs' constants when `b = 0`).
#[derive(Debug, Clone, PartialEq)]
pub(super) enum PolicyPart {
    Global(PolicySums),
    Local(Option<Vec<NormalEquations>>),
}

/// The constraints and the policy's features from the first round's sums of each recording
/// (named, in order).
pub(super) fn joint_plan<R: ConstraintRegressor + Clone>(
    reg: &R,
    chain: &SerialChain,
    sums: &[(String, ConstraintSums)],
    cfg: &LearnConfig,
) -> Result<JointPlan<R>> {
    let n = chain.dof();
    let (constraints, sim) = constraints_of(reg, chain, sums, cfg)?;
    let mut warnings = Vec::new();
    warn_variety(&sim, &mut warnings);
    let base = LinearFeatures::new(n, n, true);
    let one_pass = cfg.local_models == 0 && sums.iter().all(|(_, d)| d.linear.is_some());
    let local = if cfg.local_models > 0 {
        let states = Reservoir::states(sums.iter().map(|(_, d)| d.reservoir.clone()).collect());
        let fields = kmeans_on(states.as_ref(), cfg.local_models, cfg.seed)?;
        Some(LocallyWeightedFeatures::new(base, fields)?)
    } else {
        None
    };
    Ok(JointPlan {
        constraints,
        sim,
        warnings,
        base,
        local,
        passes: passes_for(cfg, one_pass),
    })
}

/// The second round over recording `i` of the plan (`rec`, `expected` samples).
pub(super) fn policy_part<R: ConstraintRegressor + Sync>(
    plan: &JointPlan<R>,
    i: usize,
    rec: &Recording,
    expected: usize,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PolicyPart> {
    let c = &plan.constraints[i];
    if let Some(features) = &plan.local {
        let ne = equations_pass(rec, expected, progress, |samples| {
            let proj = ProjectedSamples::from_constraint(c, samples)?;
            Ok(LinearPolicy::local_normal_equations(features, &[proj])?)
        })?;
        return Ok(PolicyPart::Local(ne));
    }
    let base = &plan.base;
    let n = capl_policy::PolicyFeatures::action_dim(base);
    let p_count = capl_policy::PolicyFeatures::num_params(base);
    let empty = || PolicySums {
        equations: NormalEquations::new(p_count),
        nu_sq: 0.0,
        pu_sq: 0.0,
    };
    let (ps, _) = read(
        rec,
        Some(expected),
        empty,
        |acc: &mut PolicySums, b| {
            let proj = ProjectedSamples::from_constraint(c, &samples_of(b)?)?;
            for k in 0..proj.len() {
                let (np, u) = (proj.projector(k), proj.u(k));
                for i in 0..n {
                    let nu: f64 = (0..n).map(|j| np[i * n + j] * u[j]).sum();
                    acc.nu_sq += nu * nu;
                    acc.pu_sq += (u[i] - nu) * (u[i] - nu);
                }
            }
            let ne = LinearPolicy::normal_equations(base, &[proj])?;
            acc.equations.merge(&ne)?;
            progress(Progress::Samples(b.len()));
            Ok(())
        },
        |a, b| {
            // Equal parameter counts on both sides: the merge cannot fail.
            let _ = a.merge(b);
        },
    )?;
    Ok(PolicyPart::Global(ps))
}

/// The policy from every recording's second-round sums (in the plan's order).
pub(super) fn fit_joint_policy<R>(
    plan: &JointPlan<R>,
    parts: &[PolicyPart],
    cfg: &LearnConfig,
) -> Result<JointPolicy> {
    let fit = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let mismatch = || {
        PipelineError::Invalid(
            "policy sums of one global model and of local models do not merge: make every \
             recording's second round with the same --local-models"
                .into(),
        )
    };
    match &plan.local {
        None => {
            let p_count = capl_policy::PolicyFeatures::num_params(&plan.base);
            let mut all = NormalEquations::new(p_count);
            for part in parts {
                let PolicyPart::Global(ps) = part else {
                    return Err(mismatch());
                };
                all.merge(&ps.equations)?;
            }
            Ok(JointPolicy::Global(step(
                "fitting the joint-space policy",
                || Ok(LinearPolicy::fit_normal_equations(plan.base, &all, fit)?),
            )?))
        }
        Some(features) => {
            let mut all: Option<Vec<NormalEquations>> = None;
            for part in parts {
                match part {
                    PolicyPart::Local(Some(ne)) => merge_all(&mut all, ne.clone())?,
                    PolicyPart::Local(None) => {}
                    PolicyPart::Global(_) => return Err(mismatch()),
                }
            }
            let all = all.unwrap_or_default();
            Ok(JointPolicy::Local(Box::new(step(
                "fitting the locally weighted joint-space policy",
                || {
                    Ok(LinearPolicy::fit_local_normal_equations(
                        features.clone(),
                        &all,
                        fit,
                    )?)
                },
            )?)))
        }
    }
}

/// With two rounds (one global model, `b = 0`), each recording's costs from its second-round
/// sums: `J2 = Σ ‖N u‖² + wᵀ G w - 2 wᵀ r`, `J1 = Σ ‖u - N u‖²`, `J = J1 + J2` (Lemma 1).
pub(super) fn costs_of_parts(
    policy: &JointPolicy,
    sums: &[(String, ConstraintSums)],
    parts: &[PolicyPart],
) -> Result<Vec<DemoCosts>> {
    let JointPolicy::Global(pol) = policy else {
        return Err(PipelineError::Invalid(
            "the costs of local models need a round of their own".into(),
        ));
    };
    sums.iter()
        .zip(parts)
        .map(|((name, d), part)| {
            let PolicyPart::Global(ps) = part else {
                return Err(PipelineError::Invalid(format!(
                    "the policy sums of '{name}' are of local models"
                )));
            };
            let t = d.samples.max(1) as f64;
            let j2 = (ps.nu_sq + ps.equations.residual_change(pol.parameters())?).max(0.0);
            Ok(DemoCosts {
                name: name.clone(),
                samples: d.samples,
                j: (ps.pu_sq + j2) / t,
                j1: ps.pu_sq / t,
                j2: j2 / t,
                row_strengths: Vec::new(),
                supported_constraints: None,
            })
        })
        .collect()
}

/// The third round over recording `i` of the plan: its costs under its own constraint.
#[allow(clippy::too_many_arguments)] // the round's inputs, passed through once
pub(super) fn joint_cost_part<R: ConstraintRegressor>(
    plan: &JointPlan<R>,
    policy: &JointPolicy,
    i: usize,
    name: &str,
    rec: &Recording,
    expected: usize,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<DemoCosts> {
    let c = &plan.constraints[i];
    match policy {
        JointPolicy::Global(pol) => {
            cost_pass(rec, name, expected, progress, &|d| Ok(costs(c, pol, d)?))
        }
        JointPolicy::Local(pol) => cost_pass(rec, name, expected, progress, &|d| {
            Ok(costs(c, pol.as_ref(), d)?)
        }),
    }
}

/// The one-round fit: each recording's constant `N` and task action, the normal equations
/// and costs from its first-round moments.
pub(super) fn one_round_model<R: ConstraintRegressor>(
    plan: JointPlan<R>,
    spec: RegressorSpec,
    robot: &RobotInfo,
    sums: &[(String, ConstraintSums)],
    cfg: &LearnConfig,
) -> Result<Learned> {
    let n = capl_policy::PolicyFeatures::action_dim(&plan.base);
    let fit = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let linear: Vec<&LinearMoments> = sums
        .iter()
        .map(|(_, d)| d.linear.as_ref())
        .collect::<Option<_>>()
        .ok_or_else(|| PipelineError::Invalid("a recording lacks its moments".into()))?;
    let mut all = NormalEquations::new(capl_policy::PolicyFeatures::num_params(&plan.base));
    let mut under = Vec::with_capacity(plan.constraints.len());
    for ((c, lm), (_, d)) in plan.constraints.iter().zip(&linear).zip(sums) {
        let mut ws = c.workspace();
        c.evaluate(&mut ws, d.first.as_deref().unwrap_or(&vec![0.0; n]))?;
        let (mut np, mut task) = (vec![0.0; n * n], vec![0.0; n]);
        ws.null_space_projector(&mut np);
        ws.task_action(&mut task);
        all.merge(&lm.normal_equations(&np)?)?;
        under.push((np, task));
    }
    let policy = step("fitting the joint-space policy", || {
        Ok(LinearPolicy::fit_normal_equations(plan.base, &all, fit)?)
    })?;
    let table = sums
        .iter()
        .zip(&linear)
        .zip(&under)
        .map(|(((name, d), lm), (np, task))| {
            let k = lm.costs(&policy, np, task)?;
            Ok(DemoCosts {
                name: name.clone(),
                samples: d.samples,
                j: k.j,
                j1: k.j1,
                j2: k.j2,
                row_strengths: Vec::new(),
                supported_constraints: None,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    model_of(
        robot,
        plan,
        spec,
        JointPolicy::Global(policy),
        table,
        sums,
        cfg,
    )
}

/// From the first round's sums of each recording (named): the constraints, then rounds 2
/// and 3 over `recs` for the policy and the costs.
#[allow(clippy::too_many_arguments)] // the learn call's pieces, passed through once
fn fit_from_sums<R: ConstraintRegressor + Clone + Sync>(
    reg: R,
    spec: RegressorSpec,
    robot: &RobotInfo,
    chain: &SerialChain,
    recs: &[Recording],
    sums: Vec<(String, ConstraintSums)>,
    cfg: &LearnConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Learned> {
    let total: usize = sums.iter().map(|(_, s)| s.samples).sum();
    let plan = joint_plan(&reg, chain, &sums, cfg)?;
    if plan.passes == 1 {
        return one_round_model(plan, spec, robot, &sums, cfg);
    }
    if recs.len() != sums.len() {
        return Err(PipelineError::Invalid(
            "this policy needs a pass over the recordings under the learnt constraints: \
             learn from the recordings"
                .into(),
        ));
    }
    progress(Progress::Pass {
        pass: 2,
        passes: plan.passes,
        what: "policy normal equations",
        samples: Some(total),
    });
    let parts = recs
        .iter()
        .zip(&sums)
        .enumerate()
        .map(|(i, (r, (_, d)))| policy_part(&plan, i, r, d.samples, progress))
        .collect::<Result<Vec<_>>>()?;
    let policy = fit_joint_policy(&plan, &parts, cfg)?;
    let table = if plan.passes == 2 {
        costs_of_parts(&policy, &sums, &parts)?
    } else {
        progress(Progress::Pass {
            pass: 3,
            passes: plan.passes,
            what: "costs",
            samples: Some(total),
        });
        recs.iter()
            .zip(&sums)
            .enumerate()
            .map(|(i, (r, (name, d)))| {
                joint_cost_part(&plan, &policy, i, name, r, d.samples, progress)
            })
            .collect::<Result<Vec<_>>>()?
    };
    model_of(robot, plan, spec, policy, table, &sums, cfg)
}

/// The model file of the streaming path, through [`finish`]'s checks.
pub(super) fn model_of<R: ConstraintRegressor>(
    robot: &RobotInfo,
    plan: JointPlan<R>,
    spec: RegressorSpec,
    policy: JointPolicy,
    table: Vec<DemoCosts>,
    sums: &[(String, ConstraintSums)],
    cfg: &LearnConfig,
) -> Result<Learned> {
    let JointPlan {
        constraints,
        sim,
        warnings,
        ..
    } = plan;
    let mut notes = vec![training_note(cfg)];
    notes.extend(warnings.iter().cloned());
    let model = LearnedPolicy::new(
        robot.clone(),
        constraint_spec(&constraints[0], spec),
        policy.spec(),
        TrainingSummary {
            demonstrations: table,
            notes,
            start_pose: sums.first().and_then(|(_, d)| d.first.clone()),
        },
    );
    let diagnoses: Vec<(String, ConstraintDiagnosis)> = sums
        .iter()
        .zip(&constraints)
        .map(|((name, _), c)| (name.clone(), c.diagnosis().clone()))
        .collect();
    finish(model, diagnoses, sim, warnings, cfg)
}

fn step<T>(what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    super::learn::step(what, f)
}

/// Adds each of `ne` to its counterpart in `acc` (or takes them when `acc` is empty).
pub(super) fn merge_all(
    acc: &mut Option<Vec<NormalEquations>>,
    ne: Vec<NormalEquations>,
) -> Result<()> {
    match acc {
        Some(a) if a.len() != ne.len() => {
            return Err(PipelineError::Invalid(format!(
                "normal equations of {} models do not merge with those of {}",
                ne.len(),
                a.len()
            )));
        }
        Some(a) => {
            for (x, y) in a.iter_mut().zip(&ne) {
                x.merge(y)?;
            }
        }
        None => *acc = Some(ne),
    }
    Ok(())
}

/// One recording's normal equations (one set per model), `of` each block merged in file
/// order; `None` without samples.
pub(super) fn equations_pass(
    rec: &Recording,
    expected: usize,
    progress: &(dyn Fn(Progress) + Sync),
    of: impl Fn(&Samples<'_>) -> Result<Vec<NormalEquations>> + Sync,
) -> Result<Option<Vec<NormalEquations>>> {
    let (ne, _) = read(
        rec,
        Some(expected),
        || None,
        |acc: &mut Option<Vec<NormalEquations>>, b| {
            merge_all(acc, of(&samples_of(b)?)?)?;
            progress(Progress::Samples(b.len()));
            Ok(())
        },
        |a, b| {
            if let Some(b) = b {
                // Equal parameter counts on both sides: the merge cannot fail.
                let _ = merge_all(a, b);
            }
        },
    )?;
    Ok(ne)
}

/// `J`, `J1`, `J2` (means over the samples) on the recording `name`, `costs_of` giving those
/// of a block (a policy under the recording's constraint).
pub(super) fn cost_pass(
    rec: &Recording,
    name: &str,
    expected: usize,
    progress: &(dyn Fn(Progress) + Sync),
    costs_of: &(dyn Fn(&Samples<'_>) -> Result<Costs> + Sync),
) -> Result<DemoCosts> {
    let (sums, _) = read(
        rec,
        Some(expected),
        || [0.0; 3],
        |acc: &mut [f64; 3], b| {
            let k = costs_of(&samples_of(b)?)?;
            let t = b.len() as f64;
            acc[0] += k.j * t;
            acc[1] += k.j1 * t;
            acc[2] += k.j2 * t;
            progress(Progress::Samples(b.len()));
            Ok(())
        },
        |a, b| {
            for i in 0..3 {
                a[i] += b[i];
            }
        },
    )?;
    let t = expected.max(1) as f64;
    Ok(DemoCosts {
        name: name.to_owned(),
        samples: expected,
        j: sums[0] / t,
        j1: sums[1] / t,
        j2: sums[2] / t,
        row_strengths: Vec::new(),
        supported_constraints: None,
    })
}

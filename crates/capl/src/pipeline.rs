//! The steps every experiment and the CLI share: load robots and datasets, learn constraints
//! and policies, save and load model files, execute in closed loop, measure.
//!
//! Each step is a plain function over the workspace's types, so an experiment is a readable
//! sequence of calls (see `xtask/src/paper.rs`):
//!
//! ```text
//! dataset (MCAP) ─ read_dataset ─ DemoMats ─ learn_constraints ─ learn_planar_policy
//!      ─ cost_table ─ model_file / LearnedPolicy::save ─ load ─ execute (capl-sim) ─ RunLog
//! ```

use std::path::Path;

use capl_constraint::{
    ConstraintModel, ConstraintRegressor, EstimationOptions, KMeansOptions, PlanarSurface,
    ReceptiveFields, Samples,
};
use capl_control::{Command, Controller, ControllerConfig, Mode, PrimaryTask};
use capl_dataset::{Dataset, Demonstration, VelocitySource, WrenchSeries};
use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::Vector3;
use capl_linalg::faer::Mat;
use capl_policy::{
    DemoCosts, FitOptions, KappaBasis, LearnedPolicy, LoadedPolicy, PlanarTaskFeatures,
    PlanarTaskPolicy, PlaneFrame, PolicyError, PolicySpec, RegressorSpec, RobotInfo,
    TrainingSummary, constraint_spec,
};
use capl_sim::{FtSensor, KinematicRobot, SensorParams, Sponge, SpongeParams, Surface, World};
use rayon::prelude::*;

use crate::error::{PipelineError, Result};

mod learn;
mod segment;

pub use learn::{
    ACTION_RANK_TOLERANCE, ConstraintSource, DEGENERATE_J2_FRACTION, Evaluation, LearnConfig,
    Learned, TaskKind, evaluate, learn, ncpe_under, surface_constraints,
};
pub use segment::{
    SEGMENT_LABEL, StreamSegmentOptions, StreamSegmentation, annotate_segments, segment_mats,
    segment_stream,
};

/// The robot models shipped in `datasets/robots/` (compiled in, so no path is needed).
pub mod robots {
    use super::{Result, RobotInfo, SerialChain};

    /// `datasets/robots/kuka_iiwa7_r800.urdf`.
    pub const IIWA7_URDF: &str = include_str!("../../../datasets/robots/kuka_iiwa7_r800.urdf");
    /// `datasets/robots/kuka_lwr4plus.urdf`.
    pub const LWR4_URDF: &str = include_str!("../../../datasets/robots/kuka_lwr4plus.urdf");

    /// A shipped robot: its chain from the base to the wiping tool tip, and its description
    /// for model files.
    #[derive(Debug, Clone)]
    pub struct Robot {
        /// Base link to `wiping_tool_tip`.
        pub chain: SerialChain,
        /// Name, URDF file name and hash, links, joints.
        pub info: RobotInfo,
    }

    fn load(urdf: &str, file: &str, base: &str) -> Result<Robot> {
        let chain = SerialChain::from_urdf_str(urdf, base, "wiping_tool_tip")?;
        let info = RobotInfo::from_chain_bytes(&chain, file, urdf.as_bytes());
        Ok(Robot { chain, info })
    }

    /// The KUKA LBR iiwa 7 R800 with the wiping tool (§6.2).
    ///
    /// # Errors
    /// Never for the shipped file; kinematic errors otherwise.
    pub fn iiwa7() -> Result<Robot> {
        load(IIWA7_URDF, "kuka_iiwa7_r800.urdf", "iiwa_link_0")
    }

    /// The KUKA LWR 4+ with the wiping tool and force/torque sensor (§7).
    ///
    /// # Errors
    /// Never for the shipped file; kinematic errors otherwise.
    pub fn lwr4() -> Result<Robot> {
        load(LWR4_URDF, "kuka_lwr4plus.urdf", "lwr_link_0")
    }
}

/// A demonstration's samples as `n x T` matrices (the learners' input).
#[derive(Debug, Clone)]
pub struct DemoMats {
    /// Name of the demonstration.
    pub name: String,
    /// Joint positions, `n x T`.
    pub q: Mat<f64>,
    /// Actions (joint velocities), `n x T`.
    pub u: Mat<f64>,
}

impl DemoMats {
    /// The matrices of `demo`.
    pub fn of(demo: &Demonstration) -> Self {
        let (n, t) = (demo.dof(), demo.len());
        Self {
            name: demo.name().to_owned(),
            q: Mat::from_fn(n, t, |i, k| demo.q()[n * k + i]),
            u: Mat::from_fn(n, t, |i, k| demo.u()[n * k + i]),
        }
    }

    /// The samples view.
    ///
    /// # Errors
    /// Only for inconsistent matrices (never for [`DemoMats::of`]).
    pub fn samples(&self) -> Result<Samples<'_>> {
        Ok(Samples::new(self.q.as_ref(), self.u.as_ref())?)
    }

    /// Samples `[start, end)` (clamped).
    pub fn slice(&self, start: usize, end: usize) -> Self {
        let end = end.min(self.q.ncols());
        let start = start.min(end);
        Self {
            name: self.name.clone(),
            q: self.q.subcols(start, end - start).to_owned(),
            u: self.u.subcols(start, end - start).to_owned(),
        }
    }
}

/// [`DemoMats`] of every demonstration of `dataset`, refusing a dataset whose joints are not
/// the chain's.
///
/// # Errors
/// [`PipelineError::JointMismatch`] naming the demonstration.
pub fn demo_mats(dataset: &Dataset, chain: &SerialChain) -> Result<Vec<DemoMats>> {
    let names: Vec<&str> = chain.joint_names().collect();
    dataset
        .demonstrations
        .iter()
        .map(|d| {
            let dn: Vec<&str> = d.joint_names().iter().map(String::as_str).collect();
            if dn != names {
                return Err(PipelineError::JointMismatch {
                    demonstration: d.name().to_owned(),
                    expected: names.join(","),
                    found: dn.join(","),
                });
            }
            Ok(DemoMats::of(d))
        })
        .collect()
}

/// One planar-surface constraint per demonstration (§4.1, eq 29 regressors, `s` constraints,
/// `b = 0` by the scaled SVD unless `with_task`), in parallel.
///
/// # Errors
/// The estimation's errors, naming the demonstration.
pub fn learn_constraints(
    chain: &SerialChain,
    demos: &[DemoMats],
    s: usize,
    with_task: bool,
) -> Result<Vec<ConstraintModel<PlanarSurface>>> {
    demos
        .par_iter()
        .map(|d| {
            let reg = if with_task {
                PlanarSurface::new(chain.clone())
            } else {
                PlanarSurface::without_task(chain.clone())
            };
            ConstraintModel::fit(reg, &[d.samples()?], EstimationOptions::with_constraints(s))
                .map_err(|e| PipelineError::Step {
                    step: format!("learning the constraint of '{}'", d.name),
                    source: Box::new(e.into()),
                })
        })
        .collect()
}

/// The `κ` regressors of a planar-task policy (§4.2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KappaChoice {
    /// [`Circle`](Self::Circle) when the demonstrated tool path goes round a circle,
    /// [`Cubic`](Self::Cubic) when it does not (strokes, arcs).
    Auto,
    /// Eq 39 for the circle the demonstrated tool path traces
    /// ([`PlanarTaskFeatures::fit_circle`], [`KappaBasis::Circle`]): tangential speed and radial
    /// feedback, a limit cycle that attracts by construction.
    Circle,
    /// Eq 39's cubic monomials ([`KappaBasis::Cubic`]).
    Cubic,
    /// Linear fields ([`KappaBasis::Linear`]), for local models.
    Linear,
}

impl KappaChoice {
    /// `"circle"`, `"cubic"` or `"linear"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Circle => "circle",
            Self::Cubic => "cubic",
            Self::Linear => "linear",
        }
    }
}

/// How to learn a planar-task policy (§4.2).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarPolicyConfig {
    /// η joints (0-based), the redundancy quantities `γ` of §4.2.2.
    pub eta: Vec<usize>,
    /// `κ` regressors.
    pub kappa: KappaChoice,
    /// Receptive fields (0: one global model; otherwise k-means over the training states and
    /// the local fit).
    pub fields: usize,
    /// Plane-coordinate origin (default: the mean tool position of the training data).
    pub origin: Option<[f64; 3]>,
    /// The tool's nominal pressing axis, the plane frame's reference (see [`PlaneFrame`];
    /// default: the mean tool axis `z_T` of the training data, so the frame is well defined
    /// whichever way the URDF's tool `z` points).
    pub tool_axis: Option<[f64; 3]>,
    /// Fit `κ` from the tool motion first and `γ` on what is left
    /// ([`PlanarTaskPolicy::fit_prioritised`], the default), instead of Lemma 3's joint fit
    /// (eq 36), whose joint-space weighting lets redundancy that `γ` cannot represent bias `κ`.
    /// The same without `η` joints.
    pub prioritised: bool,
    /// Ridge of the least-squares fits.
    pub ridge: f64,
    /// k-means seed.
    pub seed: u64,
}

impl Default for PlanarPolicyConfig {
    fn default() -> Self {
        Self {
            eta: vec![0, 6],
            kappa: KappaChoice::Circle,
            fields: 0,
            origin: None,
            tool_axis: None,
            prioritised: true,
            ridge: 1e-9,
            seed: 1,
        }
    }
}

/// Learns one planar-task policy common to all demonstrations, each under its own constraint
/// (Lemma 3, eq 36; with fields, the local fit of the locally weighted models).
///
/// # Errors
/// Fit errors.
pub fn learn_planar_policy<R: ConstraintRegressor>(
    chain: &SerialChain,
    demos: &[DemoMats],
    constraints: &[ConstraintModel<R>],
    cfg: &PlanarPolicyConfig,
) -> Result<PlanarTaskPolicy> {
    let origin = match cfg.origin {
        Some(o) => o,
        None => mean_tool_position(chain, demos)?,
    };
    let axis = match cfg.tool_axis {
        Some(a) => a,
        None => mean_tool_axis(chain, demos)?,
    };
    let samples: Vec<Samples<'_>> = demos.iter().map(DemoMats::samples).collect::<Result<_>>()?;
    let frame = PlaneFrame::new(axis)?;
    let kappa = match cfg.kappa {
        KappaChoice::Cubic => KappaBasis::Cubic,
        KappaChoice::Linear => KappaBasis::Linear,
        KappaChoice::Circle | KappaChoice::Auto => {
            let fitted = PlanarTaskFeatures::new(chain.clone(), frame, KappaBasis::Linear, &[])?
                .with_origin(origin)
                .fit_circle(&samples);
            match fitted {
                Err(PolicyError::InvalidOption { .. }) if cfg.kappa == KappaChoice::Auto => {
                    KappaBasis::Cubic
                }
                other => other?,
            }
        }
    };
    let mut features =
        PlanarTaskFeatures::new(chain.clone(), frame, kappa, &cfg.eta)?.with_origin(origin);
    let refs: Vec<&ConstraintModel<R>> = constraints.iter().collect();
    let opts = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let local = cfg.fields > 0;
    if local {
        features = features.with_fields(kmeans_fields(demos, cfg.fields, cfg.seed)?)?;
    }
    Ok(match (cfg.prioritised, local) {
        (true, _) => PlanarTaskPolicy::fit_prioritised(features, &samples, &refs, opts, local)?,
        (false, false) => PlanarTaskPolicy::fit(features, &samples, &refs, opts)?,
        (false, true) => PlanarTaskPolicy::fit_local(features, &samples, &refs, opts)?,
    })
}

/// `m` receptive fields placed by seeded k-means over every training state.
fn kmeans_fields(demos: &[DemoMats], m: usize, seed: u64) -> Result<ReceptiveFields> {
    Ok(ReceptiveFields::from_kmeans(
        concat_states(demos).as_ref(),
        m,
        KMeansOptions {
            seed,
            ..KMeansOptions::default()
        },
    )?)
}

fn concat_states(demos: &[DemoMats]) -> Mat<f64> {
    let n = demos.first().map_or(0, |d| d.q.nrows());
    let t: usize = demos.iter().map(|d| d.q.ncols()).sum();
    let mut all = Mat::zeros(n, t);
    let mut c = 0;
    for d in demos {
        for k in 0..d.q.ncols() {
            for i in 0..n {
                all[(i, c)] = d.q[(i, k)];
            }
            c += 1;
        }
    }
    all
}

/// Mean tool axis `z_T` over all samples (not normalised; the plane frame normalises it).
///
/// # Errors
/// Kinematic errors; [`PipelineError::Step`] when the axes cancel out (a tool turned through
/// every direction: give the axis).
pub fn mean_tool_axis(chain: &SerialChain, demos: &[DemoMats]) -> Result<[f64; 3]> {
    let mut d = chain.data();
    let mut sum = Vector3::zeros();
    let mut q = vec![0.0; chain.dof()];
    for demo in demos {
        for k in 0..demo.q.ncols() {
            for (i, v) in q.iter_mut().enumerate() {
                *v = demo.q[(i, k)];
            }
            chain.forward_kinematics(&q, &mut d)?;
            sum += d.z_t();
        }
    }
    let count: usize = demos.iter().map(|d| d.q.ncols()).sum();
    let enough = sum.norm() > 0.5 * count as f64;
    if !enough {
        return Err(PipelineError::Step {
            step: "choosing the plane frame from the demonstrated tool axis".into(),
            source: Box::new(PipelineError::Invalid(format!(
                "the tool axis turns through more than a hemisphere over the demonstrations \
                 (mean length {:.2} of 1): give the tool's pressing axis (--tool-axis)",
                sum.norm() / count.max(1) as f64
            ))),
        });
    }
    Ok(sum.into())
}

/// Mean tool position over all samples.
///
/// # Errors
/// Kinematic errors.
pub fn mean_tool_position(chain: &SerialChain, demos: &[DemoMats]) -> Result<[f64; 3]> {
    let mut d = chain.data();
    let (mut sum, mut count) = (Vector3::zeros(), 0usize);
    let mut q = vec![0.0; chain.dof()];
    for demo in demos {
        for k in 0..demo.q.ncols() {
            for (i, v) in q.iter_mut().enumerate() {
                *v = demo.q[(i, k)];
            }
            chain.forward_kinematics(&q, &mut d)?;
            sum += d.tool_position();
            count += 1;
        }
    }
    Ok((sum / count.max(1) as f64).into())
}

/// `J`, `J1`, `J2` (eqs 11, 13, 14) of `policy` on each demonstration under its own learnt
/// constraint (Table 1).
///
/// # Errors
/// Evaluation errors.
pub fn cost_table<R: ConstraintRegressor>(
    demos: &[DemoMats],
    constraints: &[ConstraintModel<R>],
    policy: &PlanarTaskPolicy,
) -> Result<Vec<DemoCosts>> {
    demos
        .par_iter()
        .zip(constraints)
        .map(|(d, c)| learn::demo_costs(d, c, &policy.under(c)?))
        .collect()
}

/// The model file of a planar-task policy learnt on `robot`, with the constraint of the first
/// demonstration as its representative and the per-demonstration costs.
pub fn planar_model_file(
    robot: &RobotInfo,
    constraint: &ConstraintModel<PlanarSurface>,
    policy: &PlanarTaskPolicy,
    table: Vec<DemoCosts>,
    notes: Vec<String>,
) -> LearnedPolicy {
    LearnedPolicy::new(
        robot.clone(),
        constraint_spec(
            constraint,
            RegressorSpec::PlanarSurface {
                task: constraint.regressor().has_task(),
            },
        ),
        PolicySpec::planar_task(policy),
        TrainingSummary {
            demonstrations: table,
            notes,
            ..TrainingSummary::default()
        },
    )
}

/// A curved panel (radius 0.35 m about an axis along world y, 0.6 m wide) whose crown is 1 cm
/// below the tool tip at `q0`, facing the tool: an unknown, curved surface the robot reaches
/// from its start pose by the approach along the tool axis (§7.1, Figs 8 and 11).
///
/// # Errors
/// Kinematic errors for a bad `q0`.
pub fn panel_below(chain: &SerialChain, q0: &[f64]) -> Result<capl_sim::CurvedPanel> {
    let mut d = chain.data();
    chain.tool_features(q0, &mut d)?;
    let top = *d.tool_position() + d.z_t() * 0.01;
    Ok(capl_sim::CurvedPanel::new(
        top.into(),
        (-d.z_t()).into(),
        [0.0, 1.0, 0.0],
        0.35,
        0.6,
    )?)
}

/// Saves `model` to `path` and loads it back: the round trip every experiment goes through.
///
/// # Errors
/// Model-file errors.
pub fn save_and_reload(
    model: &LearnedPolicy,
    path: &Path,
    chain: &SerialChain,
) -> Result<LoadedPolicy> {
    model.save(path)?;
    let loaded = LearnedPolicy::load(path)?;
    loaded.check_robot(chain, Some(&model.robot.urdf_sha256))?;
    Ok(loaded.policy(chain)?)
}

/// A closed-loop run in capl-sim.
#[derive(Debug)]
pub struct ClosedLoop {
    /// The surface.
    pub surface: Box<dyn Surface>,
    /// Start pose.
    pub q0: Vec<f64>,
    /// Duration (s).
    pub seconds: f64,
    /// Control period (s).
    pub dt: f64,
    /// Primary task.
    pub task: PrimaryTask,
    /// Controller parameters.
    pub controller: ControllerConfig,
    /// Sponge parameters.
    pub sponge: SpongeParams,
    /// Sensor parameters.
    pub sensor: SensorParams,
    /// Sensor noise seed.
    pub seed: u64,
    /// Log every this many control steps.
    pub log_every: usize,
    /// Metrics ignore the first this many seconds after contact (the force loop settling).
    pub settle: f64,
}

impl ClosedLoop {
    /// Defaults: 1 kHz, default controller, sponge and sensor, logging at 100 Hz, metrics
    /// from 1 s after the first contact.
    pub fn new(surface: Box<dyn Surface>, q0: &[f64], seconds: f64, task: PrimaryTask) -> Self {
        Self {
            surface,
            q0: q0.to_vec(),
            seconds,
            dt: 1e-3,
            task,
            controller: ControllerConfig::default(),
            sponge: SpongeParams::default(),
            sensor: SensorParams::default(),
            seed: 1,
            log_every: 10,
            settle: 1.0,
        }
    }
}

/// What a closed-loop run measured.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunLog {
    /// Log times (s).
    pub t: Vec<f64>,
    /// Tool positions (world).
    pub tool: Vec<[f64; 3]>,
    /// Joint positions at the log times (`n` per entry).
    pub q: Vec<f64>,
    /// Commands at the log times (`n` per entry).
    pub u: Vec<f64>,
    /// Sensor readings at the log times.
    pub wrench: Vec<[f64; 6]>,
    /// True normal force (N) at the log times.
    pub force: Vec<f64>,
    /// Angle between the tool axis and the surface normal (deg) at the log times.
    pub misalignment_deg: Vec<f64>,
    /// Controller mode at the log times.
    pub mode: Vec<Mode>,
    /// Time of the first contact (s), NaN if never.
    pub approach_s: f64,
    /// RMS of `f - f_c` over the measured window (N).
    pub force_rmse: f64,
    /// RMS misalignment over the measured window (deg).
    pub misalignment_rms_deg: f64,
    /// Fraction of the measured window in contact.
    pub contact_fraction: f64,
    /// Steps with a robot-side clamp (a limit the controller should have kept).
    pub robot_clamps: usize,
}

/// Runs `policy` with `cfg`'s controller on `chain` in capl-sim.
///
/// # Errors
/// Construction errors (bad start pose, bad parameters); a wrong-length command.
pub fn execute(chain: &SerialChain, policy: LoadedPolicy, cfg: ClosedLoop) -> Result<RunLog> {
    let n = chain.dof();
    let robot = KinematicRobot::new(chain.clone(), &cfg.q0)?;
    let mut world = World::new(
        robot,
        cfg.surface,
        Sponge::new(cfg.sponge)?,
        FtSensor::new(cfg.sensor, cfg.seed)?,
    );
    let mut ctl = Controller::new(chain.clone(), policy, cfg.task, cfg.controller)?;
    let steps = (cfg.seconds / cfg.dt).round() as usize;
    let mut log = RunLog {
        approach_s: f64::NAN,
        ..RunLog::default()
    };
    let (mut sq_f, mut sq_a, mut measured, mut touching) = (0.0, 0.0, 0usize, 0usize);
    let mut q = vec![0.0; n];
    let mut u = vec![0.0; n];
    for k in 0..steps {
        q.copy_from_slice(world.robot().q());
        let reading = *world.reading();
        let cmd: &Command = ctl.step(&q, &reading, cfg.dt)?;
        u.copy_from_slice(&cmd.u);
        let mode = cmd.mode;
        world.step(&u, cfg.dt)?;
        if !world.robot().last_clamps().is_empty() {
            log.robot_clamps += 1;
        }
        let time = (k + 1) as f64 * cfg.dt;
        let contact = *world.contact();
        if contact.in_contact && log.approach_s.is_nan() {
            log.approach_s = time;
        }
        let d = world.robot().data();
        let sp = world.surface().closest(d.tool_position());
        let mis = (-sp.normal)
            .dot(&d.z_t())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        let force = -contact.wrench_tool.force.z;
        if !log.approach_s.is_nan() && time > log.approach_s + cfg.settle {
            measured += 1;
            touching += usize::from(contact.in_contact);
            sq_f += (force - cfg.controller.f_c).powi(2);
            sq_a += mis * mis;
        }
        if k % cfg.log_every.max(1) == 0 {
            log.t.push(time);
            log.tool.push((*d.tool_position()).into());
            log.q.extend_from_slice(world.robot().q());
            log.u.extend_from_slice(&u);
            log.wrench.push(world.reading().to_array());
            log.force.push(force);
            log.misalignment_deg.push(mis);
            log.mode.push(mode);
        }
    }
    let m = measured.max(1) as f64;
    log.force_rmse = (sq_f / m).sqrt();
    log.misalignment_rms_deg = (sq_a / m).sqrt();
    log.contact_fraction = if measured == 0 {
        0.0
    } else {
        touching as f64 / m
    };
    Ok(log)
}

impl RunLog {
    /// The wiped loop ([`fit_loop`] in the path's best-fitting plane) of the tool positions
    /// logged in [`Mode::Wipe`] from [`LOOP_SETTLE_S`] after the first contact on (`None`
    /// without contact or loop).
    pub fn wiped_loop(&self) -> Option<LoopFit> {
        // Only what the tool did while wiping (not a retreat or a stop after it).
        let wiping: Vec<[f64; 3]> = self
            .tool
            .iter()
            .zip(&self.t)
            .zip(&self.mode)
            .filter(|((_, t), m)| **t >= self.approach_s + LOOP_SETTLE_S && **m == Mode::Wipe)
            .map(|((p, _), _)| *p)
            .collect();
        fit_loop(&wiping, None)
    }

    /// The logged tool positions from `after` s after the first contact on (empty without
    /// contact).
    pub fn path_after(&self, after: f64) -> Vec<[f64; 3]> {
        self.tool
            .iter()
            .zip(&self.t)
            .filter(|(_, t)| **t >= self.approach_s + after)
            .map(|(p, _)| *p)
            .collect()
    }

    /// The run as a demonstration (joint states, commands and the sensor wrench), to write as
    /// MCAP and open in Foxglove.
    ///
    /// # Errors
    /// Dataset errors (never for a run with at least one log entry).
    pub fn to_demonstration(&self, name: &str, chain: &SerialChain) -> Result<Demonstration> {
        let stamps: Vec<u64> = self.t.iter().map(|t| (t * 1e9).round() as u64).collect();
        let demo = Demonstration::new(
            name,
            chain.joint_names().map(str::to_owned).collect(),
            stamps,
            self.q.clone(),
            self.u.clone(),
            VelocitySource::Commanded,
        )?
        .with_wrench(WrenchSeries {
            frame: "wiping_tool_ft_sensor".into(),
            data: self.wrench.iter().flatten().copied().collect(),
        })?;
        Ok(demo)
    }
}

/// A run's wiped loop is measured from this long after the first contact (s): the approach
/// and the first half circle settle first.
pub const LOOP_SETTLE_S: f64 = 2.0;

/// A wiped loop: the least-squares circle through a tool path in a plane (Kåsa's algebraic
/// fit), the measure of whether a run redraws the demonstrated circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopFit {
    /// Circle centre (world, in the plane through the path's centroid).
    pub centre: [f64; 3],
    /// Unit normal of the plane the circle was fitted in.
    pub normal: [f64; 3],
    /// Mean distance of the path from the centre (m).
    pub radius: f64,
    /// Standard deviation of that distance over the path, relative to `radius` (0: a circle).
    pub roundness: f64,
    /// `(max - min)` of that distance over the path, relative to `radius`.
    pub radius_variation: f64,
}

/// The surface normal a learnt planar-surface constraint stands for at state `x` (joint
/// positions): the direction in which the constraint lets the tool point move least, i.e.
/// the eigenvector of the smallest eigenvalue of `J_p N(x) J_pᵀ` (`J_p` the tool point's
/// Jacobian, the first three rows of `J_T`, eq 29; `N` eq 2). Unit length, sign arbitrary.
/// Invariant to how the constraint's rows are combined, and right on curved surfaces, where
/// following the surface makes the rows mix the tool's position and axis rates. `None` for a
/// constraint of other regressors, or a state it cannot be evaluated at.
pub fn surface_normal(
    model: &ConstraintModel<capl_policy::AnyRegressor>,
    x: &[f64],
) -> Option<[f64; 3]> {
    use capl_policy::AnyRegressor;
    let base = match model.regressor() {
        AnyRegressor::PlanarSurface(_) => model.regressor(),
        AnyRegressor::LocallyWeighted(lw)
            if matches!(lw.base(), AnyRegressor::PlanarSurface(_)) =>
        {
            lw.base()
        }
        _ => return None,
    };
    let n = base.action_dim();
    let mut ws = model.workspace();
    model.evaluate(&mut ws, x).ok()?;
    let mut proj = vec![0.0; n * n];
    ws.null_space_projector(&mut proj);
    let mut phi_a = Mat::<f64>::zeros(base.w_a(), n);
    let mut phi_b = vec![0.0; base.w_b()];
    base.evaluate(&mut base.workspace(), x, phi_a.as_mut(), &mut phi_b)
        .ok()?;
    let mut m = capl_kinematics::nalgebra::Matrix3::zeros();
    for i in 0..3 {
        for k in 0..3 {
            let mut v = 0.0;
            for a in 0..n {
                for b in 0..n {
                    v += phi_a[(i, a)] * proj[a * n + b] * phi_a[(k, b)];
                }
            }
            m[(i, k)] = v;
        }
    }
    let e = m.symmetric_eigen();
    let (k, low) = e
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    if !low.is_finite() || e.eigenvalues.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let v = e.eigenvectors.column(k);
    Some([v[0], v[1], v[2]])
}

/// Fits [`LoopFit`] to `points`, in the plane with normal `normal` through their centroid,
/// or, with `None`, in their best-fitting plane (smallest principal axis). `None` for fewer
/// than 3 points, non-finite points or collinear ones.
pub fn fit_loop(points: &[[f64; 3]], normal: Option<[f64; 3]>) -> Option<LoopFit> {
    use capl_kinematics::nalgebra::Matrix3;
    if points.len() < 3 || points.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let count = points.len() as f64;
    let mean = points
        .iter()
        .fold(Vector3::zeros(), |a, p| a + Vector3::from(*p) / count);
    let n = match normal {
        Some(n) => Vector3::from(n).try_normalize(1e-12)?,
        None => {
            let mut cov = Matrix3::zeros();
            for p in points {
                let d = Vector3::from(*p) - mean;
                cov += d * d.transpose();
            }
            let eig = cov.symmetric_eigen();
            eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned()
        }
    };
    let seed = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (seed - n * n.dot(&seed)).normalize();
    let e2 = n.cross(&e1);
    let plane: Vec<[f64; 2]> = points
        .iter()
        .map(|p| {
            let d = Vector3::from(*p) - mean;
            [e1.dot(&d), e2.dot(&d)]
        })
        .collect();
    // x² + y² + D x + E y + F = 0 in the least-squares sense.
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for &[x, y] in &plane {
        let row = Vector3::new(x, y, 1.0);
        m += row * row.transpose();
        r -= row * (x * x + y * y);
    }
    let s = m.lu().solve(&r)?;
    let (cx, cy) = (-s[0] / 2.0, -s[1] / 2.0);
    let radii: Vec<f64> = plane.iter().map(|p| (p[0] - cx).hypot(p[1] - cy)).collect();
    let radius = radii.iter().sum::<f64>() / count;
    if !(radius.is_finite() && radius > 0.0) {
        return None;
    }
    let var = radii.iter().map(|v| (v - radius).powi(2)).sum::<f64>() / count;
    let (lo, hi) = radii.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    let centre = mean + e1 * cx + e2 * cy;
    Some(LoopFit {
        centre: centre.into(),
        normal: n.into(),
        radius,
        roundness: var.sqrt() / radius,
        radius_variation: (hi - lo) / radius,
    })
}

/// The tool positions of the joint states `q` (`n` per sample, sample-major, as
/// [`Demonstration::q`]).
///
/// # Errors
/// Kinematic errors (a wrong length, NaN).
pub fn tool_path(chain: &SerialChain, q: &[f64]) -> Result<Vec<[f64; 3]>> {
    let n = chain.dof().max(1);
    let mut d = chain.data();
    q.chunks_exact(n)
        .map(|qk| {
            chain.forward_kinematics(qk, &mut d)?;
            Ok((*d.tool_position()).into())
        })
        .collect()
}

/// Integrates `ẋ = N π(x)` under the plane through the origin with unit normal `n` (RK4,
/// step `h`, `steps` steps) from `x0`: the §6.1 particle executing a learnt policy (Fig 4).
///
/// # Errors
/// The policy's evaluation errors.
pub fn particle_rollout<P: capl_policy::Policy>(
    policy: &P,
    n: [f64; 3],
    x0: [f64; 3],
    h: f64,
    steps: usize,
) -> Result<Vec<[f64; 3]>> {
    let mut ws = policy.workspace();
    let mut out = [0.0; 3];
    let mut f = |x: [f64; 3]| -> Result<[f64; 3]> {
        policy.evaluate(&mut ws, &x, &mut out)?;
        let d = out[0] * n[0] + out[1] * n[1] + out[2] * n[2];
        Ok([out[0] - d * n[0], out[1] - d * n[1], out[2] - d * n[2]])
    };
    let add =
        |a: [f64; 3], b: [f64; 3], s: f64| [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]];
    let mut x = x0;
    let mut path = Vec::with_capacity(steps + 1);
    path.push(x);
    for _ in 0..steps {
        let k1 = f(x)?;
        let k2 = f(add(x, k1, h / 2.0))?;
        let k3 = f(add(x, k2, h / 2.0))?;
        let k4 = f(add(x, k3, h))?;
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        path.push(x);
    }
    Ok(path)
}

/// RMS of `‖x‖ - 1` along a path (the §6.1 radius error).
pub fn radius_rmse(path: &[[f64; 3]]) -> f64 {
    let sq: f64 = path
        .iter()
        .skip(1)
        .map(|x| ((x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt() - 1.0).powi(2))
        .sum();
    (sq / (path.len().saturating_sub(1)).max(1) as f64).sqrt()
}

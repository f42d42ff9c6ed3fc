//! Command-line arguments (clap derive).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Constraint-aware learning of policies by demonstration (Armesto et al., IJRR 2018).
#[derive(Debug, Parser)]
#[command(
    name = "capl",
    version,
    about,
    long_about = "Constraint-aware learning of policies by demonstration (Armesto et al., IJRR 2018): \
                  learn the constraint and one null-space policy from demonstrations recorded as \
                  ROS 2 bags (MCAP), and run it on a simulated robot.",
    after_help = "Exit codes: 0 success, 2 bad input (file, topic, joint, option), 1 internal failure, 3 a result that failed its checks (a simulated run that stopped, faulted or never wiped), 4 statistics files that lack a round the task takes (learn --from-stats).\n\
                  Walk-through: docs/tutorial.md"
)]
pub(crate) struct Cli {
    /// Print one JSON document on stdout instead of text (no progress bars).
    #[arg(long, global = true)]
    pub(crate) json: bool,
    #[command(subcommand)]
    pub(crate) command: Command,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Topics, types, message counts, duration, rates and joint names of an MCAP file.
    #[command(after_help = "Examples:\n  \
        capl inspect datasets/recordings/lwr4_wiping_session.mcap\n  \
        capl inspect demos.mcap --json")]
    Inspect(InspectArgs),
    /// A ROS 2 recording (JointState, optional WrenchStamped) to a capl dataset.
    #[command(after_help = "Examples:\n  \
        capl import datasets/recordings/lwr4_wiping_session.mcap --urdf datasets/robots/kuka_lwr4plus.urdf \\\n      \
        --base lwr_link_0 --tip wiping_tool_tip -o session.mcap\n  \
        capl import a.mcap b.mcap --urdf robot.urdf --base base_link --tip tool0 \\\n      \
        --velocity differentiate --smooth 21,3 -o demos.mcap")]
    Import(ImportArgs),
    /// Constraint similarity between windows of a stream and proposed segments (§7.2).
    #[command(after_help = "Examples:\n  \
        capl segment session.mcap -o segmented.mcap --plot similarity.png\n  \
        capl segment session.mcap --window 400 --step 50 --json")]
    Segment(SegmentArgs),
    /// Learn the constraints and one policy common to all demonstrations; write a model file.
    #[command(after_help = "Examples:\n  \
        capl learn datasets/demos/lwr4_wiping_3_tables.mcap -o policy.json\n  \
        capl learn segmented.mcap --segments --task planar-surface --constraints 3 --local-models 9 -o policy.json\n  \
        capl learn demos.mcap --urdf robot.urdf --base base_link --tip tool0 --task generic --local-models 16 -o policy.json\n  \
        capl learn long_session.mcap --stream --task constant -o policy.json\n  \
        capl learn bags/ --urdf robot.urdf --base base_link --tip tool0 --task constant -o policy.json")]
    Learn(LearnArgs),
    /// A round's sums of ROS 2 recordings as a statistics file, for learning from many
    /// recordings one job per file (`capl learn --from-stats` merges them): the constraint
    /// statistics, or, --after the earlier rounds' files, the policy's sums.
    #[command(after_help = "Examples:\n  \
        capl stats bag_017.mcap --urdf robot.urdf --base base_link --tip tool0 --task constant -o bag_017.capl-stats\n  \
        ls bags/*.mcap | xargs -P 2 -I{} capl stats {} --urdf robot.urdf --base base_link --tip tool0 --task constant -o {}.capl-stats\n  \
        capl stats bag_017.mcap --urdf robot.urdf --base base_link --tip tool0 --task generic --after round1/*.capl-stats -o round2/bag_017.capl-stats\n  \
        capl stats --merge round1/*.capl-stats -o round1.capl-stats")]
    Stats(StatsArgs),
    /// Costs (J, J1, J2) and NCPE (NUPE/NPPE against a reference) on held-out demonstrations.
    #[command(after_help = "Examples:\n  \
        capl evaluate policy.json datasets/demos/lwr4_wiping_3_tables.mcap\n  \
        capl evaluate policy.json held_out.mcap --reference previous_policy.json --json")]
    Evaluate(EvaluateArgs),
    /// Run a model file in closed loop in capl-sim with the force-based controller (§5).
    #[command(after_help = "Surfaces:\n  \
        plane:NX,NY,NZ,D    the plane n·x = D, n pointing towards the robot (normalised)\n  \
        sphere:CX,CY,CZ,R   a sphere of radius R about C\n  \
        panel               a curved panel (radius 0.35 m) 1 cm below the tool at the start pose\n\n\
        Examples:\n  \
        capl simulate policy.json --surface panel --duration 10 -o run.mcap --plot run.png\n  \
        capl simulate policy.json --surface plane:0,0,1,0.38 --duration 8 --json")]
    Simulate(SimulateArgs),
    /// Tool pose and geometric Jacobian of a URDF chain at a joint configuration.
    #[command(
        after_help = "The Jacobian is 6 x n, world-aligned, rows [v; ω] at the tool point.\n\n\
        Examples:\n  \
        capl kinematics datasets/robots/kuka_lwr4plus.urdf --base lwr_link_0 --tip wiping_tool_tip --q 0,0.5,0,-1.2,0,0.9,0\n  \
        capl kinematics robot.urdf --base base_link --tip tool0 --q 0,30,0,-60,0,45,0 --degrees --json"
    )]
    Kinematics(KinematicsArgs),
}

/// Which robot: a URDF and two links, or the shipped robot the dataset or model names.
#[derive(Debug, Clone, Args)]
pub(crate) struct RobotArgs {
    /// Robot URDF (default: the shipped robot, datasets/robots/, the data was made with).
    #[arg(long, value_name = "FILE")]
    pub(crate) urdf: Option<PathBuf>,
    /// Chain base link (with --urdf).
    #[arg(long, value_name = "LINK")]
    pub(crate) base: Option<String>,
    /// Chain tip link, the tool point (with --urdf).
    #[arg(long, value_name = "LINK")]
    pub(crate) tip: Option<String>,
}

/// `capl inspect`.
#[derive(Debug, Args)]
pub(crate) struct InspectArgs {
    /// The MCAP file (a ROS 2 recording or a capl dataset).
    pub(crate) file: PathBuf,
}

/// Where the actions come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum VelocityArg {
    /// The JointState velocity field.
    FromMsg,
    /// Differentiate the positions (central differences; --smooth for Savitzky-Golay).
    Differentiate,
}

/// Which clock stamps a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum TimeArg {
    /// header.stamp, falling back to the log time when zero.
    Header,
    /// The MCAP log time.
    Log,
}

/// `capl import`.
#[derive(Debug, Args)]
pub(crate) struct ImportArgs {
    /// ROS 2 recordings (`ros2 bag record -s mcap`), one demonstration each.
    #[arg(required = true)]
    pub(crate) bags: Vec<PathBuf>,
    /// Robot URDF: its chain gives the joint order.
    #[arg(long, value_name = "FILE")]
    pub(crate) urdf: PathBuf,
    /// Chain base link.
    #[arg(long, value_name = "LINK")]
    pub(crate) base: String,
    /// Chain tip link.
    #[arg(long, value_name = "LINK")]
    pub(crate) tip: String,
    /// sensor_msgs/msg/JointState topic.
    #[arg(long, default_value = "/joint_states", value_name = "TOPIC")]
    pub(crate) joint_topic: String,
    /// geometry_msgs/msg/WrenchStamped topic of a force/torque sensor.
    #[arg(long, value_name = "TOPIC")]
    pub(crate) wrench_topic: Option<String>,
    /// Where the actions u come from.
    #[arg(long, value_enum, default_value = "from-msg")]
    pub(crate) velocity: VelocityArg,
    /// Savitzky-Golay smoothing WINDOW,ORDER (odd window) for --velocity differentiate.
    #[arg(long, value_name = "W,ORDER")]
    pub(crate) smooth: Option<String>,
    /// Sample clock.
    #[arg(long, value_enum, default_value = "header")]
    pub(crate) time: TimeArg,
    /// Output capl dataset.
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: PathBuf,
    /// Samples flagged as glitches (repeated stamps, speeds above the URDF's limits, position
    /// jumps far above the local step): dropped (listed in the report), kept, or an error.
    #[arg(long, value_enum, default_value = "drop")]
    pub(crate) outliers: OutliersArg,
    /// Rescue a damaged recording: leave out chunks that fail their checksum or cannot be
    /// decoded (listed in the report; their samples are missing and no velocity is
    /// differentiated across the gap) instead of refusing the file.
    #[arg(long)]
    pub(crate) skip_damaged_chunks: bool,
}

/// `--outliers` of `capl import`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum OutliersArg {
    /// Remove flagged samples (velocities are never differentiated across a removed stretch).
    Drop,
    /// Keep every sample.
    Keep,
    /// Refuse a recording with glitches (exit 2).
    Error,
}

/// `capl segment`.
#[derive(Debug, Args)]
pub(crate) struct SegmentArgs {
    /// A capl dataset (each demonstration is segmented on its own).
    pub(crate) dataset: PathBuf,
    #[command(flatten)]
    pub(crate) robot: RobotArgs,
    /// Window size in samples.
    #[arg(long, default_value_t = 400)]
    pub(crate) window: usize,
    /// Window step in samples.
    #[arg(long, default_value_t = 50)]
    pub(crate) step: usize,
    /// Constraints per window (planar surface: 3).
    #[arg(long, default_value_t = 3)]
    pub(crate) constraints: usize,
    /// Similarity τ below which two windows share a constraint (default: estimated from the
    /// stream, the split between nearby windows under one constraint and across a boundary).
    #[arg(long, value_name = "TAU")]
    pub(crate) threshold: Option<f64>,
    /// Largest own residual of a usable window, normalised by its mean squared action
    /// (default: estimated from the stream, the far-out fence of the windows' own residuals).
    #[arg(long, value_name = "R")]
    pub(crate) max_own_residual: Option<f64>,
    /// Shortest segment in windows (default: two windows' length, window / step + 1).
    #[arg(long, value_name = "N")]
    pub(crate) min_windows: Option<usize>,
    /// Write the dataset with the segments as annotations.
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: Option<PathBuf>,
    /// Write the window similarity matrix as a figure (PNG and SVG).
    #[arg(long, value_name = "FILE")]
    pub(crate) plot: Option<PathBuf>,
}

/// The constraint and policy model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum TaskArg {
    /// Flat surface under the tool (eq 29) and the planar-task policy (§4.2, Lemma 3).
    PlanarSurface,
    /// Constant joint-space constraint (Φ_A = I) and a joint-space policy.
    Constant,
    /// Planar-surface constraints and a joint-space policy (eqs 24-26).
    Generic,
}

/// `capl learn`.
#[derive(Debug, Args)]
pub(crate) struct LearnArgs {
    /// A capl dataset (read into memory), or ROS 2 recordings (files or directories of .mcap
    /// files, one demonstration each), which are learnt from streaming: read chunk by chunk in
    /// passes that keep only sums, in memory independent of their length (recordings need
    /// --urdf, --base and --tip). With --stream, capl datasets and recordings in any mix.
    #[arg(required_unless_present = "from_stats")]
    pub(crate) inputs: Vec<PathBuf>,
    /// Learn from statistics files (`capl stats`) instead: their sums merged (every round
    /// the task takes: the first for the constant task with one global model, two or three
    /// otherwise), on the robot the files were made on (a shipped URDF's from the files;
    /// another's needs --urdf).
    #[arg(long, value_name = "FILE", num_args = 1.., conflicts_with = "inputs")]
    pub(crate) from_stats: Vec<PathBuf>,
    #[command(flatten)]
    pub(crate) robot: RobotArgs,
    #[command(flatten)]
    pub(crate) recording: RecordingArgs,
    /// Constraint and policy model.
    #[arg(long, value_enum, default_value = "planar-surface")]
    pub(crate) task: TaskArg,
    /// Constraints s (default: for surfaces what a flat table fixes of the chain's tool, height
    /// and the tilts it can make, 3 for an arm with a wrist; the eigenvalue gap for constant).
    #[arg(long, value_name = "S")]
    pub(crate) constraints: Option<usize>,
    /// Locally weighted models M (default 0: one global model).
    #[arg(long, value_name = "M")]
    pub(crate) local_models: Option<usize>,
    /// A position-dependent constraint over K receptive fields per demonstration, for a
    /// curved surface whose normal changes along the path (planar-surface task, b = 0;
    /// default 0: one constraint per demonstration, as on a flat table).
    #[arg(long, value_name = "K")]
    pub(crate) constraint_local_models: Option<usize>,
    #[command(flatten)]
    pub(crate) planar: PlanarArgs,
    /// Learn a task b(x) ≠ 0 (generalised eigenvalue problem) instead of b = 0.
    #[arg(long)]
    pub(crate) with_task: bool,
    /// Robust constraint estimation: reweighted closed forms that ignore outlying samples
    /// (`tukey`) or shrink them (`huber`). Default: the paper's closed form (glitches are
    /// dropped at import).
    #[arg(long, value_enum, value_name = "LOSS")]
    pub(crate) robust: Option<RobustArg>,
    /// Learn from the `segment` annotations (`capl segment -o`), one demonstration each.
    #[arg(long)]
    pub(crate) segments: bool,
    /// Learn from capl datasets streaming, as from recordings: one demonstration at a time,
    /// chunk by chunk, in memory independent of their length (the model of the dataset read
    /// whole, to rounding); several datasets, and recordings beside them, of one robot. Not
    /// with --segments, --robust or --constraint-local-models.
    #[arg(long)]
    pub(crate) stream: bool,
    /// k-means seed.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Output model file (JSON).
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: PathBuf,
}

/// The planar-task policy's shape, of `learn` and `stats`.
#[derive(Debug, Args)]
pub(crate) struct PlanarArgs {
    /// The planar-task policy's κ regressors (eq 39): the circle the demonstrated path traces,
    /// its cubic monomials, or linear fields (default for local models); `auto` (default for
    /// one model): the circle when the path goes round one, cubic otherwise.
    #[arg(long, value_enum, value_name = "BASIS")]
    pub(crate) kappa: Option<KappaArg>,
    /// η joints of the planar-task policy, 1-based (default: none; the tool's motion on the
    /// surface is the policy and the remaining redundancy stays at rest).
    #[arg(long, value_name = "J1,J2")]
    pub(crate) eta: Option<String>,
    /// The tool's pressing axis X,Y,Z in the base frame, the plane frame's reference (default:
    /// the mean demonstrated tool axis).
    #[arg(long, value_name = "X,Y,Z")]
    pub(crate) tool_axis: Option<String>,
}

/// How `learn` and `stats` read ROS 2 recordings streaming.
#[derive(Debug, Args)]
pub(crate) struct RecordingArgs {
    /// sensor_msgs/msg/JointState topic of the recordings.
    #[arg(long, default_value = "/joint_states", value_name = "TOPIC")]
    pub(crate) joint_topic: String,
    /// Sample clock of the recordings.
    #[arg(long, value_enum, default_value = "header")]
    pub(crate) time: TimeArg,
    /// Samples of the recordings flagged as glitches: dropped, kept, or an error.
    #[arg(long, value_enum, default_value = "drop")]
    pub(crate) outliers: OutliersArg,
    /// Leave out chunks of the recordings that fail their checksum or cannot be decoded.
    #[arg(long)]
    pub(crate) skip_damaged_chunks: bool,
}

/// `capl stats`.
#[derive(Debug, Args)]
pub(crate) struct StatsArgs {
    /// ROS 2 recordings (files or directories of .mcap files), one demonstration each, and
    /// capl datasets, each demonstration read as `capl learn --stream` reads it.
    #[arg(required_unless_present = "merge")]
    pub(crate) inputs: Vec<PathBuf>,
    /// Merge statistics files of one round into one instead (for the first round each
    /// recording's sample of states for local models cut to what the merged sample keeps), for
    /// later rounds' jobs to read few files.
    #[arg(long, value_name = "FILE", num_args = 1.., conflicts_with_all = ["inputs", "after"])]
    pub(crate) merge: Vec<PathBuf>,
    #[command(flatten)]
    pub(crate) robot: RobotArgs,
    /// The task whose constraint regressors make the statistics.
    #[arg(long, value_enum, default_value = "constant")]
    pub(crate) task: TaskArg,
    /// Regressors with a task b(x) ≠ 0.
    #[arg(long)]
    pub(crate) with_task: bool,
    /// Local models M the policy will have (keeps a sample of states for their k-means).
    #[arg(long, value_name = "M", default_value_t = 0)]
    pub(crate) local_models: usize,
    /// k-means and reservoir seed.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// The earlier rounds' statistics files of every recording (in the order the final
    /// `capl learn --from-stats` gets them): make the next round's sums, under each
    /// recording's constraint learnt from them.
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub(crate) after: Vec<PathBuf>,
    /// Constraints s the final learn uses (as `capl learn --constraints`; with --after).
    #[arg(long, value_name = "S", requires = "after")]
    pub(crate) constraints: Option<usize>,
    #[command(flatten)]
    pub(crate) planar: PlanarArgs,
    #[command(flatten)]
    pub(crate) recording: RecordingArgs,
    /// Output statistics file.
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: PathBuf,
}

/// `capl evaluate`.
#[derive(Debug, Args)]
pub(crate) struct EvaluateArgs {
    /// The model file.
    pub(crate) model: PathBuf,
    /// Held-out demonstrations (a capl dataset).
    pub(crate) dataset: PathBuf,
    #[command(flatten)]
    pub(crate) robot: RobotArgs,
    /// A reference model (the true or a previous policy) for NUPE and NPPE.
    #[arg(long, value_name = "FILE")]
    pub(crate) reference: Option<PathBuf>,
    /// Evaluate on the `segment` annotations, one demonstration each.
    #[arg(long)]
    pub(crate) segments: bool,
    /// The constraint the policy is scored under: the model's own (`trained`), or each
    /// held-out demonstration's, learnt from it with the model's regressors (`refit`).
    /// Default: `trained` for constant constraints, `refit` for surfaces.
    #[arg(long, value_enum, value_name = "SOURCE")]
    pub(crate) constraint: Option<ConstraintArg>,
}

/// `--robust` of `capl learn`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum RobustArg {
    /// Tukey's biweight (outliers get weight 0).
    Tukey,
    /// Huber's weights (outliers shrunk).
    Huber,
}

/// `--kappa` of `capl learn`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum KappaArg {
    /// The circle when the demonstrated path goes round one, cubic otherwise.
    Auto,
    /// Eq 39 for the demonstrated circle: tangential speed and radial feedback.
    Circle,
    /// Eq 39's cubic monomials in the plane coordinates.
    Cubic,
    /// Linear fields in the plane coordinates.
    Linear,
}

/// `--constraint` of `capl evaluate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum ConstraintArg {
    /// The model's own learnt constraint.
    Trained,
    /// Each demonstration's constraint learnt from its own data.
    Refit,
}

/// `capl simulate`.
#[derive(Debug, Args)]
pub(crate) struct SimulateArgs {
    /// The model file.
    pub(crate) model: PathBuf,
    #[command(flatten)]
    pub(crate) robot: RobotArgs,
    /// plane:NX,NY,NZ,D | sphere:CX,CY,CZ,R | panel
    #[arg(long, value_name = "SURFACE")]
    pub(crate) surface: String,
    /// Simulated seconds.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub(crate) duration: f64,
    /// Start pose in chain order: radians for revolute joints, metres for prismatic ones
    /// (default: the model's first training sample).
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true)]
    pub(crate) q0: Option<String>,
    /// Desired contact force f_c (N).
    #[arg(long, value_name = "N")]
    pub(crate) force: Option<f64>,
    /// A controller parameter, NAME=VALUE (repeatable), e.g. k_torque=2 or
    /// phase_margin_deg=60; the names are listed in the report's "controller". Gains not
    /// given are chosen for the simulated robot.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub(crate) settings: Vec<String>,
    /// The simulated arm's servo: position (a PD position interface, the default), velocity
    /// (a velocity interface with lag) or ideal (follows every command at once).
    #[arg(long, value_name = "KIND", value_parser = ["position", "velocity", "ideal"])]
    pub(crate) servo: Option<String>,
    /// A setting of the simulated robot, NAME=VALUE (repeatable): kp, kv (position servo,
    /// per unit inertia), time_constant (velocity servo, s), latency (s), max_acceleration,
    /// max_torque_rate, tool_mass (kg), tool_com (m), sensor_lowpass_hz,
    /// sensor_force_noise, sensor_torque_noise, sensor_bias_fx ... sensor_bias_mz,
    /// contact_stiffness (N/m), contact_damping (N s/m), contact_radius (m).
    #[arg(long = "robot-set", value_name = "NAME=VALUE")]
    pub(crate) robot_settings: Vec<String>,
    /// Sensor-noise seed.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Write the run (joint states, commands, wrench) as MCAP.
    #[arg(short, long, value_name = "FILE")]
    pub(crate) output: Option<PathBuf>,
    /// Write the tool path, force and misalignment as a figure (PNG and SVG).
    #[arg(long, value_name = "FILE")]
    pub(crate) plot: Option<PathBuf>,
    /// Serve the run to Foxglove over its WebSocket protocol (loopback by default): it starts
    /// when a client subscribes and plays at its own pace, with every message the file holds.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = capl_live::DEFAULT_ADDR)]
    pub(crate) live: Option<String>,
    /// With --live: stop waiting for a client after this many seconds (default: wait).
    #[arg(long, value_name = "S", requires = "live")]
    pub(crate) live_wait: Option<f64>,
}

/// `capl kinematics`.
#[derive(Debug, Args)]
pub(crate) struct KinematicsArgs {
    /// Robot URDF.
    pub(crate) urdf: PathBuf,
    /// Chain base link.
    #[arg(long, value_name = "LINK")]
    pub(crate) base: String,
    /// Chain tip link.
    #[arg(long, value_name = "LINK")]
    pub(crate) tip: String,
    /// Joint positions in chain order: radians (or degrees with --degrees) for revolute
    /// joints, metres for prismatic ones.
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true)]
    pub(crate) q: String,
    /// Read the revolute joints of --q in degrees.
    #[arg(long)]
    pub(crate) degrees: bool,
}

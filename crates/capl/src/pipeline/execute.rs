//! Running a policy in closed loop in capl-sim and measuring what the robot did: the step
//! behind `capl simulate` and the experiments' runs.

use capl_control::{Command, Controller, ControllerConfig, Mode, PrimaryTask};
use capl_dataset::{Demonstration, VelocitySource, WrenchSeries};
use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::{Matrix3, Vector3};
use capl_policy::LoadedPolicy;
use capl_sim::{
    FtSensor, KinematicRobot, RobotParams, SensorParams, Servo, Sponge, SpongeParams, Surface,
    World,
};

use crate::error::{PipelineError, Result};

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
    /// The arm's servo, latency and drive limits.
    pub robot: RobotParams,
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

/// The names [`ClosedLoop::configure`] takes for the simulated robot, besides the servo kind:
/// the servo's gains (`kp`, `kv` of a position servo, 1/s² and 1/s per unit inertia;
/// `time_constant` of a velocity servo, s), `latency` (s), the drives' `max_acceleration`
/// (rad/s²) and `max_torque_rate` (rad/s³), the tool (`tool_mass` kg, `tool_com` m from the
/// sensor along the tool axis), the sensor (`sensor_lowpass_hz`, `sensor_force_noise` N,
/// `sensor_torque_noise` N m, `sensor_bias_fx` … `sensor_bias_mz`) and the contact
/// (`contact_stiffness` N/m, `contact_damping` N s/m, `contact_radius` m).
pub const ROBOT_SETTINGS: [&str; 20] = [
    "kp",
    "kv",
    "time_constant",
    "latency",
    "max_acceleration",
    "max_torque_rate",
    "tool_mass",
    "tool_com",
    "sensor_lowpass_hz",
    "sensor_force_noise",
    "sensor_torque_noise",
    "sensor_bias_fx",
    "sensor_bias_fy",
    "sensor_bias_fz",
    "sensor_bias_mx",
    "sensor_bias_my",
    "sensor_bias_mz",
    "contact_stiffness",
    "contact_damping",
    "contact_radius",
];

/// The servo kinds [`ClosedLoop::configure`] takes.
pub const SERVOS: [&str; 3] = ["position", "velocity", "ideal"];

/// The wiping tool of the default simulated robot: its mass (kg) and the distance of its
/// centre of mass from the sensor along the tool axis (m).
pub const DEFAULT_TOOL: (f64, f64) = (0.3, 0.03);

impl ClosedLoop {
    /// Defaults: 1 kHz on the default robot ([`RobotParams::default`]: a position interface
    /// with 4 ms from reading to acting) carrying a 0.3 kg tool ([`DEFAULT_TOOL`]), the
    /// default sponge and sensor, the controller configured for that robot and tool (as
    /// [`configure`](Self::configure) without settings), logging at 100 Hz, metrics from 1 s
    /// after the first contact.
    pub fn new(surface: Box<dyn Surface>, q0: &[f64], seconds: f64, task: PrimaryTask) -> Self {
        let mut cl = Self {
            surface,
            q0: q0.to_vec(),
            seconds,
            dt: 1e-3,
            task,
            controller: ControllerConfig::default(),
            robot: RobotParams::default(),
            sponge: SpongeParams::default(),
            sensor: SensorParams {
                tool_mass: DEFAULT_TOOL.0,
                tool_com: DEFAULT_TOOL.1,
                ..SensorParams::default()
            },
            seed: 1,
            log_every: 10,
            settle: 1.0,
        };
        let mut c = ControllerConfig::default();
        for (name, value) in cl.robot_facts() {
            // Every fact is a parameter of the controller.
            let _ = c.set(name, value);
        }
        c.retune();
        cl.controller = c;
        cl
    }

    /// What a user configures the controller with on this robot: the servo's bandwidth, the
    /// latency from reading to acting (the robot's plus one control period), the contact's
    /// stiffness and radius, the tool's mass and centre of mass.
    pub fn robot_facts(&self) -> [(&'static str, f64); 6] {
        [
            ("servo_bandwidth_hz", self.robot.bandwidth_hz()),
            ("latency", self.robot.latency + self.dt),
            ("contact_stiffness", self.sponge.stiffness),
            ("contact_radius", self.sponge.radius),
            ("tool_mass", self.sensor.tool_mass),
            ("tool_com", self.sensor.tool_com),
        ]
    }

    /// Sets up the simulated robot and the controller from named settings, as the front ends
    /// take them: `servo` (one of [`SERVOS`], with its default gains [`Servo::POSITION`],
    /// [`Servo::VELOCITY`]), then the `robot` settings
    /// ([`ROBOT_SETTINGS`]), then the controller: its robot facts
    /// ([`robot_facts`](Self::robot_facts)) from the robot, gains chosen for them, and the
    /// `controller` settings ([`ControllerConfig::NAMES`]) last, so what a user gives wins.
    ///
    /// # Errors
    /// [`PipelineError::Input`] naming an unknown servo or setting, a setting of another servo
    /// kind, or a value out of range; the controller's refusal of unstable gains.
    pub fn configure<S: AsRef<str>>(
        &mut self,
        servo: Option<&str>,
        robot: &[(S, f64)],
        controller: &[(S, f64)],
    ) -> Result<()> {
        let bad = |msg: String| PipelineError::Invalid(msg);
        match servo {
            None => {}
            Some("position") => self.robot.servo = Servo::POSITION,
            Some("velocity") => self.robot.servo = Servo::VELOCITY,
            Some("ideal") => self.robot = RobotParams::ideal(),
            Some(other) => {
                return Err(bad(format!(
                    "servo '{other}' is not one of {}",
                    SERVOS.join(", ")
                )));
            }
        }
        for (name, value) in robot {
            let (name, v) = (name.as_ref(), *value);
            let b = &mut self.sensor.bias;
            match (name, &mut self.robot.servo) {
                ("kp", Servo::Position { kp, .. }) => *kp = v,
                ("kv", Servo::Position { kv, .. }) => *kv = v,
                ("time_constant", Servo::Velocity { time_constant }) => *time_constant = v,
                ("kp" | "kv" | "time_constant", s) => {
                    return Err(bad(format!(
                        "robot setting {name} does not apply to the {} servo (kp and kv are a \
                         position servo's, time_constant a velocity servo's)",
                        match s {
                            Servo::Ideal => "ideal",
                            Servo::Velocity { .. } => "velocity",
                            Servo::Position { .. } => "position",
                        }
                    )));
                }
                ("latency", _) => self.robot.latency = v,
                ("max_acceleration", _) => self.robot.max_acceleration = v,
                ("max_torque_rate", _) => self.robot.max_torque_rate = v,
                ("tool_mass", _) => self.sensor.tool_mass = v,
                ("tool_com", _) => self.sensor.tool_com = v,
                ("sensor_lowpass_hz", _) => self.sensor.lowpass_hz = v,
                ("sensor_force_noise", _) => self.sensor.force_noise = v,
                ("sensor_torque_noise", _) => self.sensor.torque_noise = v,
                ("sensor_bias_fx", _) => b[0] = v,
                ("sensor_bias_fy", _) => b[1] = v,
                ("sensor_bias_fz", _) => b[2] = v,
                ("sensor_bias_mx", _) => b[3] = v,
                ("sensor_bias_my", _) => b[4] = v,
                ("sensor_bias_mz", _) => b[5] = v,
                ("contact_stiffness", _) => self.sponge.stiffness = v,
                ("contact_damping", _) => self.sponge.damping = v,
                ("contact_radius", _) => self.sponge.radius = v,
                _ => {
                    return Err(bad(format!(
                        "'{name}' is not a robot setting; the robot settings are {}",
                        ROBOT_SETTINGS.join(", ")
                    )));
                }
            }
        }
        self.robot
            .validate()
            .map_err(|e| bad(format!("robot: {e}")))?;
        Sponge::new(self.sponge).map_err(|e| bad(format!("robot: {e}")))?;
        FtSensor::new(self.sensor, 0).map_err(|e| bad(format!("robot: {e}")))?;
        let mut all: Vec<(&str, f64)> = self.robot_facts().to_vec();
        all.extend(controller.iter().map(|(n, v)| (n.as_ref(), *v)));
        self.controller =
            ControllerConfig::from_settings(&all).map_err(|e| bad(format!("controller: {e}")))?;
        Ok(())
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
    /// Largest true normal force from the first contact on (N; 0 without contact).
    pub peak_force: f64,
    /// Largest change of one joint's command from one control period to the next (rad/s or
    /// m/s): what a position interface sees as a jump.
    pub max_command_step: f64,
    /// Mode after the last step.
    pub final_mode: Option<Mode>,
}

/// Runs `policy` with `cfg`'s controller on `chain` in capl-sim.
///
/// # Errors
/// Construction errors (bad start pose, bad parameters); a wrong-length command.
pub fn execute(chain: &SerialChain, policy: LoadedPolicy, cfg: ClosedLoop) -> Result<RunLog> {
    let n = chain.dof();
    let robot = KinematicRobot::with_params(chain.clone(), &cfg.q0, cfg.robot)?;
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
    let mut u_last = vec![0.0; n];
    for k in 0..steps {
        q.copy_from_slice(world.robot().q());
        let reading = *world.reading();
        let cmd: &Command = ctl.step(&q, &reading, cfg.dt)?;
        u.copy_from_slice(&cmd.u);
        let mode = cmd.mode;
        log.final_mode = Some(mode);
        for (a, b) in u.iter().zip(&mut u_last) {
            log.max_command_step = log.max_command_step.max((a - *b).abs());
            *b = *a;
        }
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
        if !log.approach_s.is_nan() {
            log.peak_force = log.peak_force.max(force);
        }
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

/// Two unit vectors completing the unit `n` to a right-handed orthonormal frame
/// `(e1, e2, n)`: in-plane coordinates of a plane with normal `n` (the same for the same `n`).
pub(crate) fn plane_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let seed = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (seed - n * n.dot(&seed)).normalize();
    let e2 = n.cross(&e1);
    (e1, e2)
}

/// Fits [`LoopFit`] to `points`, in the plane with normal `normal` through their centroid,
/// or, with `None`, in their best-fitting plane (smallest principal axis). `None` for fewer
/// than 3 points, non-finite points or collinear ones.
pub fn fit_loop(points: &[[f64; 3]], normal: Option<[f64; 3]>) -> Option<LoopFit> {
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
    let (e1, e2) = plane_basis(&n);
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

//! The force-based controller (eqs 40-44) one step at a time, and capl-sim's world for a
//! closed loop from Python.

use std::sync::{Arc, Mutex};

use capl::control::{
    ControlPolicy, Controller as RsController, ControllerConfig, FaultKind, Mode, PrimaryTask,
    from_model,
};
use capl::kinematics::Wrench;
use capl::pipeline::{self, ClosedLoop};
use capl::policy::PolicyError;
use capl::sim::{
    FtSensor, KinematicRobot, Plane, Sphere, Sponge, Surface as RsSurface, World as RsWorld,
};
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::Arg;
use crate::error::{OrRaise, PyRes, input};
use crate::kinematics::{Chain, matrix};
use crate::policy::Model;

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Approach => "approach",
        Mode::Wipe => "wipe",
        Mode::Retreat => "retreat",
        Mode::Stopped => "stopped",
        Mode::Fault => "fault",
    }
}

fn vector(name: &'static str, obj: &Bound<'_, PyAny>, len: usize) -> PyRes<Vec<f64>> {
    let a = Arg::new(name, obj)?;
    a.expect_ndim(&[1], &format!("shape ({len},)"))?;
    if a.shape()[0] != len {
        return Err(input(format!(
            "{name}: expected {len} entries, got shape {:?}",
            a.shape()
        )));
    }
    Ok(a.c_order().into_owned())
}

/// Name-value pairs from keyword arguments (or a dict).
fn pairs(kwargs: Option<&Bound<'_, PyDict>>) -> PyRes<Vec<(String, f64)>> {
    let Some(kw) = kwargs else {
        return Ok(Vec::new());
    };
    kw.iter()
        .map(|(k, v)| {
            let key: String = k.extract()?;
            let value: f64 = v
                .extract()
                .map_err(|_| input(format!("{key}: expected a number")))?;
            Ok((key, value))
        })
        .collect()
}

/// Controller parameters from keyword arguments (`f_c`, `k_force`, …: the fields of capl's
/// `ControllerConfig`, [`ControllerConfig::NAMES`]); gains not given are chosen for the
/// robot settings given (`servo_bandwidth_hz`, `latency`, …).
fn config(kwargs: Option<&Bound<'_, PyDict>>) -> PyRes<ControllerConfig> {
    ControllerConfig::from_settings(&pairs(kwargs)?).map_err(|e| input(e.to_string()))
}

fn primary_task(
    task: &str,
    normal: Option<[f64; 3]>,
    point: Option<[f64; 3]>,
    k_p: f64,
) -> PyRes<PrimaryTask> {
    match task {
        "force" => Ok(PrimaryTask::Force),
        "geometric" => match (normal, point) {
            (Some(normal), Some(point)) => Ok(PrimaryTask::Geometric { normal, point, k_p }),
            _ => Err(input(
                "task='geometric' needs normal= and point= of the plane",
            )),
        },
        t => Err(input(format!("task: '{t}' is not 'force' or 'geometric'"))),
    }
}

/// A Python callable `π(q) -> (n,)` as a joint-space policy of the controller.
struct PyPolicy {
    f: Py<PyAny>,
    n: usize,
    error: Arc<Mutex<Option<PyErr>>>,
}

impl ControlPolicy for PyPolicy {
    fn state_dim(&self) -> usize {
        self.n
    }
    fn action_dim(&self) -> usize {
        self.n
    }
    fn pi(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), PolicyError> {
        let n = self.n;
        let res = Python::attach(|py| -> PyRes<()> {
            let r = self.f.bind(py).call1((PyArray1::from_slice(py, q),))?;
            let v = vector("policy(q)", &r, n)?;
            out.copy_from_slice(&v);
            Ok(())
        });
        res.map_err(|e| {
            if let Ok(mut g) = self.error.lock() {
                g.get_or_insert(e);
            }
            PolicyError::InvalidOption {
                name: "the Python policy",
                value: f64::NAN,
                hint: "the callable raised or returned a wrong shape",
            }
        })
    }
}

/// The closed-loop controller of §5 running a model's policy, or a Python callable
/// `policy(q) -> (n,)` as a joint-space policy `π(q)`: `step(q, wrench, dt)` gives the joint
/// velocities to send. Keyword arguments set controller parameters (`f_c=6.0`, …).
#[pyclass(module = "capl", name = "Controller")]
pub(crate) struct Controller {
    c: RsController,
    n: usize,
    error: Option<Arc<Mutex<Option<PyErr>>>>,
}

#[pymethods]
impl Controller {
    /// A controller for `chain` running `model`'s policy (or, with `model=None`, the callable
    /// `policy`) under the force task (`task="force"`, eqs 40-41) or a known plane
    /// (`task="geometric"` with `normal`, `point`, gain `k_p`).
    #[new]
    #[pyo3(signature = (model, chain, task="force", normal=None, point=None, k_p=10.0, policy=None, **kwargs))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Option<&Model>,
        chain: &Chain,
        task: &str,
        normal: Option<[f64; 3]>,
        point: Option<[f64; 3]>,
        k_p: f64,
        policy: Option<&Bound<'_, PyAny>>,
        kwargs: Option<&Bound<'_, PyDict>>,
    ) -> PyRes<Self> {
        let cfg = config(kwargs)?;
        let task = primary_task(task, normal, point, k_p)?;
        let n = chain.chain.dof();
        let (run, error): (Box<dyn ControlPolicy>, _) = match (model, policy) {
            (Some(model), None) => {
                model
                    .m
                    .check_robot(&chain.chain, Some(&chain.robot.urdf_sha256))
                    .or_raise()?;
                let p = py.detach(|| model.m.policy(&chain.chain)).or_raise()?;
                (from_model(p), None)
            }
            (None, Some(f)) if f.is_callable() => {
                let error = Arc::new(Mutex::new(None));
                let p = PyPolicy {
                    f: f.clone().unbind(),
                    n,
                    error: Arc::clone(&error),
                };
                (Box::new(p), Some(error))
            }
            (None, Some(_)) => return Err(input("policy: a callable q -> (n,) array")),
            _ => {
                return Err(input(
                    "model, policy: give a model, or model=None and a policy callable",
                ));
            }
        };
        let c = RsController::with_policy(chain.chain.clone(), run, task, cfg).or_raise()?;
        Ok(Self { c, n, error })
    }

    /// One control period: joint positions `q` `(n,)`, the sensor's wrench `(6,)` (force then
    /// torque), the period `dt` (s). Returns a dict: `u` (joint velocities), `mode`, `fault`,
    /// `e_f`, `velocity_scale`, `damping`, `wrench_held`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        wrench: &Bound<'py, PyAny>,
        dt: f64,
    ) -> PyRes<Bound<'py, PyDict>> {
        let q = vector("q", q, self.n)?;
        let w = vector("wrench", wrench, 6)?;
        let w = Wrench::from_array([w[0], w[1], w[2], w[3], w[4], w[5]]);
        let c = &mut self.c;
        let cmd = py.detach(|| c.step(&q, &w, dt).cloned()).or_raise()?;
        // A Python policy's exception is raised (the controller has faulted to a zero command).
        if let Some(e) = self.error.as_ref().and_then(|e| e.lock().ok()?.take()) {
            return Err(e);
        }
        let d = PyDict::new(py);
        d.set_item("u", Array1::from_vec(cmd.u).into_pyarray(py))?;
        d.set_item("mode", mode_name(cmd.mode))?;
        d.set_item(
            "fault",
            cmd.fault.map(|f| match f {
                FaultKind::JointState => "joint state",
                FaultKind::Wrench => "wrench",
                FaultKind::Evaluation => "evaluation",
            }),
        )?;
        d.set_item("e_f", cmd.e_f.to_vec())?;
        d.set_item("velocity_scale", cmd.velocity_scale)?;
        d.set_item("damping", cmd.damping)?;
        d.set_item("wrench_held", cmd.wrench_held)?;
        Ok(d)
    }

    /// The current mode: `"approach"`, `"wipe"`, `"retreat"`, `"stopped"` or `"fault"`.
    #[getter]
    fn mode(&self) -> &'static str {
        mode_name(self.c.mode())
    }

    /// Back to approach, clearing filters and faults.
    fn reset(&mut self) {
        self.c.reset();
    }
}

#[derive(Clone)]
enum SurfaceSpec {
    Plane {
        point: [f64; 3],
        normal: [f64; 3],
    },
    Sphere {
        centre: [f64; 3],
        radius: f64,
        inside: bool,
    },
    PanelBelow {
        chain: Box<Chain>,
        q0: Vec<f64>,
    },
}

/// A simulated surface: `Surface.plane(point, normal)`, `Surface.sphere(centre, radius)`, or
/// `Surface.panel_below(chain, q0)` (the curved panel of §7 under the tool at `q0`).
#[pyclass(module = "capl", name = "Surface", frozen, skip_from_py_object)]
#[derive(Clone)]
pub(crate) struct Surface {
    spec: SurfaceSpec,
}

impl Surface {
    fn build(&self) -> PyRes<Box<dyn RsSurface>> {
        Ok(match &self.spec {
            SurfaceSpec::Plane { point, normal } => {
                Box::new(Plane::new(*point, *normal).or_raise()?)
            }
            SurfaceSpec::Sphere {
                centre,
                radius,
                inside,
            } => {
                let s = Sphere::new(*centre, *radius).or_raise()?;
                Box::new(if *inside { s.from_inside() } else { s })
            }
            SurfaceSpec::PanelBelow { chain, q0 } => {
                Box::new(pipeline::panel_below(&chain.chain, q0).or_raise()?)
            }
        })
    }
}

#[pymethods]
impl Surface {
    /// A plane through `point` with `normal` (either sign).
    #[staticmethod]
    fn plane(point: [f64; 3], normal: [f64; 3]) -> PyRes<Self> {
        let s = Self {
            spec: SurfaceSpec::Plane { point, normal },
        };
        s.build()?;
        Ok(s)
    }

    /// A sphere; `inside=True` for the concave inside.
    #[staticmethod]
    #[pyo3(signature = (centre, radius, inside=false))]
    fn sphere(centre: [f64; 3], radius: f64, inside: bool) -> PyRes<Self> {
        let s = Self {
            spec: SurfaceSpec::Sphere {
                centre,
                radius,
                inside,
            },
        };
        s.build()?;
        Ok(s)
    }

    /// The curved panel of §7 placed under the tool of `chain` at `q0`.
    #[staticmethod]
    fn panel_below(chain: &Chain, q0: &Bound<'_, PyAny>) -> PyRes<Self> {
        let q0 = vector("q0", q0, chain.chain.dof())?;
        let s = Self {
            spec: SurfaceSpec::PanelBelow {
                chain: Box::new(chain.clone()),
                q0,
            },
        };
        s.build()?;
        Ok(s)
    }

    fn __repr__(&self) -> PyRes<String> {
        Ok(format!("Surface({})", self.build()?.describe()))
    }
}

/// capl-sim's world: an arm (by default capl-sim's default robot: a position-interface arm
/// with servo lag, latency and drive limits, carrying a 0.3 kg tool), a surface, the sponge
/// contact and a noisy force/torque sensor.
#[pyclass(module = "capl", name = "World")]
pub(crate) struct World {
    w: RsWorld,
    n: usize,
}

#[pymethods]
impl World {
    /// A world with `chain` at `q0` above `surface`; `seed` seeds the sensor noise. `servo`
    /// ('position', the default; 'velocity'; 'ideal') and `robot` (a dict of the robot
    /// settings, as `simulate`'s) describe the arm.
    #[new]
    #[pyo3(signature = (chain, surface, q0, seed=1, servo=None, robot=None))]
    fn new(
        chain: &Chain,
        surface: &Surface,
        q0: &Bound<'_, PyAny>,
        seed: u64,
        servo: Option<&str>,
        robot: Option<&Bound<'_, PyDict>>,
    ) -> PyRes<Self> {
        let n = chain.chain.dof();
        let q0 = vector("q0", q0, n)?;
        // The robot settings are the closed-loop runs' (one parser for both).
        let mut cl = ClosedLoop::new(surface.build()?, &q0, 1.0, PrimaryTask::Force);
        cl.configure::<String>(servo, &pairs(robot)?, &[])
            .or_raise()?;
        let arm = KinematicRobot::with_params(chain.chain.clone(), &q0, cl.robot).or_raise()?;
        let w = RsWorld::new(
            arm,
            surface.build()?,
            Sponge::new(cl.sponge).or_raise()?,
            FtSensor::new(cl.sensor, seed).or_raise()?,
        );
        Ok(Self { w, n })
    }

    /// Applies joint velocities `u` `(n,)` for `dt` seconds, then updates contact and sensor.
    fn step(&mut self, py: Python<'_>, u: &Bound<'_, PyAny>, dt: f64) -> PyRes<()> {
        let u = vector("u", u, self.n)?;
        let w = &mut self.w;
        py.detach(|| w.step(&u, dt).map(|_| ())).or_raise()
    }

    /// Joint positions `(n,)`.
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.w.robot().q())
    }

    /// Simulated time (s).
    #[getter]
    fn t(&self) -> f64 {
        self.w.robot().time()
    }

    /// The sensor's reading `(6,)`: force then torque, as `Controller.step` takes it.
    #[getter]
    fn reading<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.w.reading().to_array())
    }

    /// Whether the sponge touches the surface.
    #[getter]
    fn in_contact(&self) -> bool {
        self.w.contact().in_contact
    }

    /// The tool point's position (base frame).
    #[getter]
    fn tool_position(&self) -> [f64; 3] {
        let p = self.w.robot().data().tool_position();
        [p[0], p[1], p[2]]
    }
}

/// Runs `model` under the force task in capl-sim on `surface` from `q0` (default: the
/// model's start pose) for `seconds` (`capl simulate`). Returns a dict of arrays logged at
/// 100 Hz (`t`, `tool` `(K, 3)`, `q`, `u` `(K, n)`, `wrench` `(K, 6)`, `force`,
/// `misalignment_deg`, `mode`), the run's measures (`approach_s`, `force_rmse`,
/// `misalignment_rms_deg`, `contact_fraction`, `robot_clamps`, `peak_force`,
/// `max_command_step`, `final_mode`, `margins`, `controller`) and `loop`: the wiped circle
/// (`centre`, `normal`, `radius`, `roundness`, `radius_variation`) or `None`. `servo`
/// ('position', the default; 'velocity'; 'ideal') and `robot` (a dict: `kp`, `kv`,
/// `time_constant`, `latency`, `max_acceleration`, `tool_mass`, …, as `capl simulate
/// --robot-set`) describe the simulated arm; keyword arguments set the controller's
/// parameters (`f_c=10`, `k_torque=2`, …), its gains otherwise chosen for that arm. With
/// `output` the run is written there as `capl simulate -o` writes it (joint states, commands,
/// wrench, and what Foxglove's 3D panel draws), for Foxglove or `serve_live`.
#[pyfunction]
#[pyo3(signature = (model, chain, surface, q0=None, seconds=10.0, seed=1, servo=None, robot=None, output=None, **settings))]
#[allow(clippy::too_many_arguments)] // Python's keyword arguments, one each
pub(crate) fn simulate<'py>(
    py: Python<'py>,
    model: &Model,
    chain: &Chain,
    surface: &Surface,
    q0: Option<&Bound<'py, PyAny>>,
    seconds: f64,
    seed: u64,
    servo: Option<&str>,
    robot: Option<&Bound<'py, PyDict>>,
    output: Option<std::path::PathBuf>,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyRes<Bound<'py, PyDict>> {
    let controller = pairs(settings)?;
    let robot = pairs(robot)?;
    let n = chain.chain.dof();
    let q0 = match (q0, &model.m.training.start_pose) {
        (Some(q), _) => vector("q0", q, n)?,
        (None, Some(q)) => q.clone(),
        (None, None) => return Err(input("q0: the model records no start pose; give q0")),
    };
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(input(format!("seconds: {seconds} must be positive")));
    }
    model
        .m
        .check_robot(&chain.chain, Some(&chain.robot.urdf_sha256))
        .or_raise()?;
    let surf = surface.build()?;
    let mut cl = ClosedLoop::new(surf, &q0, seconds, PrimaryTask::Force);
    cl.seed = seed;
    cl.configure(servo, &robot, &controller).or_raise()?;
    let used = cl.controller;
    let drawn = surface.build()?;
    let log = py
        .detach(|| -> Result<pipeline::RunLog, capl::PipelineError> {
            let policy = model.m.policy(&chain.chain)?;
            let log = pipeline::execute(&chain.chain, policy, cl)?;
            if let Some(path) = &output {
                let robot = pipeline::robots::Robot {
                    chain: chain.chain.clone(),
                    info: chain.robot.clone(),
                    urdf: chain.urdf.clone(),
                };
                let generator = format!("capl-py {}: simulate", env!("CARGO_PKG_VERSION"));
                capl::scene::write_run(
                    path,
                    &robot,
                    &model.m,
                    &log,
                    drawn.as_ref(),
                    &generator,
                    seed,
                )?;
            }
            Ok(log)
        })
        .or_raise()?;
    let k = log.t.len();
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_slice(py, &log.t))?;
    d.set_item(
        "tool",
        matrix(py, log.tool.iter().flatten().copied().collect(), k, 3)?,
    )?;
    d.set_item("q", matrix(py, log.q.clone(), k, n)?)?;
    d.set_item("u", matrix(py, log.u.clone(), k, n)?)?;
    d.set_item(
        "wrench",
        matrix(py, log.wrench.iter().flatten().copied().collect(), k, 6)?,
    )?;
    d.set_item("force", PyArray1::from_slice(py, &log.force))?;
    d.set_item(
        "misalignment_deg",
        PyArray1::from_slice(py, &log.misalignment_deg),
    )?;
    d.set_item(
        "mode",
        log.mode.iter().map(|m| mode_name(*m)).collect::<Vec<_>>(),
    )?;
    d.set_item("approach_s", log.approach_s)?;
    d.set_item("force_rmse", log.force_rmse)?;
    d.set_item("misalignment_rms_deg", log.misalignment_rms_deg)?;
    d.set_item("contact_fraction", log.contact_fraction)?;
    d.set_item("robot_clamps", log.robot_clamps)?;
    d.set_item("peak_force", log.peak_force)?;
    d.set_item("max_command_step", log.max_command_step)?;
    d.set_item("final_mode", log.final_mode.map(mode_name))?;
    let margins = used.margins();
    let m = PyDict::new(py);
    for (name, l) in [("force", margins.force), ("torque", margins.torque)] {
        let e = PyDict::new(py);
        e.set_item("crossover_hz", l.crossover_hz)?;
        e.set_item("phase_margin_deg", l.phase_margin_deg)?;
        e.set_item("delay_margin_s", l.delay_margin_s)?;
        m.set_item(name, e)?;
    }
    d.set_item("margins", m)?;
    let c = PyDict::new(py);
    for name in ControllerConfig::NAMES {
        c.set_item(*name, used.get(name))?;
    }
    d.set_item("controller", c)?;
    match log.wiped_loop() {
        Some(l) => {
            let lp = PyDict::new(py);
            lp.set_item("centre", l.centre)?;
            lp.set_item("normal", l.normal)?;
            lp.set_item("radius", l.radius)?;
            lp.set_item("roundness", l.roundness)?;
            lp.set_item("radius_variation", l.radius_variation)?;
            d.set_item("loop", lp)?;
        }
        None => d.set_item("loop", py.None())?,
    }
    Ok(d)
}

/// Serves the MCAP file `path` (a run written with `simulate(output=...)` or `capl simulate -o`,
/// or any capl dataset) to Foxglove over its WebSocket protocol on `addr`: every channel with
/// its schema, nothing until a client subscribes (up to `wait` seconds; `None` waits), then each
/// message at its log time (`speed` 2 plays twice as fast, 0 all at once). `on_ready(addr)` is
/// called with the address once the server listens (port 0 picks a free one). Returns
/// `{"addr", "channels", "messages", "seconds"}`; the GIL is released while it serves.
#[pyfunction]
#[pyo3(signature = (path, addr=capl_live::DEFAULT_ADDR.to_owned(), wait=None, speed=1.0, on_ready=None))]
pub(crate) fn serve_live<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    addr: String,
    wait: Option<f64>,
    speed: f64,
    on_ready: Option<Py<PyAny>>,
) -> PyRes<Bound<'py, PyDict>> {
    let wait = match wait {
        Some(w) if w.is_finite() && w > 0.0 => Some(std::time::Duration::from_secs_f64(w)),
        Some(w) => {
            return Err(input(format!(
                "wait: {w} must be a positive number of seconds"
            )));
        }
        None => None,
    };
    if !speed.is_finite() {
        return Err(input(format!("speed: {speed} must be finite")));
    }
    let opts = capl_live::LiveOptions {
        addr,
        wait,
        speed,
        ..capl_live::LiveOptions::default()
    };
    let mut callback_error = None;
    let report = py.detach(|| {
        capl_live::serve(&path, &opts, |at| {
            if let Some(f) = &on_ready {
                Python::attach(|py| {
                    if let Err(e) = f.call1(py, (at.to_string(),)) {
                        callback_error = Some(e);
                    }
                });
            }
        })
    });
    if let Some(e) = callback_error {
        return Err(e);
    }
    let report = report.map_err(|e| input(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("addr", report.addr.to_string())?;
    d.set_item("channels", report.channels)?;
    d.set_item("messages", report.messages)?;
    d.set_item("seconds", report.seconds)?;
    Ok(d)
}

//! capl's force-based controller (§5, eqs 40-44) behind a C ABI, for the robot's own 1 kHz
//! loop: a ros2_control plugin, a KUKA FRI or libfranka client calls [`capl_controller_step`]
//! each cycle. The header is `include/capl.h` (generated with cbindgen; a test keeps it equal
//! to this crate).
//!
//! - **Memory.** A controller is created by [`capl_controller_new`] (which allocates) and freed
//!   by [`capl_controller_free`]. [`capl_controller_step`] and [`capl_controller_reset`] write
//!   into caller-owned buffers and allocate nothing, take no lock and never unwind into C:
//!   panics are caught and returned as [`CaplStatus::Panic`].
//! - **Threads.** A controller may be moved between threads but not used from two at once.
//!   Different controllers are independent. [`capl_last_error`] is per thread.
//! - **Errors.** Every call returns a [`CaplStatus`]; [`capl_last_error`] gives the message of
//!   the last failing call on this thread. Invalid *values* at run time (a NaN joint position,
//!   a wrench invalid for too long) put the controller in its fault mode with a zero command,
//!   reported as [`CaplStatus::Fault`].
//!
//! This crate is the only one in capl with `unsafe` code: each function checks its pointers
//! and lengths before it builds a slice from them.
#![allow(unsafe_code)]

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use capl::control::{Controller, ControllerConfig, FaultKind, Mode, PrimaryTask};
use capl::kinematics::nalgebra::Vector3;
use capl::kinematics::{SerialChain, Wrench};
use capl::policy::{LearnedPolicy, RobotInfo};

/// What a call did.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaplStatus {
    /// Done.
    Ok = 0,
    /// A required pointer was null.
    NullPointer = 1,
    /// A buffer's length is not the controller's number of joints (or 6 for a wrench).
    Length = 2,
    /// A value is out of range (a non-positive period, a string that is not UTF-8).
    InvalidValue = 3,
    /// A file could not be read.
    File = 4,
    /// The model file is invalid or its policy cannot run on the chain.
    Model = 5,
    /// The URDF or the chain is invalid, or not the robot the model was learnt on.
    Robot = 6,
    /// A setting's name or value is invalid (the configuration is refused, unstable gains
    /// included).
    Setting = 7,
    /// The controller is in its fault mode (invalid input at run time): a zero command.
    Fault = 8,
    /// A panic inside capl, caught at the boundary (a bug: please report it).
    Panic = 9,
}

/// The controller's mode.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaplMode {
    /// Moving along the tool axis towards the surface until contact.
    Approach = 0,
    /// In contact: the force task and the learnt policy.
    Wipe = 1,
    /// Above the force limit: moving away along the tool axis.
    Retreat = 2,
    /// Stopped after a retreat: the command decays to zero; [`capl_controller_reset`] restarts.
    Stopped = 3,
    /// Invalid input: zero command until [`capl_controller_reset`].
    Fault = 4,
}

/// What one step did, besides the command.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaplStepInfo {
    /// The mode after the step.
    pub mode: CaplMode,
    /// In [`CaplMode::Fault`]: 1 joint state, 2 wrench, 3 evaluation; 0 otherwise.
    pub fault: u32,
    /// Force-task error `[f_c - f_z, -m_x, -m_y]` (eq 40; zero outside wiping).
    pub e_f: [f64; 3],
    /// Factor applied to keep the velocity limits (1 = none).
    pub velocity_scale: f64,
    /// Factor applied to keep the acceleration and jerk limits (1 = none).
    pub rate_scale: f64,
    /// Factor the policy ran at (ramp-in and force slow-down; 0 outside wiping).
    pub policy_scale: f64,
    /// Joints held at a position limit (bit `j` for joint `j`).
    pub position_held: u32,
    /// Whether this step's wrench was invalid and the last good one was used.
    pub wrench_held: bool,
}

/// A controller for one robot running one model's policy (opaque to C).
pub struct CaplController {
    ctl: Controller,
    n: usize,
    /// Position target for position interfaces: the joint positions at the first step after
    /// creation or reset, plus the integrated commands.
    target: Vec<f64>,
    have_target: bool,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
    /// Messages of failures inside `step` are static, so a failing step does not allocate.
    static LAST_STATIC: RefCell<Option<&'static CStr>> = const { RefCell::new(None) };
}

fn fail(status: CaplStatus, message: String) -> CaplStatus {
    let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = text);
    LAST_STATIC.with(|e| *e.borrow_mut() = None);
    status
}

fn fail_static(status: CaplStatus, message: &'static CStr) -> CaplStatus {
    LAST_STATIC.with(|e| *e.borrow_mut() = Some(message));
    status
}

/// Runs `body`, turning a panic into [`CaplStatus::Panic`].
fn guarded(body: impl FnOnce() -> CaplStatus) -> CaplStatus {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or_else(|_| {
        fail_static(
            CaplStatus::Panic,
            c"capl panicked inside the call (caught at the C boundary); please report it",
        )
    })
}

/// # Safety
/// `p` is null or a NUL-terminated string.
unsafe fn text<'a>(p: *const c_char, what: &str) -> Result<Option<&'a str>, CaplStatus> {
    if p.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller passes a NUL-terminated string.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str()
        .map(Some)
        .map_err(|_| fail(CaplStatus::InvalidValue, format!("{what}: not UTF-8 text")))
}

/// The robots capl ships, found by the URDF hash a model file records.
fn shipped(model: &LearnedPolicy) -> Result<(SerialChain, RobotInfo), CaplStatus> {
    for robot in [
        capl::pipeline::robots::lwr4(),
        capl::pipeline::robots::iiwa7(),
    ] {
        let robot = robot.map_err(|e| fail(CaplStatus::Robot, e.to_string()))?;
        if robot.info.urdf_sha256 == model.robot.urdf_sha256 {
            return Ok((robot.chain, robot.info));
        }
    }
    Err(fail(
        CaplStatus::Robot,
        format!(
            "the model was learnt on '{}' ({}, sha256 {}), which capl does not ship: give its URDF",
            model.robot.name, model.robot.urdf_file, model.robot.urdf_sha256
        ),
    ))
}

fn build(
    model_path: &str,
    urdf_path: Option<&str>,
    settings: &[(String, f64)],
) -> Result<CaplController, CaplStatus> {
    let model = LearnedPolicy::load(model_path).map_err(|e| {
        fail(
            if Path::new(model_path).exists() {
                CaplStatus::Model
            } else {
                CaplStatus::File
            },
            format!("model file '{model_path}': {e}"),
        )
    })?;
    let (chain, sha) = match urdf_path {
        Some(path) => {
            let bytes = std::fs::read(path)
                .map_err(|e| fail(CaplStatus::File, format!("URDF '{path}': {e}")))?;
            let urdf = String::from_utf8(bytes)
                .map_err(|_| fail(CaplStatus::Robot, format!("URDF '{path}': not UTF-8 text")))?;
            let chain =
                SerialChain::from_urdf_str(&urdf, &model.robot.base_link, &model.robot.tip_link)
                    .map_err(|e| fail(CaplStatus::Robot, format!("URDF '{path}': {e}")))?;
            let info = RobotInfo::from_chain_bytes(&chain, path, urdf.as_bytes());
            (chain, info.urdf_sha256)
        }
        None => {
            let (chain, info) = shipped(&model)?;
            (chain, info.urdf_sha256)
        }
    };
    model.check_robot(&chain, Some(&sha)).map_err(|e| {
        fail(
            CaplStatus::Robot,
            format!("model file '{model_path}' against the robot: {e}"),
        )
    })?;
    let cfg = ControllerConfig::from_settings(settings)
        .map_err(|e| fail(CaplStatus::Setting, e.to_string()))?;
    let policy = model
        .policy(&chain)
        .map_err(|e| fail(CaplStatus::Model, format!("model file '{model_path}': {e}")))?;
    let n = chain.dof();
    let ctl = Controller::new(chain, policy, PrimaryTask::Force, cfg)
        .map_err(|e| fail(CaplStatus::Setting, e.to_string()))?;
    Ok(CaplController {
        ctl,
        n,
        target: vec![0.0; n],
        have_target: false,
    })
}

/// Creates a controller running the model file `model_path`'s policy under the force task,
/// for the robot of `urdf_path` (or, when null, the shipped robot the model records), with
/// `n_settings` named settings (`names[i] = values[i]`: any of the controller's parameters,
/// e.g. `f_c`, `servo_bandwidth_hz`, `latency`, `contact_stiffness`, `tool_mass`; gains not
/// given are chosen from the robot settings). Writes the controller to `*out`.
///
/// Allocates; call it before the real-time loop. Thread-safe (no shared state).
///
/// # Safety
/// `model_path` and each `names[i]` are NUL-terminated strings; `urdf_path` is one or null;
/// `names` and `values` point to `n_settings` entries (or are null with `n_settings = 0`);
/// `out` points to writable storage for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_new(
    model_path: *const c_char,
    urdf_path: *const c_char,
    names: *const *const c_char,
    values: *const f64,
    n_settings: usize,
    out: *mut *mut CaplController,
) -> CaplStatus {
    guarded(|| {
        if out.is_null() || model_path.is_null() {
            return fail(
                CaplStatus::NullPointer,
                "capl_controller_new: model_path and out must not be null".into(),
            );
        }
        // SAFETY: out is non-null and writable (the caller's contract).
        unsafe { *out = std::ptr::null_mut() };
        if n_settings > 0 && (names.is_null() || values.is_null()) {
            return fail(
                CaplStatus::NullPointer,
                format!("capl_controller_new: {n_settings} settings but names or values is null"),
            );
        }
        // SAFETY: NUL-terminated strings per the contract.
        let (model_path, urdf_path) =
            match unsafe { (text(model_path, "model_path"), text(urdf_path, "urdf_path")) } {
                (Ok(Some(m)), Ok(u)) => (m, u),
                (Err(s), _) | (_, Err(s)) => return s,
                (Ok(None), _) => unreachable!("checked non-null"),
            };
        let mut settings = Vec::with_capacity(n_settings);
        for i in 0..n_settings {
            // SAFETY: names and values hold n_settings entries.
            let (name, value) = unsafe { (*names.add(i), *values.add(i)) };
            // SAFETY: each name is NUL-terminated.
            match unsafe { text(name, "setting name") } {
                Ok(Some(name)) => settings.push((name.to_owned(), value)),
                Ok(None) => {
                    return fail(
                        CaplStatus::NullPointer,
                        format!("capl_controller_new: setting name {i} is null"),
                    );
                }
                Err(s) => return s,
            }
        }
        match build(model_path, urdf_path, &settings) {
            Ok(c) => {
                // SAFETY: out is non-null and writable.
                unsafe { *out = Box::into_raw(Box::new(c)) };
                CaplStatus::Ok
            }
            Err(s) => s,
        }
    })
}

/// Frees a controller (null is ignored).
///
/// # Safety
/// `controller` is null or was returned by [`capl_controller_new`] and not freed since.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_free(controller: *mut CaplController) {
    if !controller.is_null() {
        // SAFETY: created by Box::into_raw in capl_controller_new, freed once.
        let _ = catch_unwind(AssertUnwindSafe(|| {
            drop(unsafe { Box::from_raw(controller) })
        }));
    }
}

/// The controller's number of joints (the length of `q`, `u` and the position target); 0 for
/// null.
///
/// # Safety
/// `controller` is null or a live controller.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_dof(controller: *const CaplController) -> usize {
    // SAFETY: null or live per the contract.
    unsafe { controller.as_ref() }.map_or(0, |c| c.n)
}

/// One control period: the joint positions `q` (`n_q` = the controller's joints), the
/// force/torque reading `wrench` (6 values: force then torque, in the sensor frame with the
/// tool's axes, moments about the sensor origin, the wrench the environment exerts on the
/// tool) and the period `dt` (s). Writes the joint-velocity command to `u` (`n_u` entries),
/// and, when `q_target` is not null, the position command for a position interface (the
/// joint positions at the first step, plus the integrated commands; `n_u` entries); and,
/// when `info` is not null, the mode and what the limits did.
///
/// No allocation, no lock, no unwinding; real-time safe. [`CaplStatus::Fault`] when the
/// controller is in its fault mode (the command is zero; the message says why).
///
/// # Safety
/// `controller` is a live controller; `q` points to `n_q` values, `wrench` to 6, `u` to `n_u`
/// writable values, `q_target` to `n_u` writable values or null, `info` to a writable
/// [`CaplStepInfo`] or null.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_step(
    controller: *mut CaplController,
    q: *const f64,
    n_q: usize,
    wrench: *const f64,
    dt: f64,
    u: *mut f64,
    n_u: usize,
    q_target: *mut f64,
    info: *mut CaplStepInfo,
) -> CaplStatus {
    guarded(|| {
        if controller.is_null() || q.is_null() || wrench.is_null() || u.is_null() {
            return fail_static(
                CaplStatus::NullPointer,
                c"capl_controller_step: controller, q, wrench and u must not be null",
            );
        }
        // SAFETY: a live controller, used from one thread at a time.
        let c = unsafe { &mut *controller };
        if n_q != c.n || n_u != c.n {
            return fail_static(
                CaplStatus::Length,
                c"capl_controller_step: n_q and n_u must be the controller's number of joints (capl_controller_dof)",
            );
        }
        // SAFETY: q holds n_q values, wrench 6, u n_u (checked lengths, non-null pointers).
        let (q, w, u) = unsafe {
            (
                std::slice::from_raw_parts(q, n_q),
                std::slice::from_raw_parts(wrench, 6),
                std::slice::from_raw_parts_mut(u, n_u),
            )
        };
        let reading = Wrench::new(
            Vector3::new(w[0], w[1], w[2]),
            Vector3::new(w[3], w[4], w[5]),
        );
        let cmd = match c.ctl.step(q, &reading, dt) {
            Ok(cmd) => cmd,
            Err(_) => {
                return fail_static(
                    CaplStatus::InvalidValue,
                    c"capl_controller_step: the period dt must be finite and positive",
                );
            }
        };
        u.copy_from_slice(&cmd.u);
        if !c.have_target && q.iter().all(|v| v.is_finite()) {
            c.target.copy_from_slice(q);
            c.have_target = true;
        }
        for (t, v) in c.target.iter_mut().zip(&cmd.u) {
            *t += v * dt;
        }
        if !q_target.is_null() {
            // SAFETY: q_target holds n_u writable values.
            unsafe { std::slice::from_raw_parts_mut(q_target, n_u) }.copy_from_slice(&c.target);
        }
        let mode = match cmd.mode {
            Mode::Approach => CaplMode::Approach,
            Mode::Wipe => CaplMode::Wipe,
            Mode::Retreat => CaplMode::Retreat,
            Mode::Stopped => CaplMode::Stopped,
            Mode::Fault => CaplMode::Fault,
        };
        let fault = match cmd.fault {
            None => 0,
            Some(FaultKind::JointState) => 1,
            Some(FaultKind::Wrench) => 2,
            Some(FaultKind::Evaluation) => 3,
        };
        if !info.is_null() {
            // SAFETY: info is writable.
            unsafe {
                *info = CaplStepInfo {
                    mode,
                    fault,
                    e_f: cmd.e_f,
                    velocity_scale: cmd.velocity_scale,
                    rate_scale: cmd.rate_scale,
                    policy_scale: cmd.policy_scale,
                    position_held: cmd.position_held,
                    wrench_held: cmd.wrench_held,
                }
            };
        }
        match fault {
            0 => CaplStatus::Ok,
            1 => fail_static(
                CaplStatus::Fault,
                c"fault: a joint position was NaN or infinite; zero command until capl_controller_reset",
            ),
            2 => fail_static(
                CaplStatus::Fault,
                c"fault: the wrench was invalid (NaN or infinite) for longer than max_wrench_hold; zero command until capl_controller_reset",
            ),
            _ => fail_static(
                CaplStatus::Fault,
                c"fault: the policy or the task could not be evaluated at this state; zero command until capl_controller_reset",
            ),
        }
    })
}

/// Back to the approach with cleared filters and rate limits (after a fault or a stop, once
/// the cause is dealt with and the arm is at rest); the position target restarts from the
/// next step's joint positions. No allocation.
///
/// # Safety
/// `controller` is null or a live controller.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_reset(controller: *mut CaplController) -> CaplStatus {
    guarded(|| {
        // SAFETY: null or live per the contract.
        match unsafe { controller.as_mut() } {
            Some(c) => {
                c.ctl.reset();
                c.have_target = false;
                CaplStatus::Ok
            }
            None => fail_static(
                CaplStatus::NullPointer,
                c"capl_controller_reset: controller must not be null",
            ),
        }
    })
}

/// The controller's mode ([`CaplMode::Fault`] for null).
///
/// # Safety
/// `controller` is null or a live controller.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_mode(controller: *const CaplController) -> CaplMode {
    // SAFETY: null or live per the contract.
    match unsafe { controller.as_ref() }.map(|c| c.ctl.mode()) {
        Some(Mode::Approach) => CaplMode::Approach,
        Some(Mode::Wipe) => CaplMode::Wipe,
        Some(Mode::Retreat) => CaplMode::Retreat,
        Some(Mode::Stopped) => CaplMode::Stopped,
        Some(Mode::Fault) | None => CaplMode::Fault,
    }
}

/// Writes the value of the controller's setting `name` (as given or as chosen, e.g. the
/// gains `k_force`, `k_torque`) to `*value`.
///
/// # Safety
/// `controller` is a live controller, `name` a NUL-terminated string, `value` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn capl_controller_setting(
    controller: *const CaplController,
    name: *const c_char,
    value: *mut f64,
) -> CaplStatus {
    guarded(|| {
        if controller.is_null() || name.is_null() || value.is_null() {
            return fail_static(
                CaplStatus::NullPointer,
                c"capl_controller_setting: controller, name and value must not be null",
            );
        }
        // SAFETY: live controller, NUL-terminated name per the contract.
        let (c, name) = unsafe { (&*controller, text(name, "setting name")) };
        let name = match name {
            Ok(Some(n)) => n,
            Ok(None) => unreachable!("checked non-null"),
            Err(s) => return s,
        };
        match c.ctl.config().get(name) {
            Some(v) => {
                // SAFETY: value is writable.
                unsafe { *value = v };
                CaplStatus::Ok
            }
            None => fail(
                CaplStatus::Setting,
                format!(
                    "'{name}' is not a controller parameter; the parameters are {}",
                    ControllerConfig::NAMES.join(", ")
                ),
            ),
        }
    })
}

/// The message of the last failing call on this thread (empty if none). Valid until the next
/// failing call on this thread; do not free it.
#[unsafe(no_mangle)]
pub extern "C" fn capl_last_error() -> *const c_char {
    if let Some(s) = LAST_STATIC.with(|e| *e.borrow()) {
        return s.as_ptr();
    }
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// capl's version, e.g. `"0.1.0"` (static).
#[unsafe(no_mangle)]
pub extern "C" fn capl_version() -> *const c_char {
    const VERSION: &CStr =
        match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
            Ok(v) => v,
            Err(_) => c"unknown",
        };
    VERSION.as_ptr()
}

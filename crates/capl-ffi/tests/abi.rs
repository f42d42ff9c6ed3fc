//! The C ABI from Rust: commands equal the Rust controller's bit for bit in a closed loop in
//! capl-sim, `step` allocates nothing, and hostile calls return statuses with messages.
#![allow(unsafe_code)] // it calls the C ABI, as a C caller does

use std::ffi::{CStr, CString, c_char};
use std::ptr;

use capl::control::{Controller, ControllerConfig, PrimaryTask};
use capl::pipeline::{self, ClosedLoop};
use capl::policy::LearnedPolicy;
use capl::sim::{FtSensor, KinematicRobot, Sponge, World};
use capl_ffi::*;
use capl_test_support::counting::{self, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn root() -> std::path::PathBuf {
    capl_test_support::workspace_root()
}

/// A model learnt from the shipped LWR 4+ tables, written once.
fn model() -> String {
    let path = capl_test_support::scratch_dir("capl-ffi-abi").join("model.json");
    if !path.exists() {
        let ds =
            capl::dataset::read_dataset(root().join("datasets/demos/lwr4_wiping_3_tables.mcap"))
                .unwrap();
        let robot = pipeline::robots::lwr4().unwrap();
        let demos = pipeline::demo_mats(&ds, &robot.chain).unwrap();
        let learnt =
            pipeline::learn(&robot.info, &robot.chain, &demos, &Default::default()).unwrap();
        learnt.model.save(&path).unwrap();
    }
    path.display().to_string()
}

fn last_error() -> String {
    // SAFETY: capl_last_error returns a NUL-terminated string.
    unsafe { CStr::from_ptr(capl_last_error()) }
        .to_string_lossy()
        .into_owned()
}

fn new(
    model: &str,
    urdf: Option<&str>,
    settings: &[(&str, f64)],
) -> (CaplStatus, *mut CaplController) {
    let model = CString::new(model).unwrap();
    let urdf = urdf.map(|u| CString::new(u).unwrap());
    let names: Vec<CString> = settings
        .iter()
        .map(|(n, _)| CString::new(*n).unwrap())
        .collect();
    let name_ptrs: Vec<*const c_char> = names.iter().map(|n| n.as_ptr()).collect();
    let values: Vec<f64> = settings.iter().map(|(_, v)| *v).collect();
    let mut out = ptr::null_mut();
    // SAFETY: valid strings and arrays of settings.len() entries.
    let s = unsafe {
        capl_controller_new(
            model.as_ptr(),
            urdf.as_ref().map_or(ptr::null(), |u| u.as_ptr()),
            name_ptrs.as_ptr(),
            values.as_ptr(),
            settings.len(),
            &mut out,
        )
    };
    (s, out)
}

#[test]
fn commands_through_the_abi_equal_the_rust_controllers_and_do_not_allocate() {
    counting::assert_counting();
    let model_path = model();
    let settings = [("f_c", 8.0), ("tool_mass", 0.3), ("tool_com", 0.03)];
    let (status, ctl) = new(&model_path, None, &settings);
    assert_eq!(status, CaplStatus::Ok, "{}", last_error());
    let model = LearnedPolicy::load(&model_path).unwrap();
    let robot = pipeline::robots::lwr4().unwrap();
    let chain = robot.chain;
    let q0 = model.training.start_pose.clone().unwrap();
    let cl = ClosedLoop::new(
        Box::new(pipeline::panel_below(&chain, &q0).unwrap()),
        &q0,
        1.0,
        PrimaryTask::Force,
    );
    let arm = KinematicRobot::with_params(chain.clone(), &q0, cl.robot).unwrap();
    let mut world = World::new(
        arm,
        cl.surface,
        Sponge::new(cl.sponge).unwrap(),
        FtSensor::new(cl.sensor, 3).unwrap(),
    );
    let cfg = ControllerConfig::from_settings(&settings).unwrap();
    let mut rust = Controller::new(
        chain.clone(),
        model.policy(&chain).unwrap(),
        PrimaryTask::Force,
        cfg,
    )
    .unwrap();
    // SAFETY: a live controller.
    let n = unsafe { capl_controller_dof(ctl) };
    assert_eq!(n, 7);
    let (mut q, mut u, mut target) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut info = CaplStepInfo {
        mode: CaplMode::Fault,
        fault: 0,
        e_f: [0.0; 3],
        velocity_scale: 0.0,
        rate_scale: 0.0,
        policy_scale: 0.0,
        position_held: 0,
        wrench_held: false,
    };
    let mut allocations = 0;
    let mut wiping = 0;
    for k in 0..4000 {
        q.copy_from_slice(world.robot().q());
        let w = world.reading().to_array();
        let before = counting::here();
        // SAFETY: buffers of the controller's length, a 6-entry wrench.
        let s = unsafe {
            capl_controller_step(
                ctl,
                q.as_ptr(),
                n,
                w.as_ptr(),
                1e-3,
                u.as_mut_ptr(),
                n,
                target.as_mut_ptr(),
                &mut info,
            )
        };
        if k > 0 {
            allocations += counting::here() - before;
        }
        assert_eq!(s, CaplStatus::Ok, "step {k}: {}", last_error());
        let reference = rust.step(&q, world.reading(), 1e-3).unwrap();
        assert_eq!(u, reference.u, "step {k}");
        wiping += usize::from(info.mode == CaplMode::Wipe);
        world.step(&u, 1e-3).unwrap();
    }
    assert_eq!(allocations, 0, "capl_controller_step allocated");
    assert!(wiping > 2000, "{wiping}");
    // SAFETY: created above, freed once.
    unsafe { capl_controller_free(ctl) };
}

#[test]
fn hostile_calls_return_statuses_with_messages() {
    let model_path = model();
    let (s, ctl) = new(&model_path, None, &[]);
    assert_eq!(s, CaplStatus::Ok);
    let q = [0.0; 7];
    let w = [0.0; 6];
    let mut u = [1.0; 7];
    // SAFETY: every pointer is valid or null as the case tests; lengths are the arrays'.
    unsafe {
        assert_eq!(
            capl_controller_step(
                ptr::null_mut(),
                q.as_ptr(),
                7,
                w.as_ptr(),
                1e-3,
                u.as_mut_ptr(),
                7,
                ptr::null_mut(),
                ptr::null_mut()
            ),
            CaplStatus::NullPointer
        );
        assert!(last_error().contains("null"));
        assert_eq!(
            capl_controller_step(
                ctl,
                q.as_ptr(),
                6,
                w.as_ptr(),
                1e-3,
                u.as_mut_ptr(),
                7,
                ptr::null_mut(),
                ptr::null_mut()
            ),
            CaplStatus::Length
        );
        assert_eq!(
            capl_controller_step(
                ctl,
                q.as_ptr(),
                7,
                w.as_ptr(),
                f64::NAN,
                u.as_mut_ptr(),
                7,
                ptr::null_mut(),
                ptr::null_mut()
            ),
            CaplStatus::InvalidValue
        );
        let nan_w = [f64::NAN; 6];
        // A short run of invalid wrenches is bridged, a long one faults.
        let mut last = CaplStatus::Ok;
        for _ in 0..100 {
            last = capl_controller_step(
                ctl,
                q.as_ptr(),
                7,
                nan_w.as_ptr(),
                1e-3,
                u.as_mut_ptr(),
                7,
                ptr::null_mut(),
                ptr::null_mut(),
            );
        }
        assert_eq!(last, CaplStatus::Fault);
        assert!(last_error().contains("wrench"), "{}", last_error());
        assert!(u.iter().all(|v| *v == 0.0));
        assert_eq!(capl_controller_mode(ctl), CaplMode::Fault);
        assert_eq!(capl_controller_reset(ctl), CaplStatus::Ok);
        assert_eq!(capl_controller_mode(ctl), CaplMode::Approach);
        assert_eq!(
            capl_controller_reset(ptr::null_mut()),
            CaplStatus::NullPointer
        );
        assert_eq!(capl_controller_dof(ptr::null()), 0);
        assert_eq!(capl_controller_mode(ptr::null()), CaplMode::Fault);
        capl_controller_free(ctl);
        capl_controller_free(ptr::null_mut());
    }
    // Creation: every refusal has a status and a message naming the cause.
    for (model, urdf, settings, want, says) in [
        (
            "/nonexistent.json",
            None,
            &[][..],
            CaplStatus::File,
            "nonexistent",
        ),
        (
            model_path.as_str(),
            Some("datasets/robots/kuka_iiwa7_r800.urdf"),
            &[][..],
            CaplStatus::Robot,
            "URDF",
        ),
        (
            model_path.as_str(),
            None,
            &[("k_tourque", 1.0)][..],
            CaplStatus::Setting,
            "k_torque",
        ),
        (
            model_path.as_str(),
            None,
            &[("latency", 0.05), ("k_torque", 500.0)][..],
            CaplStatus::Setting,
            "phase margin",
        ),
    ] {
        let urdf = urdf.map(|u| root().join(u).display().to_string());
        let (s, out) = new(model, urdf.as_deref(), settings);
        assert_eq!(s, want, "{}", last_error());
        assert!(out.is_null());
        assert!(last_error().contains(says), "{}", last_error());
    }
    let mut out = ptr::null_mut();
    // SAFETY: a null model path is what is tested.
    let s = unsafe {
        capl_controller_new(
            ptr::null(),
            ptr::null(),
            ptr::null(),
            ptr::null(),
            0,
            &mut out,
        )
    };
    assert_eq!(s, CaplStatus::NullPointer);
    // SAFETY: static string.
    assert!(
        !unsafe { CStr::from_ptr(capl_version()) }
            .to_bytes()
            .is_empty()
    );
}

//! Safety behaviour, tested: velocity scaling that keeps the direction, position limits,
//! retreat above the force limit, re-approach after lost contact, faults on NaN input,
//! bounded output at singular configurations, and fault injection in closed loop.

use capl_control::{Controller, ControllerConfig, FaultKind, Mode, PrimaryTask};
use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{SerialChain, Wrench};
use capl_policy::{
    KappaBasis, LinearFeatures, LinearPolicy, LoadedPolicy, PlanarTaskFeatures, PlanarTaskPolicy,
    PlaneFrame,
};
use capl_sim::{
    FtSensor, KinematicRobot, LWR_Q0, Plane, SensorParams, Sponge, SpongeParams, World,
};

fn lwr() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap()
}

/// π(q) = 0.3 (q_ref - q) on every joint: a posture pull, a valid null-space policy.
fn posture_policy(scale: f64) -> LoadedPolicy {
    let f = LinearFeatures::new(7, 7, true);
    let mut w = vec![0.0; 7 * 8];
    for i in 0..7 {
        w[i * 8 + i] = -0.3 * scale;
        w[i * 8 + 7] = 0.3 * scale * LWR_Q0[i];
    }
    LoadedPolicy::Linear(LinearPolicy::from_parameters(f, w).unwrap())
}

/// A sensor reading (sensor frame) for a contact wrench in tool axes at the contact point.
fn reading(f_press: f64, m: [f64; 3]) -> Wrench {
    let contact = Wrench::new(Vector3::new(0.0, 0.0, -f_press), Vector3::from(m));
    contact.shifted(&Vector3::new(0.0, 0.0, -0.06))
}

fn controller(policy: LoadedPolicy, cfg: ControllerConfig) -> Controller {
    Controller::new(lwr(), policy, PrimaryTask::Force, cfg).unwrap()
}

/// Steps until `Wipe` with a pressing reading.
fn into_wipe(ctl: &mut Controller, q: &[f64]) {
    for _ in 0..20 {
        ctl.step(q, &reading(6.0, [0.0; 3]), 1e-3).unwrap();
    }
    assert_eq!(ctl.mode(), Mode::Wipe);
}

#[test]
fn velocity_limits_scale_the_whole_command() {
    let chain = lwr();
    let vmax: Vec<f64> = chain.limits().map(|l| l.velocity).collect();
    let q = LWR_Q0;
    let slow = {
        let mut c = controller(
            posture_policy(1.0),
            ControllerConfig {
                approach_speed: 0.01,
                ..ControllerConfig::default()
            },
        );
        c.step(&q, &reading(0.0, [0.0; 3]), 1e-3).unwrap().clone()
    };
    let fast = {
        let mut c = controller(
            posture_policy(1.0),
            ControllerConfig {
                approach_speed: 50.0,
                // A contact soft enough that the approach is not slowed for it.
                contact_stiffness: 1.0,
                ..ControllerConfig::default()
            },
        );
        c.step(&q, &reading(0.0, [0.0; 3]), 1e-3).unwrap().clone()
    };
    assert_eq!(fast.mode, Mode::Approach);
    assert!(fast.velocity_scale < 1.0 && slow.velocity_scale == 1.0);
    for j in 0..7 {
        assert!(fast.u[j].abs() <= 0.9 * vmax[j] + 1e-12, "joint {j}");
    }
    // Same direction.
    let dot: f64 = slow.u.iter().zip(&fast.u).map(|(a, b)| a * b).sum();
    let norms = slow.u.iter().map(|v| v * v).sum::<f64>().sqrt()
        * fast.u.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!((dot / norms - 1.0).abs() < 1e-9, "cos = {}", dot / norms);
}

#[test]
fn position_limits_are_respected() {
    let chain = lwr();
    let upper: Vec<f64> = chain.limits().map(|l| l.upper).collect();
    // Joint 4 1 mrad from its upper limit; the posture pull of a policy with reference beyond
    // the limit pushes it further.
    let f = LinearFeatures::new(7, 7, true);
    let mut w = vec![0.0; 56];
    w[3 * 8 + 7] = 1.0; // π_4 = +1 rad/s
    let policy = LoadedPolicy::Linear(LinearPolicy::from_parameters(f, w).unwrap());
    let mut ctl = controller(policy, ControllerConfig::default());
    let mut q = LWR_Q0;
    q[3] = upper[3] - 0.001;
    into_wipe(&mut ctl, &q);
    let cmd = ctl.step(&q, &reading(6.0, [0.0; 3]), 1e-3).unwrap();
    assert_eq!(cmd.u[3], 0.0);
    assert!(cmd.position_held & (1 << 3) != 0);
}

#[test]
fn force_above_the_limit_retreats_then_stops() {
    let mut ctl = controller(posture_policy(1.0), ControllerConfig::default());
    let q = LWR_Q0;
    into_wipe(&mut ctl, &q);
    let chain = lwr();
    let mut d = chain.data();
    chain.tool_features(&q, &mut d).unwrap();
    // 25 N for a few steps (the filter needs them), then contact vanishes as the tool leaves.
    let mut saw_retreat = false;
    for k in 0..600 {
        let f = if k < 30 { 25.0 } else { 0.0 };
        let cmd = ctl.step(&q, &reading(f, [0.0; 3]), 1e-3).unwrap();
        if cmd.mode == Mode::Retreat {
            saw_retreat = true;
            // Moving away along the tool axis: z_T · v < 0.
            let j = d.jacobian();
            let v: f64 = (0..7)
                .map(|c| (0..3).map(|i| d.z_t()[i] * j[(i, c)]).sum::<f64>() * cmd.u[c])
                .sum();
            assert!(v < 0.0, "retreat velocity along z_T {v}");
        }
    }
    assert!(saw_retreat);
    assert_eq!(ctl.mode(), Mode::Stopped);
    // Stopped: the command comes to zero within the acceleration and jerk limits (never
    // growing), then stays zero.
    let mut last = f64::INFINITY;
    for _ in 0..500 {
        let cmd = ctl.step(&q, &reading(0.0, [0.0; 3]), 1e-3).unwrap();
        let size = cmd.u.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(
            size <= last + 1e-12 && cmd.mode == Mode::Stopped,
            "{size} after {last}"
        );
        last = size;
    }
    assert_eq!(last, 0.0);
    ctl.reset();
    assert_eq!(ctl.mode(), Mode::Approach);
}

#[test]
fn lost_contact_reapproaches_at_a_bounded_speed() {
    let cfg = ControllerConfig::default();
    let mut ctl = controller(posture_policy(1.0), cfg);
    let q = LWR_Q0;
    into_wipe(&mut ctl, &q);
    for _ in 0..100 {
        ctl.step(&q, &reading(0.0, [0.0; 3]), 1e-3).unwrap();
    }
    assert_eq!(ctl.mode(), Mode::Approach);
    // The wiping motion is brought down to the approach within the rate limits.
    for _ in 0..500 {
        ctl.step(&q, &reading(0.0, [0.0; 3]), 1e-3).unwrap();
    }
    let cmd = ctl.step(&q, &reading(0.0, [0.0; 3]), 1e-3).unwrap().clone();
    let chain = lwr();
    let mut d = chain.data();
    chain.tool_features(&q, &mut d).unwrap();
    let j = d.jacobian();
    let v = Vector3::from_fn(|i, _| (0..7).map(|c| j[(i, c)] * cmd.u[c]).sum::<f64>());
    assert!(
        v.norm() <= cfg.approach_speed * 1.001,
        "approach speed {}",
        v.norm()
    );
    assert!(v.dot(&d.z_t()) > 0.9 * v.norm(), "along the tool axis");
}

#[test]
fn nan_input_faults_with_a_zero_command() {
    let mut ctl = controller(posture_policy(1.0), ControllerConfig::default());
    let q = LWR_Q0;
    into_wipe(&mut ctl, &q);
    // A short NaN burst in the wrench is bridged (last good reading held).
    for _ in 0..10 {
        let cmd = ctl
            .step(&q, &Wrench::from_array([f64::NAN; 6]), 1e-3)
            .unwrap();
        assert!(cmd.wrench_held && cmd.mode == Mode::Wipe);
        assert!(cmd.u.iter().all(|v| v.is_finite()));
    }
    // A long one faults.
    for _ in 0..30 {
        ctl.step(&q, &Wrench::from_array([f64::INFINITY; 6]), 1e-3)
            .unwrap();
    }
    let cmd = ctl.step(&q, &reading(6.0, [0.0; 3]), 1e-3).unwrap();
    assert_eq!(cmd.mode, Mode::Fault);
    assert!(cmd.u.iter().all(|&v| v == 0.0));
    ctl.reset();
    // A NaN joint state faults at once.
    let mut bad = q;
    bad[2] = f64::NAN;
    let cmd = ctl.step(&bad, &reading(6.0, [0.0; 3]), 1e-3).unwrap();
    assert_eq!(
        (cmd.mode, cmd.fault),
        (Mode::Fault, Some(FaultKind::JointState))
    );
    assert!(cmd.u.iter().all(|&v| v == 0.0));
    // Wrong lengths and periods are errors, not faults.
    assert!(ctl.step(&q[..6], &reading(6.0, [0.0; 3]), 1e-3).is_err());
    assert!(ctl.step(&q, &reading(6.0, [0.0; 3]), 0.0).is_err());
}

#[test]
fn output_is_bounded_at_singular_configurations() {
    let chain = lwr();
    let vmax: Vec<f64> = chain.limits().map(|l| l.velocity).collect();
    // A planar-task policy (T_o = [J_F; J^z; J^η]) at the stretched arm q = 0, where joints
    // 1, 3, 5 and 7 are aligned and T_o is singular.
    let features = PlanarTaskFeatures::new(
        chain.clone(),
        PlaneFrame::new([0.0, 0.0, 1.0]).unwrap(),
        KappaBasis::Cubic,
        &[0, 6],
    )
    .unwrap();
    let w: Vec<f64> = (0..features.num_params())
        .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.1)
        .collect();
    let policy = LoadedPolicy::PlanarTask(PlanarTaskPolicy::from_parameters(features, w).unwrap());
    let mut ctl = controller(policy, ControllerConfig::default());
    let q = [0.0; 7];
    into_wipe(&mut ctl, &q);
    for m in [[0.0, 0.0, 0.0], [0.3, -0.2, 0.0]] {
        let cmd = ctl.step(&q, &reading(3.0, m), 1e-3).unwrap();
        assert_eq!(cmd.mode, Mode::Wipe);
        assert!(cmd.damping > 0.0, "damping used at the singularity");
        for j in 0..7 {
            assert!(cmd.u[j].is_finite() && cmd.u[j].abs() <= 0.9 * vmax[j] + 1e-12);
        }
    }
}

/// Closed loop with injected sensor faults: dropouts (zero readings), NaN bursts and 10x
/// force spikes. No NaN command, no limit exceeded, and recovery or a clean stop.
#[test]
fn fault_injection_in_closed_loop() {
    let chain = lwr();
    let vmax: Vec<f64> = chain.limits().map(|l| l.velocity).collect();
    for fault in ["dropout", "nan", "spike"] {
        let robot = KinematicRobot::new(chain.clone(), &LWR_Q0).unwrap();
        let p = *robot.data().tool_position();
        let z = robot.data().z_t();
        let plane = Plane::new((p + z * 0.01).into(), (-z).into()).unwrap();
        let mut world = World::new(
            robot,
            Box::new(plane),
            Sponge::new(SpongeParams::default()).unwrap(),
            FtSensor::new(SensorParams::default(), 3).unwrap(),
        );
        let mut ctl = controller(posture_policy(1.0), ControllerConfig::default());
        let mut modes = Vec::new();
        for k in 0..4000 {
            let q = world.robot().q().to_vec();
            let mut w = *world.reading();
            let in_window = (2000..2040).contains(&k);
            if in_window {
                w = match fault {
                    "dropout" => Wrench::default(),
                    "nan" if k < 2010 => Wrench::from_array([f64::NAN; 6]),
                    "spike" if k % 10 == 0 => Wrench::new(w.force * 10.0, w.torque * 10.0),
                    _ => w,
                };
            }
            let cmd = ctl.step(&q, &w, 1e-3).unwrap();
            assert!(
                cmd.u.iter().all(|v| v.is_finite()),
                "{fault}: NaN command at {k}"
            );
            for j in 0..7 {
                assert!(
                    cmd.u[j].abs() <= vmax[j],
                    "{fault}: joint {j} over its velocity limit"
                );
            }
            modes.push(cmd.mode);
            let u = cmd.u.clone();
            world.step(&u, 1e-3).unwrap();
            assert!(
                world.robot().last_clamps().is_empty(),
                "{fault}: the robot had to clamp"
            );
        }
        let last = *modes.last().unwrap();
        assert!(
            last == Mode::Wipe || last == Mode::Stopped,
            "{fault}: ended in {last:?}"
        );
        eprintln!(
            "{fault}: final mode {last:?}, contact {:?}",
            world.contact().in_contact
        );
    }
}

#[test]
fn commands_change_within_the_acceleration_and_jerk_limits() {
    let chain = lwr();
    let vmax: Vec<f64> = chain.limits().map(|l| l.velocity).collect();
    let cfg = ControllerConfig::default();
    let amax: Vec<f64> = vmax.iter().map(|v| v / cfg.acceleration_time).collect();
    // A posture pull from far away: the policy asks for a large jump at once.
    let mut q = LWR_Q0;
    q[0] += 0.8;
    q[6] -= 0.8;
    let mut ctl = controller(posture_policy(3.0), cfg);
    let mut last = vec![0.0; 7];
    let mut last_a = [0.0; 7];
    let mut limited = 0;
    for k in 0..1500 {
        let cmd = ctl.step(&q, &reading(6.0, [0.0; 3]), 1e-3).unwrap();
        for j in 0..7 {
            let a = (cmd.u[j] - last[j]) / 1e-3;
            assert!(
                a.abs() <= amax[j] * (1.0 + 1e-9),
                "step {k} joint {j}: {a} > {}",
                amax[j]
            );
            let jerk = (a - last_a[j]) / 1e-3;
            assert!(
                jerk.abs() <= amax[j] / cfg.jerk_time * (1.0 + 1e-9),
                "step {k} joint {j}: jerk {jerk}"
            );
            last_a[j] = a;
        }
        limited += usize::from(cmd.rate_scale < 1.0);
        last.clone_from(&cmd.u);
    }
    assert!(limited > 10, "the limits acted in {limited} steps");
}

#[test]
fn the_policy_ramps_in_after_contact_and_slows_above_the_slow_force() {
    let cfg = ControllerConfig::default();
    let mut ctl = controller(posture_policy(1.0), cfg);
    let q = LWR_Q0;
    let mut scales = Vec::new();
    for _ in 0..800 {
        let cmd = ctl.step(&q, &reading(6.0, [0.0; 3]), 1e-3).unwrap();
        if cmd.mode == Mode::Wipe {
            scales.push(cmd.policy_scale);
        }
    }
    assert!(scales[0] < 0.01, "{}", scales[0]);
    assert!(scales.windows(2).all(|w| w[1] >= w[0]));
    let at_ramp = (cfg.ramp_time / 1e-3) as usize;
    assert!(scales[at_ramp / 2] > 0.3 && scales[at_ramp / 2] < 0.7);
    assert_eq!(*scales.last().unwrap(), 1.0);
    // Between the slow force and the limit the policy runs proportionally slower (the
    // filter settles first).
    let f = 0.5 * (cfg.slow_force() + cfg.force_limit);
    let mut cmd_scale = 1.0;
    for _ in 0..100 {
        cmd_scale = ctl
            .step(&q, &reading(f, [0.0; 3]), 1e-3)
            .unwrap()
            .policy_scale;
    }
    assert!((cmd_scale - 0.5).abs() < 0.02, "{cmd_scale}");
    assert_eq!(ctl.mode(), Mode::Wipe);
}

#[test]
fn gains_too_high_for_the_robot_are_refused_and_chosen_ones_are_not() {
    let mut cfg =
        ControllerConfig::from_settings(&[("servo_bandwidth_hz", 1.0), ("latency", 0.05)]).unwrap();
    let m = cfg.margins();
    assert!(
        m.force.phase_margin_deg >= cfg.phase_margin_deg - 1e-6,
        "{m:?}"
    );
    assert!(m.torque.delay_margin_s > 0.0);
    let tuned = cfg.k_torque;
    cfg.k_torque = 50.0 * tuned;
    let err = Controller::new(lwr(), posture_policy(1.0), PrimaryTask::Force, cfg)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("k_torque") && err.contains("phase margin"),
        "{err}"
    );
    // The message names the safe gain.
    assert!(err.contains(&format!("{tuned:.4}")), "{err}");
    // Explicit gains win over the chosen ones when they are safe.
    let c =
        ControllerConfig::from_settings(&[("servo_bandwidth_hz", 1.0), ("k_torque", 0.5 * tuned)])
            .unwrap();
    assert_eq!(c.k_torque, 0.5 * tuned);
    assert!(ControllerConfig::from_settings(&[("latency", -1.0)]).is_err());
}

#[test]
fn the_tools_weight_is_taken_out_of_the_reading() {
    let chain = lwr();
    let mut d = chain.data();
    chain.tool_features(&LWR_Q0, &mut d).unwrap();
    let (mass, com) = (0.5, 0.04);
    let weight = d.tool_rotation().transpose() * Vector3::new(0.0, 0.0, -9.80665 * mass);
    let free_air = Wrench::new(weight, Vector3::new(0.0, 0.0, com).cross(&weight));
    let cfg = ControllerConfig {
        tool_mass: mass,
        tool_com: com,
        ..ControllerConfig::default()
    };
    let mut ctl = controller(posture_policy(1.0), cfg);
    let cmd = ctl.step(&LWR_Q0, &free_air, 1e-3).unwrap();
    assert!(
        cmd.contact.force.norm() < 1e-9 && cmd.contact.torque.norm() < 1e-9,
        "{:?}",
        cmd.contact
    );
    // Without the tool's mass the weight reads as a force.
    let mut plain = controller(posture_policy(1.0), ControllerConfig::default());
    let cmd = plain.step(&LWR_Q0, &free_air, 1e-3).unwrap();
    assert!(cmd.contact.force.norm() > 4.0);
}

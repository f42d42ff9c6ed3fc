//! Writes the reference the C and C++ examples replay: the Rust controller run for 10 s at
//! 1 kHz in capl-sim (its default robot, the curved panel under the start pose), logging at
//! every step the joint positions and the wrench it was given, and the velocity and position
//! commands it returned.
//!
//! `cargo run -p capl-ffi --example reference -- MODEL.json OUT.bin [SECONDS]` (10 s by
//! default). The settings are the
//! examples' ([`SETTINGS`]). The file: `CAPLREF1`, then little-endian `u64 n`, `u64 steps`,
//! `f64 dt`, then per step `q[n]`, `wrench[6]`, `u[n]`, `q_target[n]` as `f64`.

use std::io::Write;

use capl::control::{Controller, ControllerConfig, PrimaryTask};
use capl::pipeline::{self, ClosedLoop};
use capl::policy::LearnedPolicy;
use capl::sim::{FtSensor, KinematicRobot, Sponge, World};

/// What the C and C++ examples pass too: the simulated robot's tool, and a desired force.
const SETTINGS: [(&str, f64); 3] = [("f_c", 8.0), ("tool_mass", 0.3), ("tool_com", 0.03)];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (model_path, out_path, seconds) = match &args[..] {
        [_, m, o] => (m, o, 10.0),
        [_, m, o, s] => (m, o, s.parse::<f64>()?),
        _ => return Err("usage: reference MODEL.json OUT.bin [SECONDS]".into()),
    };
    let model = LearnedPolicy::load(model_path)?;
    let robot = pipeline::robots::lwr4()?;
    model.check_robot(&robot.chain, Some(&robot.info.urdf_sha256))?;
    let q0 = model
        .training
        .start_pose
        .clone()
        .ok_or("the model has no start pose")?;
    let chain = robot.chain;
    // capl-sim's default robot, as `capl simulate` builds it.
    let surface = pipeline::panel_below(&chain, &q0)?;
    let cl = ClosedLoop::new(Box::new(surface), &q0, seconds, PrimaryTask::Force);
    let arm = KinematicRobot::with_params(chain.clone(), &q0, cl.robot)?;
    let mut world = World::new(
        arm,
        cl.surface,
        Sponge::new(cl.sponge)?,
        FtSensor::new(cl.sensor, 7)?,
    );
    let cfg = ControllerConfig::from_settings(&SETTINGS)?;
    let mut ctl = Controller::new(
        chain.clone(),
        model.policy(&chain)?,
        PrimaryTask::Force,
        cfg,
    )?;
    let (n, dt) = (chain.dof(), 1e-3f64);
    let steps = (seconds / dt).round() as usize;
    let mut out = Vec::with_capacity(32 + steps * (3 * n + 6) * 8);
    out.extend_from_slice(b"CAPLREF1");
    out.extend_from_slice(&(n as u64).to_le_bytes());
    out.extend_from_slice(&(steps as u64).to_le_bytes());
    out.extend_from_slice(&dt.to_le_bytes());
    let mut target = q0.clone();
    let mut q = vec![0.0; n];
    let mut u = vec![0.0; n];
    let mut latency_us = Vec::with_capacity(steps);
    for _ in 0..steps {
        q.copy_from_slice(world.robot().q());
        let w = *world.reading();
        let t0 = std::time::Instant::now();
        let cmd = ctl.step(&q, &w, dt)?;
        latency_us.push(t0.elapsed().as_secs_f64() * 1e6);
        u.copy_from_slice(&cmd.u);
        for (t, v) in target.iter_mut().zip(&u) {
            *t += v * dt;
        }
        for v in q.iter().chain(&w.to_array()).chain(&u).chain(&target) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        world.step(&u, dt)?;
    }
    std::fs::File::create(out_path)?.write_all(&out)?;
    latency_us.sort_by(f64::total_cmp);
    let at = |p: f64| latency_us[(p * (latency_us.len() - 1) as f64) as usize];
    println!(
        "wrote {steps} steps of {n} joints to {out_path} (final mode {:?}); Rust step latency \
         p50 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us",
        ctl.mode(),
        at(0.5),
        at(0.99),
        at(0.999),
        latency_us.last().copied().unwrap_or(0.0)
    );
    Ok(())
}

//! `capl simulate policy.json --surface plane:NX,NY,NZ,D | sphere:CX,CY,CZ,R | panel
//! [--duration S] [--set NAME=VALUE ...] -o run.mcap [--plot run.png]`.

use std::fmt::Write;

use capl::control::{Mode, PrimaryTask};
use capl::kinematics::SerialChain;
use capl::pipeline::{self, ClosedLoop};
use capl::scene::write_run;
use capl::sim::{Plane, Sphere, Surface};
use capl_plot::{run_charts, write_panels};
use serde_json::json;

use crate::args::SimulateArgs;
use crate::error::{CliError, Result, ctx};
use crate::output::Output;
use crate::robot;

const SURFACES: &str = "plane:NX,NY,NZ,D, sphere:CX,CY,CZ,R or panel";

/// Parses `--surface`; `q0` places the panel.
fn surface(spec: &str, chain: &SerialChain, q0: &[f64]) -> Result<Box<dyn Surface>> {
    let bad = |why: &str| CliError::input(format!("--surface {spec}: {why} (one of {SURFACES})"));
    let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
    match kind {
        "panel" if rest.is_empty() => Ok(Box::new(
            pipeline::panel_below(chain, q0).map_err(ctx("placing the panel"))?,
        )),
        "plane" => {
            let v = robot::numbers("--surface plane", rest)?;
            let [nx, ny, nz, d] = v[..] else {
                return Err(bad("a plane takes four numbers"));
            };
            let norm = (nx * nx + ny * ny + nz * nz).sqrt();
            if norm < 1e-12 {
                return Err(bad("the normal is zero"));
            }
            let n = [nx / norm, ny / norm, nz / norm];
            let point = [n[0] * d / norm, n[1] * d / norm, n[2] * d / norm];
            Ok(Box::new(
                Plane::new(point, n).map_err(ctx("the --surface plane"))?,
            ))
        }
        "sphere" => {
            let v = robot::numbers("--surface sphere", rest)?;
            let [cx, cy, cz, r] = v[..] else {
                return Err(bad("a sphere takes four numbers"));
            };
            Ok(Box::new(
                Sphere::new([cx, cy, cz], r).map_err(ctx("the --surface sphere"))?,
            ))
        }
        _ => Err(bad("unknown surface")),
    }
}

/// `NAME=VALUE` arguments of `flag` as pairs.
fn name_values(flag: &str, given: &[String], example: &str) -> Result<Vec<(String, f64)>> {
    given
        .iter()
        .map(|setting| {
            let (name, value) = setting.split_once('=').ok_or_else(|| {
                CliError::input(format!(
                    "{flag} {setting}: give NAME=VALUE, e.g. {flag} {example}"
                ))
            })?;
            let value: f64 = value.trim().parse().map_err(|_| {
                CliError::input(format!("{flag} {setting}: '{value}' is not a number"))
            })?;
            Ok((name.trim().to_owned(), value))
        })
        .collect()
}

pub(crate) fn run(a: &SimulateArgs, out: &Output) -> Result<()> {
    if !(a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(CliError::input(format!(
            "--duration {}: give simulated seconds in (0, 3600]",
            a.duration
        )));
    }
    let target = crate::paths::outputs(
        a.output.as_deref(),
        a.plot.as_deref(),
        &[a.model.as_path()],
        a.robot.urdf.as_deref(),
    )?;
    let (model, robot) = robot::for_model(&a.robot, &a.model)?;
    let chain = &robot.chain;
    let q0 = match (&a.q0, &model.training.start_pose) {
        (Some(s), _) => robot::numbers("--q0", s)?,
        (None, Some(q)) => q.clone(),
        (None, None) => {
            return Err(CliError::input(format!(
                "model file '{}' has no start pose: give --q0 Q1,...,Q{}",
                a.model.display(),
                chain.dof()
            )));
        }
    };
    if q0.len() != chain.dof() {
        return Err(CliError::input(format!(
            "--q0 has {} value(s); the robot has {} joints ({})",
            q0.len(),
            chain.dof(),
            chain.joint_names().collect::<Vec<_>>().join(", ")
        )));
    }
    let surface_drawn = surface(&a.surface, chain, &q0)?;
    let surface = surface(&a.surface, chain, &q0)?;
    let desc = surface.describe();
    let policy = model
        .policy(chain)
        .map_err(ctx(format!("the policy of '{}'", a.model.display())))?;
    let mut cl = ClosedLoop::new(surface, &q0, a.duration, PrimaryTask::Force);
    cl.seed = a.seed;
    let mut settings = Vec::new();
    if let Some(f) = a.force {
        if !(f > 0.0 && f < cl.controller.force_limit) {
            return Err(CliError::input(format!(
                "--force {f}: the desired force must be in (0, {}) N, below the safety limit",
                cl.controller.force_limit
            )));
        }
        settings.push(("f_c".to_owned(), f));
    }
    settings.extend(name_values("--set", &a.settings, "k_torque=2")?);
    let robot_settings = name_values("--robot-set", &a.robot_settings, "latency=0.004")?;
    cl.configure(a.servo.as_deref(), &robot_settings, &settings)
        .map_err(|e| CliError::input(format!("--servo/--robot-set/--set: {e}")))?;
    let (f_c, force_limit) = (cl.controller.f_c, cl.controller.force_limit);
    let cl_settings = cl.controller;
    let robot_params = cl.robot;
    let margins = cl.controller.margins();
    out.stage(&format!("simulating {} s on {desc}", a.duration));
    let log = pipeline::execute(chain, policy, cl).map_err(ctx("the closed-loop run"))?;
    let modes = |m: Mode| log.mode.iter().filter(|x| **x == m).count();
    let last_mode = log.mode.last().copied().unwrap_or(Mode::Approach);
    let contact = !log.approach_s.is_nan();
    let wiped = log.wiped_loop();

    // A live run is served from its file: a temporary one without --output.
    let live_file = match (&a.output, &a.live) {
        (None, Some(_)) => {
            Some(std::env::temp_dir().join(format!("capl-live-{}.mcap", std::process::id())))
        }
        _ => None,
    };
    if let Some(path) = a.output.as_ref().or(live_file.as_ref()) {
        out.stage(&format!("writing {}", path.display()));
        let generator = format!(
            "capl simulate {}: {} on {desc}",
            env!("CARGO_PKG_VERSION"),
            a.model.display()
        );
        let written = if a.output.is_some() {
            target.as_deref().unwrap_or(path)
        } else {
            path
        };
        write_run(
            written,
            &robot,
            &model,
            &log,
            surface_drawn.as_ref(),
            &generator,
            a.seed,
        )
        .map_err(ctx("cannot write the run"))?;
    }
    if let Some(path) = &a.plot {
        out.stage("plotting");
        let charts = run_charts(&log, f_c, a.duration, &format!("on {desc}"));
        write_panels(&path.with_extension(""), &charts).map_err(ctx("plotting the run"))?;
    }

    let mut s = String::new();
    let _ = writeln!(s, "{} s on {desc}, f_c = {f_c} N:", a.duration);
    if contact {
        let _ = writeln!(s, "  first contact        {:.2} s", log.approach_s);
        let _ = writeln!(
            s,
            "  force RMS error      {:.3} N ({:.1} % of f_c)",
            log.force_rmse,
            100.0 * log.force_rmse / f_c
        );
        let _ = writeln!(s, "  misalignment RMS     {:.3}°", log.misalignment_rms_deg);
        let _ = writeln!(
            s,
            "  time in contact      {:.2} %",
            100.0 * log.contact_fraction
        );
        match wiped {
            Some(l) => {
                let _ = writeln!(
                    s,
                    "  wiped loop radius    {:.3} m, varying by {:.1} % around the loop",
                    l.radius,
                    100.0 * l.radius_variation
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "  wiped loop           none (the tool did not move on the surface)"
                );
            }
        }
        let _ = writeln!(
            s,
            "  (the loop measured from {} s after the first contact)",
            pipeline::LOOP_SETTLE_S
        );
    }
    if contact {
        let _ = writeln!(
            s,
            "  peak force           {:.2} N after the first contact",
            log.peak_force
        );
    }
    let _ = writeln!(
        s,
        "  largest command step {:.4} rad/s between control periods",
        log.max_command_step
    );
    let _ = writeln!(
        s,
        "  stability margins    force loop {:.0}° at {:.2} Hz, torque loop {:.0}° at {:.2} Hz",
        margins.force.phase_margin_deg,
        margins.force.crossover_hz,
        margins.torque.phase_margin_deg,
        margins.torque.crossover_hz
    );
    let _ = writeln!(
        s,
        "  final mode           {last_mode:?}; robot-side limit clamps: {}",
        log.robot_clamps
    );
    if let Some(p) = &a.output {
        let _ = writeln!(s, "wrote {} (open it in Foxglove)", p.display());
    }
    if let Some(p) = &a.plot {
        let stem = p.with_extension("");
        let _ = writeln!(
            s,
            "wrote {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
    }
    out.text(&s);
    if let (Some(addr), Some(file)) = (&a.live, a.output.as_ref().or(live_file.as_ref())) {
        let served = serve_live(addr, a.live_wait, file, out);
        if let Some(tmp) = &live_file {
            let _ = std::fs::remove_file(tmp);
        }
        served?;
    }
    let mut warnings = Vec::new();
    // A loop is judged only when the run was long enough to measure one after the settling.
    let judged = contact && a.duration - log.approach_s > pipeline::LOOP_SETTLE_S + 1.0;
    let mut failures = Vec::new();
    if !contact {
        failures.push("the tool never touched the surface".to_owned());
    }
    if judged && wiped.is_none() {
        failures.push("the tool wiped no loop on the surface".to_owned());
    }
    if matches!(last_mode, Mode::Fault | Mode::Stopped | Mode::Retreat) {
        failures.push(format!("the controller ended in {last_mode:?}"));
    }
    if !contact {
        warnings.push(format!(
            "the tool never touched the surface in {} s: place the surface along the tool axis at the start pose, or give --q0",
            a.duration
        ));
    }
    if judged && wiped.is_none() {
        warnings.push(
            "the tool touched the surface but wiped no loop on it: the policy's motion on the surface is (almost) zero"
                .to_owned(),
        );
    }
    if matches!(last_mode, Mode::Fault | Mode::Stopped | Mode::Retreat) {
        warnings.push(format!(
            "the controller ended in {last_mode:?} (force above the {force_limit} N limit or invalid input)"
        ));
    }
    for w in &warnings {
        out.warn(w);
    }
    out.document(&json!({
        "model": a.model.display().to_string(),
        "surface": desc,
        "duration_s": a.duration,
        "f_c": f_c,
        "start_pose": q0,
        "approach_s": if contact { json!(log.approach_s) } else { json!(null) },
        "force_rmse_n": log.force_rmse,
        "misalignment_rms_deg": log.misalignment_rms_deg,
        "contact_fraction": log.contact_fraction,
        "loop_centre": wiped.map(|l| l.centre),
        "peak_force_n": if contact { json!(log.peak_force) } else { json!(null) },
        "max_command_step": log.max_command_step,
        "stability": {
            "force": margin_json(&margins.force),
            "torque": margin_json(&margins.torque),
        },
        "robot": {
            "servo": match robot_params.servo {
                capl::sim::Servo::Ideal => json!({"kind": "ideal"}),
                capl::sim::Servo::Velocity { time_constant } => json!({"kind": "velocity", "time_constant": time_constant}),
                capl::sim::Servo::Position { kp, kv } => json!({"kind": "position", "kp": kp, "kv": kv}),
            },
            "bandwidth_hz": finite_or_null(robot_params.bandwidth_hz()),
            "latency_s": robot_params.latency,
            "max_acceleration": finite_or_null(robot_params.max_acceleration),
            "max_torque_rate": finite_or_null(robot_params.max_torque_rate),
        },
        "controller": capl::control::ControllerConfig::NAMES
            .iter()
            .map(|n| ((*n).to_owned(), json!(cl_settings.get(n).map(finite_or_null))))
            .collect::<serde_json::Map<_, _>>(),
        "loop_radius_m": wiped.map(|l| l.radius),
        "loop_radius_variation": wiped.map(|l| l.radius_variation),
        "loop_roundness": wiped.map(|l| l.roundness),
        "robot_clamps": log.robot_clamps,
        "final_mode": format!("{last_mode:?}"),
        "logged_wipe_fraction": modes(Mode::Wipe) as f64 / log.mode.len().max(1) as f64,
        "output": a.output.as_ref().map(|p| p.display().to_string()),
        "warnings": warnings,
        "failed": failures,
    }));
    if failures.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "the simulated run failed: {} (report{} written; exit code 3)",
            failures.join("; "),
            if a.output.is_some() || a.plot.is_some() {
                " and outputs"
            } else {
                ""
            }
        )))
    }
}

/// Serves `file` on `addr` until every message was sent, telling the user where.
fn serve_live(addr: &str, wait: Option<f64>, file: &std::path::Path, out: &Output) -> Result<()> {
    let wait = match wait {
        Some(w) if w.is_finite() && w > 0.0 => Some(std::time::Duration::from_secs_f64(w)),
        Some(w) => {
            return Err(CliError::input(format!(
                "--live-wait {w}: give a positive number of seconds"
            )));
        }
        None => None,
    };
    let opts = capl_live::LiveOptions {
        addr: addr.to_owned(),
        wait,
        ..capl_live::LiveOptions::default()
    };
    out.clear_progress();
    // On stderr in text and JSON modes alike: where to connect, then what was sent.
    let report = capl_live::serve(file, &opts, |at| {
        eprintln!(
            "{}",
            format_args!(
                "serving the run on ws://{at}: in Foxglove, Open connection → Foxglove WebSocket → \
             ws://{at}; it plays once a client subscribes"
            )
        );
    })
    .map_err(|e| CliError::input(format!("--live: {e}")))?;
    eprintln!(
        "served {} messages on {} channels in {:.1} s",
        report.messages, report.channels, report.seconds
    );
    Ok(())
}

/// A number, or `null` when it is infinite (JSON has no infinity).
fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() { json!(v) } else { json!(null) }
}

fn margin_json(m: &capl::control::tuning::LoopMargin) -> serde_json::Value {
    json!({
        "crossover_hz": m.crossover_hz,
        "phase_margin_deg": finite_or_null(m.phase_margin_deg),
        "delay_margin_s": finite_or_null(m.delay_margin_s),
    })
}

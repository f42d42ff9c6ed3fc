//! `capl kinematics R.urdf --base LINK --tip LINK --q Q1,...,QN`.

use std::fmt::Write;

use serde_json::json;

use crate::args::KinematicsArgs;
use crate::error::{CliError, Result, ctx};
use crate::output::Output;
use crate::robot;

pub(crate) fn run(a: &KinematicsArgs, out: &Output) -> Result<()> {
    let robot = robot::from_urdf(&a.urdf, &a.base, &a.tip)?;
    let chain = &robot.chain;
    let mut q = robot::numbers("--q", &a.q)?;
    if a.degrees {
        // Degrees for the rotational joints only; prismatic joints stay in metres.
        for (v, j) in q.iter_mut().zip(chain.joints()) {
            if j.kind().is_rotational() {
                *v = v.to_radians();
            }
        }
    }
    let names: Vec<&str> = chain.joint_names().collect();
    if q.len() != chain.dof() {
        return Err(CliError::input(format!(
            "--q has {} value(s) but the chain '{}' -> '{}' has {} joints ({}): give one per joint",
            q.len(),
            a.base,
            a.tip,
            chain.dof(),
            names.join(", ")
        )));
    }
    let mut d = chain.data();
    chain
        .jacobian(&q, &mut d)
        .map_err(ctx("computing the kinematics"))?;
    let p = d.tool_position();
    let r = d.tool_rotation();
    let jac = d.jacobian();
    let rotation: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| r[(i, j)]).collect())
        .collect();
    let jacobian: Vec<Vec<f64>> = (0..6)
        .map(|i| (0..chain.dof()).map(|j| jac[(i, j)]).collect())
        .collect();
    let outside: Vec<String> = chain
        .joints()
        .iter()
        .zip(&q)
        .filter(|(j, v)| !j.limits().contains(**v))
        .map(|(j, v)| {
            let unit = if j.kind().is_rotational() { "rad" } else { "m" };
            format!("{} = {v:.4} {unit}", j.name())
        })
        .collect();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} ({}): {} joints from '{}' to '{}'",
        a.urdf.display(),
        chain.robot_name(),
        chain.dof(),
        a.base,
        a.tip
    );
    let _ = writeln!(s, "position (m): [{:.6}, {:.6}, {:.6}]", p.x, p.y, p.z);
    let _ = writeln!(s, "rotation (columns x_T, y_T, z_T):");
    for row in &rotation {
        let _ = writeln!(s, "  [{:>9.6}, {:>9.6}, {:>9.6}]", row[0], row[1], row[2]);
    }
    let _ = writeln!(
        s,
        "jacobian (6 x {}, world-aligned, rows [v; ω]):",
        chain.dof()
    );
    for row in &jacobian {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:>9.5}")).collect();
        let _ = writeln!(s, "  [{}]", cells.join(", "));
    }
    out.text(&s);
    if !outside.is_empty() {
        out.warn(&format!("outside the joint limits: {}", outside.join(", ")));
    }
    out.document(&json!({
        "position": [p.x, p.y, p.z],
        "rotation": rotation,
        "jacobian": jacobian,
        "joint_names": names,
        "outside_limits": outside,
    }));
    Ok(())
}

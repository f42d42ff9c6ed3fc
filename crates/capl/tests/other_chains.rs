//! Defaults from the chain, on chains unlike the simulator's arms: a UR5-like 6-DoF arm
//! (`datasets/robots/ur5_like.urdf`), both shipped KUKAs, a 3-joint prismatic tracker and a
//! 2-joint stage. A flat surface fixes what the chain can do of height and tilt; `learn` with
//! every default recovers a table constraint on the 6-DoF arm from data made under it.

use capl::constraint::{ConstraintModel, EstimationOptions, PlanarSurface, Samples};
use capl::kinematics::SerialChain;
use capl::kinematics::nalgebra::{DMatrix, DVector, Vector3};
use capl::linalg::faer::Mat;
use capl::pipeline::{self, DemoMats, LearnConfig};
use capl::policy::RobotInfo;

fn urdf(name: &str) -> String {
    format!(
        "{}/../../datasets/robots/{name}",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn ur5() -> SerialChain {
    SerialChain::from_urdf_file(urdf("ur5_like.urdf"), "base_link", "wiping_tool_tip").unwrap()
}

/// A demonstration's name and matrices, viewed as [`DemoMats`].
struct Owned {
    name: String,
    q: Mat<f64>,
    u: Mat<f64>,
}

impl Owned {
    fn view(&self) -> DemoMats<'_> {
        DemoMats::new(
            self.name.clone(),
            Samples::new(self.q.as_ref(), self.u.as_ref()).unwrap(),
        )
    }
}

/// A one-sample "demonstration" at `q`.
fn at(q: &[f64]) -> Owned {
    Owned {
        name: "pose".into(),
        q: Mat::from_fn(q.len(), 1, |i, _| q[i]),
        u: Mat::zeros(q.len(), 1),
    }
}

#[test]
fn a_surface_fixes_what_each_chain_can_do() {
    let q6 = [0.3, -1.2, 1.4, -1.7, -1.5, 0.2];
    assert_eq!(
        pipeline::surface_constraints(&ur5(), &[at(&q6).view()]).unwrap(),
        3
    );
    let lwr = pipeline::robots::lwr4().unwrap().chain;
    let iiwa = pipeline::robots::iiwa7().unwrap().chain;
    let q7 = [0.1, 0.6, -0.2, -1.3, 0.3, 1.1, 0.2];
    assert_eq!(
        pipeline::surface_constraints(&lwr, &[at(&q7).view()]).unwrap(),
        3
    );
    assert_eq!(
        pipeline::surface_constraints(&iiwa, &[at(&q7).view()]).unwrap(),
        3
    );
    let tracker =
        SerialChain::from_urdf_file(urdf("tracker_xyz.urdf"), "world", "fingertip").unwrap();
    assert_eq!(
        pipeline::surface_constraints(&tracker, &[at(&[0.1, 0.0, 0.2]).view()]).unwrap(),
        1
    );
    // A 2-joint stage moving in the plane of its tool axis' normal: nothing to constrain.
    let dir = std::env::temp_dir().join(format!("capl-chains-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stage = dir.join("stage.urdf");
    std::fs::write(
        &stage,
        r#"<robot name="xy_stage"><link name="base"/><link name="carriage"/><link name="head"/>
  <joint name="sx" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" velocity="1" effort="0"/></joint>
  <joint name="sy" type="prismatic"><parent link="carriage"/><child link="head"/>
    <axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" velocity="1" effort="0"/></joint>
</robot>"#,
    )
    .unwrap();
    let stage = SerialChain::from_urdf_file(&stage, "base", "head").unwrap();
    let e = pipeline::surface_constraints(&stage, &[at(&[0.0, 0.0]).view()]).unwrap_err();
    assert!(e.to_string().contains("--task constant"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The table constraint of a tool pressing along its axis `n` (the start pose's `z_T`):
/// `A = [nᵀ J_v; e1ᵀ J_ω; e2ᵀ J_ω]`.
fn table_rows(chain: &SerialChain, q: &[f64], n: &Vector3<f64>) -> DMatrix<f64> {
    let mut d = chain.data();
    chain.tool_features(q, &mut d).unwrap();
    let j = d.jacobian();
    let e1 = n.cross(&Vector3::x()).normalize();
    let e2 = n.cross(&e1);
    let dof = chain.dof();
    DMatrix::from_fn(3, dof, |r, c| match r {
        0 => n.x * j[(0, c)] + n.y * j[(1, c)] + n.z * j[(2, c)],
        1 => e1.x * j[(3, c)] + e1.y * j[(4, c)] + e1.z * j[(5, c)],
        _ => e2.x * j[(3, c)] + e2.y * j[(4, c)] + e2.z * j[(5, c)],
    })
}

/// A demonstration under the table through the start pose: `u = (I - A⁺A) v(t)` for a smooth
/// joint velocity `v`, 100 Hz, 2 s, with 1e-4 rad/s noise.
fn demo(chain: &SerialChain, q0: &[f64], seed: u64) -> Owned {
    let dof = chain.dof();
    let mut d = chain.data();
    chain.tool_features(q0, &mut d).unwrap();
    let n = d.z_t();
    let (t_len, dt) = (200, 0.01);
    let mut q = DVector::from_row_slice(q0);
    let mut rng = seed | 1;
    let mut noise = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let phases: Vec<f64> = (0..dof).map(|_| 6.0 * (noise() + 0.5)).collect();
    let (mut qs, mut us) = (Mat::zeros(dof, t_len), Mat::zeros(dof, t_len));
    for k in 0..t_len {
        let t = k as f64 * dt;
        let a = table_rows(chain, q.as_slice(), &n);
        let v = DVector::from_fn(dof, |i, _| {
            0.3 * (1.3 * t * (1.0 + i as f64 * 0.37) + phases[i]).sin()
        });
        let pinv = a.clone().pseudo_inverse(1e-12).unwrap();
        let u = &v - &pinv * (&a * &v);
        for i in 0..dof {
            qs[(i, k)] = q[i];
            us[(i, k)] = u[i] + 1e-4 * noise();
        }
        q += dt * &u;
    }
    Owned {
        name: format!("table {seed}"),
        q: qs,
        u: us,
    }
}

#[test]
fn learn_with_every_default_recovers_a_table_on_a_six_joint_arm() {
    let chain = ur5();
    let info = RobotInfo::from_chain(&chain, urdf("ur5_like.urdf")).unwrap();
    for (q0, seed) in [
        ([0.3, -1.2, 1.4, -1.7, -1.5, 0.2], 3u64),
        ([-0.4, -1.0, 1.2, -1.9, -1.4, -0.3], 8),
    ] {
        let owned = [
            demo(&chain, &q0, seed),
            demo(&chain, &q0.map(|v| v * 0.9), seed + 1),
        ];
        let demos: Vec<DemoMats<'_>> = owned.iter().map(Owned::view).collect();
        let learned = pipeline::learn(&info, &chain, &demos, &LearnConfig::default()).unwrap();
        for (name, d) in &learned.diagnoses {
            assert_eq!(d.s, 3, "{name}");
            assert!(d.s_defaulted, "{name}");
        }
        // The learnt constraint spans the true rows: the true A has no component in its
        // null space.
        let reg = PlanarSurface::without_task(chain.clone());
        let model = ConstraintModel::fit(
            reg,
            &[demos[0].samples()],
            EstimationOptions::with_constraints(3),
        )
        .unwrap();
        let mut ws = model.workspace();
        let mut d = chain.data();
        chain.tool_features(&q0, &mut d).unwrap();
        let n = d.z_t();
        for k in [0, 100, 199] {
            let q: Vec<f64> = (0..6).map(|i| demos[0].q()[(i, k)]).collect();
            model.evaluate(&mut ws, &q).unwrap();
            let r = ws.rank();
            let ahat = DMatrix::from_row_slice(r, 6, &ws.a_orthonormal()[..r * 6]);
            let proj = DMatrix::<f64>::identity(6, 6) - ahat.transpose() * &ahat;
            let a = table_rows(&chain, &q, &n);
            let leak = (&a * proj).norm() / a.norm();
            assert!(leak < 1e-2, "seed {seed}, sample {k}: ‖A N‖ / ‖A‖ = {leak}");
        }
        let m = learned.model;
        assert_eq!(m.robot.name, "ur5_like");
    }
}

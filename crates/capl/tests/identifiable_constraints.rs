//! A learnt planar constraint constrains: the regressors' identities at the observed states are
//! left out, so no learnt row is one (every motion would satisfy it); where the tool turns
//! about its axis the three rows of the table are recovered, and where it does not the height
//! row is and the orientation rows are reported as not identifiable.

use capl::constraint::{
    ConstraintModel, EstimationOptions, PlanarNormals, PlanarSurface, SampleStatistics, Samples,
};
use capl::kinematics::SerialChain;
use capl::kinematics::nalgebra::{DMatrix, DVector, Vector3};
use capl::linalg::faer::Mat;
use capl::pipeline::{self, DemoMats, LearnConfig, demo_mats};
use capl::sim::HumanDemos71;
use proptest::prelude::*;

/// The relative response `√(w Q_a wᵀ / (‖w‖² tr Q_a))` of a row `w` over `J_T` to arbitrary
/// motion at the demonstration's states.
fn random_response(stats: &SampleStatistics, w: &[f64]) -> f64 {
    let q = stats.gevp().q_a_mean().unwrap();
    let tr: f64 = (0..q.nrows()).map(|i| q[(i, i)]).sum();
    let nw: f64 = w.iter().map(|v| v * v).sum();
    let quad: f64 = (0..w.len())
        .map(|i| (0..w.len()).map(|j| w[i] * q[(i, j)] * w[j]).sum::<f64>())
        .sum();
    (quad / nw / tr).sqrt()
}

/// The surface's rows `[n 0 0]`, `[0 n 0]`, `[0 0 n]` over `J_T`.
fn surface_rows(n: &[f64]) -> Vec<Vec<f64>> {
    (0..3)
        .map(|b| {
            (0..9)
                .map(|c| if c / 3 == b { n[c % 3] } else { 0.0 })
                .collect()
        })
        .collect()
}

/// No learnt row responds to arbitrary motion less than 10 % of how the weakest true row does.
fn assert_no_identity(
    what: &str,
    model: &ConstraintModel<PlanarSurface>,
    stats: &SampleStatistics,
    n: &[f64],
) {
    let truth = surface_rows(n)
        .iter()
        .map(|w| random_response(stats, w))
        .fold(f64::INFINITY, f64::min);
    let w = model.w_a();
    for i in 0..model.s() {
        let row: Vec<f64> = (0..9).map(|j| w[(i, j)]).collect();
        let r = random_response(stats, &row);
        assert!(
            r >= 0.1 * truth,
            "{what}: learnt row {i} responds {r:.2e} to arbitrary motion, the true rows at \
             least {truth:.2e}: an identity of the regressors"
        );
        let reported = model.diagnosis().strengths[i].random;
        assert!((reported - r).abs() <= 1e-6 + 1e-3 * r, "{reported} vs {r}");
    }
}

/// A dataset of `datasets/demos/`.
fn shipped(name: &str) -> capl::dataset::Dataset {
    let path = format!("{}/../../datasets/demos/{name}", env!("CARGO_MANIFEST_DIR"));
    capl::dataset::read_dataset(&path).unwrap()
}

fn normal_of(ds: &capl::dataset::Dataset, k: usize) -> Vec<f64> {
    ds.demonstrations[k]
        .annotations()
        .iter()
        .find_map(|a| a.truth.get("plane_normal"))
        .unwrap()
        .clone()
}

fn angle_deg(a: &[f64; 3], b: &[f64]) -> f64 {
    let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
    let nb: f64 = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    (dot.abs() / nb).min(1.0).acos().to_degrees()
}

/// §7.1 demonstrations on three tables, `samples` at 100 Hz each, the tool turned about its
/// axis by `turn_deg`, the demonstrator's tilt wandering by `wander_deg`.
fn tables(seed: u64, turn_deg: f64, wander_deg: f64, samples: usize) -> capl::dataset::Dataset {
    let robot = pipeline::robots::lwr4().unwrap();
    HumanDemos71 {
        seed,
        count: 3,
        samples,
        tool_turn: turn_deg.to_radians(),
        alignment_error: wander_deg.to_radians(),
        ..HumanDemos71::default()
    }
    .generate(&robot.chain)
    .unwrap()
}

#[test]
fn turning_the_tool_identifies_all_three_rows() {
    let robot = pipeline::robots::lwr4().unwrap();
    // The more the tilt wanders, the longer the turning must go on for the tilt rows to stand
    // out of the wander.
    for (seed, wander, samples) in [(3u64, 0.5, 1000), (11, 1.0, 1000), (13, 2.0, 2000)] {
        let ds = tables(seed, 30.0, wander, samples);
        let demos = demo_mats(&ds, &robot.chain).unwrap();
        let learned =
            pipeline::learn(&robot.info, &robot.chain, &demos, &LearnConfig::default()).unwrap();
        for (k, (d, (name, diag))) in demos.iter().zip(&learned.diagnoses).enumerate() {
            let n = normal_of(&ds, k);
            assert_eq!(diag.s, 3, "seed {seed}, {name}: {diag}");
            assert_eq!(diag.identities, 2, "seed {seed}, {name}: {diag}");
            let p = diag.planar.as_ref().unwrap();
            assert!(p.tilt_identified(), "seed {seed}, {name}: {diag}");
            assert!(
                angle_deg(&p.position, &n) < 1.0,
                "seed {seed}, {name}: {diag}"
            );
            let model = ConstraintModel::fit(
                PlanarSurface::without_task(robot.chain.clone()),
                &[d.samples()],
                EstimationOptions::with_constraints(3),
            )
            .unwrap();
            let dist = PlanarNormals::distance_to(model.w_a(), [n[0], n[1], n[2]]).unwrap();
            assert!(
                dist.iter().all(|&v| v < 0.1),
                "seed {seed}, {name}: true rows at {dist:?} from the learnt span"
            );
            let stats = SampleStatistics::from_samples(
                &PlanarSurface::without_task(robot.chain.clone()),
                &d.samples(),
            )
            .unwrap();
            assert_no_identity(name, &model, &stats, &n);
        }
        assert!(
            !learned
                .warnings
                .iter()
                .any(|w| w.contains("not identifiable")),
            "{:?}",
            learned.warnings
        );
    }
}

#[test]
fn a_fixed_yaw_gives_the_height_row_and_says_the_tilt_is_not_identifiable() {
    let robot = pipeline::robots::lwr4().unwrap();
    for (seed, wander) in [(5u64, 0.5), (17, 1.0), (19, 2.0)] {
        let ds = tables(seed, 0.0, wander, 1000);
        let demos = demo_mats(&ds, &robot.chain).unwrap();
        let learned =
            pipeline::learn(&robot.info, &robot.chain, &demos, &LearnConfig::default()).unwrap();
        let mut unidentified = 0;
        for (k, (d, (name, diag))) in demos.iter().zip(&learned.diagnoses).enumerate() {
            let n = normal_of(&ds, k);
            let p = diag.planar.as_ref().unwrap();
            assert!(
                angle_deg(&p.position, &n) < 1.0,
                "seed {seed}, {name}: {diag}"
            );
            assert!(p.position_distance < 0.02, "seed {seed}, {name}: {diag}");
            if !p.tilt_identified() {
                unidentified += 1;
                assert!(
                    diag.to_string()
                        .contains("orientation constraints are not identifiable"),
                    "{diag}"
                );
                assert!(
                    learned
                        .warnings
                        .iter()
                        .any(|w| w.contains(name.as_str()) && w.contains("not identifiable")),
                    "{:?}",
                    learned.warnings
                );
            }
            // Whatever they are, the learnt rows are not identities.
            let model = ConstraintModel::fit(
                PlanarSurface::without_task(robot.chain.clone()),
                &[d.samples()],
                EstimationOptions::with_constraints(3),
            )
            .unwrap();
            let stats = SampleStatistics::from_samples(
                &PlanarSurface::without_task(robot.chain.clone()),
                &d.samples(),
            )
            .unwrap();
            assert_no_identity(name, &model, &stats, &n);
            assert!(!diag.to_string().contains("add regressors"), "{diag}");
        }
        assert!(unidentified >= 1, "seed {seed}: {:?}", learned.diagnoses);
    }
}

#[test]
fn the_shipped_tables_have_no_identity_rows() {
    let robot = pipeline::robots::lwr4().unwrap();
    let ds = shipped("lwr4_wiping_3_tables.mcap");
    let demos = demo_mats(&ds, &robot.chain).unwrap();
    let reg = PlanarSurface::without_task(robot.chain.clone());
    for (k, d) in demos.iter().enumerate() {
        let n = normal_of(&ds, k);
        let model = ConstraintModel::fit(
            reg.clone(),
            &[d.samples()],
            EstimationOptions::with_constraints(3),
        )
        .unwrap();
        let stats = SampleStatistics::from_samples(&reg, &d.samples()).unwrap();
        assert_no_identity(&d.name, &model, &stats, &n);
        let diag = model.diagnosis();
        assert_eq!(diag.identities, 2, "{diag}");
        let p = diag.planar.as_ref().unwrap();
        assert!(angle_deg(&p.position, &n) < 1.0, "{diag}");
    }
}

#[test]
fn the_shipped_turning_tables_identify_their_three_rows() {
    let robot = pipeline::robots::lwr4().unwrap();
    let ds = shipped("lwr4_wiping_turning.mcap");
    let demos = demo_mats(&ds, &robot.chain).unwrap();
    let learned =
        pipeline::learn(&robot.info, &robot.chain, &demos, &LearnConfig::default()).unwrap();
    let reg = PlanarSurface::without_task(robot.chain.clone());
    for (k, (d, (name, diag))) in demos.iter().zip(&learned.diagnoses).enumerate() {
        let n = normal_of(&ds, k);
        assert_eq!(diag.s, 3, "{name}: {diag}");
        let p = diag.planar.as_ref().unwrap();
        assert!(p.tilt_identified(), "{name}: {diag}");
        assert!(angle_deg(&p.position, &n) < 1.0, "{name}: {diag}");
        let model = ConstraintModel::fit(
            reg.clone(),
            &[d.samples()],
            EstimationOptions::with_constraints(3),
        )
        .unwrap();
        let dist = PlanarNormals::distance_to(model.w_a(), [n[0], n[1], n[2]]).unwrap();
        assert!(dist.iter().all(|&v| v < 0.1), "{name}: {dist:?}");
        let stats = SampleStatistics::from_samples(&reg, &d.samples()).unwrap();
        assert_no_identity(name, &model, &stats, &n);
    }
}

/// Data under a surface through the start pose's tool axis `n`: `u = (I - A⁺A) v` for smooth
/// joint velocities `v`, with the surface rows and, when `hold_yaw`, the tool's rotation about
/// `n` held too (a demonstrator who never turns the tool).
fn constrained(
    chain: &SerialChain,
    q0: &[f64],
    hold_yaw: bool,
    seed: u64,
) -> (Mat<f64>, Mat<f64>, Vector3<f64>) {
    let dof = chain.dof();
    let mut d = chain.data();
    chain.tool_features(q0, &mut d).unwrap();
    let n = d.z_t();
    let e1 = n.cross(&Vector3::x()).normalize();
    let e2 = n.cross(&e1);
    let (t_len, dt) = (300, 0.01);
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
        chain.tool_features(q.as_slice(), &mut d).unwrap();
        let j = d.jacobian();
        let rows = if hold_yaw { 4 } else { 3 };
        let a = DMatrix::from_fn(rows, dof, |r, c| {
            let dir = match r {
                0 => return (0..3).map(|i| n[i] * j[(i, c)]).sum(),
                1 => e1,
                2 => e2,
                _ => n,
            };
            (0..3).map(|i| dir[i] * j[(3 + i, c)]).sum()
        });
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
    (qs, us, n)
}

fn chains() -> Vec<(SerialChain, Vec<f64>)> {
    let ur5 = SerialChain::from_urdf_file(
        format!(
            "{}/../../datasets/robots/ur5_like.urdf",
            env!("CARGO_MANIFEST_DIR")
        ),
        "base_link",
        "wiping_tool_tip",
    )
    .unwrap();
    vec![
        (
            pipeline::robots::lwr4().unwrap().chain,
            vec![0.1, 0.6, -0.2, -1.3, 0.3, 1.1, 0.2],
        ),
        (
            pipeline::robots::iiwa7().unwrap().chain,
            vec![-0.2, 0.7, 0.1, -1.2, -0.2, 1.0, 0.4],
        ),
        (ur5, vec![0.3, -1.2, 1.4, -1.7, -1.5, 0.2]),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: capl_test_support::fuzz_cases(12),
        ..ProptestConfig::default()
    })]

    /// Over chains, start poses (so surfaces and tool yaws) and whether the yaw is held, no
    /// learnt row is an identity of the regressors.
    #[test]
    fn no_learnt_row_is_an_identity(
        which in 0usize..3,
        offsets in prop::collection::vec(-0.3f64..0.3, 7),
        hold_yaw in any::<bool>(),
        seed in 1u64..1_000_000,
    ) {
        let (chain, q0) = chains().swap_remove(which);
        let q0: Vec<f64> = q0.iter().zip(&offsets).map(|(q, o)| q + o).collect();
        let (q, u, n) = constrained(&chain, &q0, hold_yaw, seed);
        let samples = Samples::new(q.as_ref(), u.as_ref()).unwrap();
        let reg = PlanarSurface::without_task(chain.clone());
        let model = ConstraintModel::fit(
            reg.clone(),
            &[samples],
            EstimationOptions::with_constraints(3),
        )
        .unwrap();
        let stats = SampleStatistics::from_samples(&reg, &samples).unwrap();
        assert_no_identity("case", &model, &stats, n.as_slice());
        prop_assert!(model.diagnosis().identities >= 1, "{}", model.diagnosis());
        if !hold_yaw {
            // The tool turns freely: the table's rows are recovered.
            let dist = PlanarNormals::distance_to(model.w_a(), [n.x, n.y, n.z]).unwrap();
            prop_assert!(dist.iter().all(|&v| v < 0.05), "{dist:?}: {}", model.diagnosis());
        }
    }
}

/// J2 (and J) of a table learnt alone change continuously with the data: two recordings of one
/// table that differ only in measurement noise give J2 within 20 % of each other. (An identity
/// row, normalised at each state, would turn its noise into an arbitrary constrained direction.)
#[test]
fn j2_is_stable_between_recordings_of_one_table() {
    let robot = pipeline::robots::lwr4().unwrap();
    for (seed, turn) in [(21u64, 0.0), (22, 30.0)] {
        let ds = HumanDemos71 {
            seed,
            count: 1,
            samples: 1000,
            tool_turn: f64::to_radians(turn),
            ..HumanDemos71::default()
        }
        .generate(&robot.chain)
        .unwrap();
        let mats = demo_mats(&ds, &robot.chain).unwrap();
        let (q, u) = (mats[0].q().to_owned(), mats[0].u().to_owned());
        let mut j2 = Vec::new();
        for copy in 0..3u64 {
            let mut rng = (seed << 8) ^ ((copy + 1) * 0x9e37_79b9);
            let mut noise = || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let u = Mat::from_fn(u.nrows(), u.ncols(), |i, t| u[(i, t)] + 1e-3 * noise());
            let demo = DemoMats::new("copy", Samples::new(q.as_ref(), u.as_ref()).unwrap());
            let learned =
                pipeline::learn(&robot.info, &robot.chain, &[demo], &LearnConfig::default())
                    .unwrap();
            j2.push(learned.model.training.demonstrations[0].j2);
        }
        let (lo, hi) = j2
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi / lo < 1.2, "seed {seed}, turn {turn}°: J2 {j2:?}");
    }
}

/// Statistics without the identity count (files written before it was kept) still learn, and
/// the diagnosis says that nothing was left out: here the identity rows come back.
#[test]
fn statistics_without_an_identity_count_say_so() {
    let robot = pipeline::robots::lwr4().unwrap();
    let ds = shipped("lwr4_wiping_3_tables.mcap");
    let demos = demo_mats(&ds, &robot.chain).unwrap();
    let reg = PlanarSurface::without_task(robot.chain.clone());
    let stats = SampleStatistics::from_samples(&reg, &demos[0].samples()).unwrap();
    let opts = EstimationOptions::with_constraints(3);
    let probed = ConstraintModel::from_statistics(reg.clone(), &stats, opts).unwrap();
    assert!(!probed.diagnosis().identities_unknown);
    assert_eq!(probed.diagnosis().identities, 2);
    let mut parts = stats.to_parts();
    parts.identities = None;
    let old = SampleStatistics::from_parts(parts).unwrap();
    let model = ConstraintModel::from_statistics(reg, &old, opts).unwrap();
    let diag = model.diagnosis();
    assert!(diag.identities_unknown && diag.identities == 0, "{diag}");
    assert!(
        diag.to_string()
            .contains("no count of the regressors' identities"),
        "{diag}"
    );
    // Without the count the identity rows return: one responds to arbitrary motion far less
    // than any true row does (0.17 or more).
    let weakest = diag.strengths[..3]
        .iter()
        .map(|r| r.random)
        .fold(f64::INFINITY, f64::min);
    assert!(weakest < 0.05, "{diag}");
}

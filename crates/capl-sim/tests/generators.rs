//! The generators: every sample satisfies its constraint (noiseless: `A u = b` to 1e-9), the
//! same seed gives bit-identical datasets, and the ground truth is where it is documented.

use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::Vector3;
use capl_sim::{HumanDemos71, Iiwa62, particle, unsegmented_stream};

fn robot(file: &str, base: &str) -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/{file}",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, base, "wiping_tool_tip").unwrap()
}

fn lwr() -> SerialChain {
    robot("kuka_lwr4plus.urdf", "lwr_link_0")
}

fn iiwa() -> SerialChain {
    robot("kuka_iiwa7_r800.urdf", "iiwa_link_0")
}

/// `‖A u - b‖` with the true table constraint (`n` into the table, point `c`, depth δ,
/// alignment gain k_p) at sample `t`, and the task error `e`.
fn table_residual(
    chain: &SerialChain,
    q: &[f64],
    u: &[f64],
    n_out: &Vector3<f64>,
    c: &Vector3<f64>,
    depth: f64,
    k_p: f64,
) -> (f64, f64) {
    let mut d = chain.data();
    chain.tool_features(q, &mut d).unwrap();
    let n = -n_out;
    let target = c + n * depth;
    let jt = d.tool_jacobian();
    let e = [
        n.dot(&(d.tool_position() - target)),
        n.dot(&d.x_t()),
        n.dot(&d.y_t()),
    ];
    let mut r = 0.0;
    for i in 0..3 {
        let au: f64 = (0..7)
            .map(|j| (0..3).map(|k| n[k] * jt[(3 * i + k, j)]).sum::<f64>() * u[j])
            .sum();
        r += (au + k_p * e[i]).powi(2);
    }
    (r.sqrt(), e.iter().map(|v| v * v).sum::<f64>().sqrt())
}

#[test]
fn particle_moves_on_its_planes() {
    let ds = particle().unwrap();
    assert_eq!(ds.demonstrations.len(), 2);
    for demo in &ds.demonstrations {
        assert_eq!(demo.len(), 500);
        let n = &demo.annotations()[0].truth["plane_normal"];
        for t in 0..demo.len() {
            let (q, u) = (&demo.q()[3 * t..3 * t + 3], &demo.u()[3 * t..3 * t + 3]);
            let nu: f64 = (0..3).map(|i| n[i] * u[i]).sum();
            let r: f64 = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(nu.abs() < 1e-12 && (r - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn noiseless_lwr_demonstrations_satisfy_their_constraint() {
    let chain = lwr();
    let cfg = HumanDemos71 {
        count: 3,
        samples: 300,
        ..HumanDemos71::default()
    }
    .noiseless();
    let ds = cfg.generate(&chain).unwrap();
    assert_eq!(ds.demonstrations.len(), 3);
    for demo in &ds.demonstrations {
        let truth = &demo.annotations()[0].truth;
        let n = Vector3::from_column_slice(&truth["plane_normal"]);
        let c = Vector3::from_column_slice(&truth["plane_point"]);
        // Tilt within ±30° in roll and pitch.
        for a in &truth["roll_pitch"] {
            assert!(a.abs() <= 30f64.to_radians() + 1e-12);
        }
        let mut worst = 0.0f64;
        let mut worst_e = 0.0f64;
        for t in 0..demo.len() {
            let (q, u) = (&demo.q()[7 * t..7 * t + 7], &demo.u()[7 * t..7 * t + 7]);
            let (r, e) = table_residual(&chain, q, u, &n, &c, cfg.press_depth, cfg.k_p);
            worst = worst.max(r);
            worst_e = worst_e.max(e);
        }
        assert!(worst < 1e-9, "{}: ‖A u - b‖ = {worst:e}", demo.name());
        assert!(
            worst_e < 1e-3,
            "{}: the tool left the table ({worst_e:e})",
            demo.name()
        );
        // A pressed sponge: the sensor sees a force along the tool axis of about k δ.
        let w = demo.wrench().unwrap();
        let fz = w.data[6 * 150 + 2];
        assert!((fz + 6.0).abs() < 1.5, "f_z = {fz} N");
    }
}

#[test]
fn noisy_lwr_demonstrations_stay_near_their_constraint() {
    let chain = lwr();
    let cfg = HumanDemos71 {
        count: 2,
        samples: 400,
        ..HumanDemos71::default()
    };
    let ds = cfg.generate(&chain).unwrap();
    for demo in &ds.demonstrations {
        let truth = &demo.annotations()[0].truth;
        let n = Vector3::from_column_slice(&truth["plane_normal"]);
        let c = Vector3::from_column_slice(&truth["plane_point"]);
        let mut sq = 0.0;
        for t in 0..demo.len() {
            let (q, u) = (&demo.q()[7 * t..7 * t + 7], &demo.u()[7 * t..7 * t + 7]);
            // k_p = 0: the residual of A u = 0, the b = 0 model of §4.1 a learner would use.
            sq += table_residual(&chain, q, u, &n, &c, cfg.press_depth, 0.0)
                .0
                .powi(2);
        }
        // Measurement noise (5e-4 rad/s) and the drifting alignment errors (1°, rates of a
        // few mrad/s): small but not zero.
        let rms = (sq / demo.len() as f64).sqrt();
        assert!(
            rms > 1e-4 && rms < 2e-2,
            "{}: RMS ‖A u‖ = {rms:e}",
            demo.name()
        );
    }
}

#[test]
fn same_seed_same_bits_other_seed_other_data() {
    let chain = lwr();
    let cfg = HumanDemos71 {
        count: 2,
        samples: 100,
        ..HumanDemos71::default()
    };
    let a = cfg.generate(&chain).unwrap();
    let b = cfg.generate(&chain).unwrap();
    assert_eq!(a, b);
    let c = HumanDemos71 { seed: 7, ..cfg }.generate(&chain).unwrap();
    assert_ne!(a.demonstrations[0].q(), c.demonstrations[0].q());
    let i1 = Iiwa62::default().generate(&iiwa()).unwrap();
    let i2 = Iiwa62::default().generate(&iiwa()).unwrap();
    assert_eq!(i1, i2);
}

#[test]
fn iiwa_demonstration_follows_the_paper_set_up() {
    let chain = iiwa();
    let clean = Iiwa62 {
        noise_fraction: 0.0,
        measurement_noise: 0.0,
        ..Iiwa62::default()
    }
    .generate(&chain)
    .unwrap();
    let demo = &clean.demonstrations[0];
    assert_eq!(demo.len(), 150);
    let truth = &demo.annotations()[0].truth;
    // The tool axis at the start is the table normal (aligned and in contact).
    let n = Vector3::from_column_slice(&truth["plane_normal"]);
    let p = Vector3::from_column_slice(&truth["plane_point"]);
    let mut worst = 0.0f64;
    for t in 0..demo.len() {
        let (q, u) = (&demo.q()[7 * t..7 * t + 7], &demo.u()[7 * t..7 * t + 7]);
        // The generator's n is along z_T (into the table): pass -n as the outward normal.
        worst = worst.max(table_residual(&chain, q, u, &(-n), &p, 0.0, 5.0).0);
    }
    assert!(worst < 1e-9, "noiseless §6.2: ‖A u - b‖ = {worst:e}");
    assert_eq!(truth["pi"].len(), 7 * 150);
    assert_eq!(truth["kappa_world"].len(), 3 * 150);
    // With the paper's noise the actions differ from the clean ones by about 5 % of the
    // velocity limits in the null space.
    let noisy = Iiwa62::default().generate(&chain).unwrap();
    let du: f64 = noisy.demonstrations[0]
        .u()
        .iter()
        .zip(demo.u())
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / 150.0;
    assert!(du > 1e-3 && du < 0.2, "mean ‖Δu‖² = {du}");
}

#[test]
fn stream_keeps_the_true_boundaries() {
    let chain = lwr();
    let ds = HumanDemos71 {
        count: 3,
        samples: 200,
        ..HumanDemos71::default()
    }
    .generate(&chain)
    .unwrap();
    let stream = unsegmented_stream(&ds, 1.0, 2.0, 3).unwrap();
    let s = &stream.demonstrations[0];
    // 3 x 200 samples + 2 transitions of (1 + 2) s at 100 Hz.
    assert_eq!(s.len(), 600 + 2 * 300);
    let labels: Vec<&str> = s.annotations().iter().map(|a| a.label.as_str()).collect();
    assert_eq!(
        labels,
        ["table 1", "transition", "table 2", "transition", "table 3"]
    );
    // Table 2 starts right after the first transition, at sample 500 (5.0 s).
    let t2 = &s.annotations()[2];
    assert!((t2.start_s - 5.0).abs() < 1e-9 && t2.truth.contains_key("plane_normal"));
    // The stream's samples of table 2 are the demonstration's.
    assert_eq!(&s.q()[7 * 500..7 * 700], ds.demonstrations[1].q());
}

#[test]
fn lwr_demonstrations_wipe_circles_of_their_radius() {
    let chain = lwr();
    let ds = HumanDemos71 {
        count: 3,
        samples: 1200,
        ..HumanDemos71::default()
    }
    .generate(&chain)
    .unwrap();
    let mut d = chain.data();
    for demo in &ds.demonstrations {
        let truth = &demo.annotations()[0].truth;
        let c = Vector3::from_column_slice(&truth["circle_centre"]);
        let n = Vector3::from_column_slice(&truth["plane_normal"]);
        let rho = truth["circle_radius"][0];
        let (mut dist, mut angle, mut prev) = (Vec::new(), 0.0, None::<Vector3<f64>>);
        for t in 0..demo.len() {
            chain
                .tool_features(&demo.q()[7 * t..7 * t + 7], &mut d)
                .unwrap();
            let mut r = d.tool_position() - c;
            r -= n * n.dot(&r);
            dist.push(r.norm());
            if let Some(p) = prev {
                angle += p.cross(&r).dot(&n).atan2(p.dot(&r));
            }
            prev = Some(r);
        }
        let mean = dist.iter().sum::<f64>() / dist.len() as f64;
        // Within the ±5 mm radius drift of the nominal radius, and at least two full circles
        // in 12 s (one per about 4 s).
        assert!(
            (mean - rho).abs() < 0.008,
            "{}: mean radius {mean} vs {rho}",
            demo.name()
        );
        let turns = angle.abs() / std::f64::consts::TAU;
        assert!(turns > 2.0, "{}: {turns} turns", demo.name());
    }
}

/// The §7.1 defaults are one spot per table: centres within `centre_spread` of the nominal
/// centre, radii in `radius_range`; the demonstrator's radius wander is corrected (it returns
/// to the table's radius), while the periodic stress case drifts by design.
#[test]
fn human_demos_wipe_one_spot_per_table_and_correct_the_radius() {
    use capl_sim::RadiusDrift;
    let chain = lwr();
    for seed in [3, 71] {
        let cfg = HumanDemos71 {
            seed,
            count: 6,
            samples: 1200,
            ..HumanDemos71::default()
        };
        let ds = cfg.generate(&chain).unwrap();
        let mut d = chain.data();
        for demo in &ds.demonstrations {
            let truth = &demo.annotations()[0].truth;
            let c = &truth["circle_centre"];
            let nominal = [0.45, 0.0, cfg.centre_height];
            for j in 0..3 {
                assert!(
                    (c[j] - nominal[j]).abs() <= cfg.centre_spread[j] + 1e-12,
                    "{c:?}"
                );
            }
            let r0 = truth["circle_radius"][0];
            assert!((cfg.radius_range[0]..=cfg.radius_range[1]).contains(&r0));
            // Distance of the tool from the centre in the table plane: it wanders around the
            // table's radius (a mean-reverting wander of about 5 mm, 0.5 s) and comes back, so
            // over 12 s its mean stays within 5 mm of the radius (the mean's spread is about
            // 1.4 mm) and its spread is a few millimetres.
            let n = Vector3::new(
                truth["plane_normal"][0],
                truth["plane_normal"][1],
                truth["plane_normal"][2],
            );
            let centre = Vector3::new(c[0], c[1], c[2]);
            let dev: Vec<f64> = (0..demo.len())
                .map(|t| {
                    chain
                        .forward_kinematics(&demo.q()[7 * t..7 * t + 7], &mut d)
                        .unwrap();
                    let mut v = d.tool_position() - centre;
                    v -= n * n.dot(&v);
                    v.norm() - r0
                })
                .collect();
            let mean = dev.iter().sum::<f64>() / dev.len() as f64;
            let sd =
                (dev.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / dev.len() as f64).sqrt();
            assert!(
                mean.abs() < 0.005,
                "{}: mean radius error {mean}",
                demo.name()
            );
            assert!(
                (0.001..0.012).contains(&sd),
                "{}: radius spread {sd}",
                demo.name()
            );
        }
        let periodic = HumanDemos71 {
            radius_drift: RadiusDrift::Periodic,
            ..cfg
        }
        .generate(&chain)
        .unwrap();
        assert_ne!(periodic.demonstrations[0].q(), ds.demonstrations[0].q());
    }
}

/// The tool's yaw (angle of `x_T` about the table normal) over a demonstration, unwrapped.
fn yaw_range(chain: &SerialChain, demo: &capl_dataset::Demonstration) -> f64 {
    let n = Vector3::from_column_slice(&demo.annotations()[0].truth["plane_normal"]);
    let mut d = chain.data();
    chain.tool_features(&demo.q()[..7], &mut d).unwrap();
    let e1 = (d.x_t() - n * n.dot(&d.x_t())).normalize();
    let e2 = n.cross(&e1);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for t in 0..demo.len() {
        chain
            .tool_features(&demo.q()[7 * t..7 * t + 7], &mut d)
            .unwrap();
        let x = d.x_t();
        let yaw = e2.dot(&x).atan2(e1.dot(&x));
        lo = lo.min(yaw);
        hi = hi.max(yaw);
    }
    hi - lo
}

#[test]
fn a_turning_tool_turns_about_its_axis_and_stays_on_the_table() {
    let chain = lwr();
    for seed in [2u64, 9] {
        let base = HumanDemos71 {
            seed,
            count: 2,
            samples: 600,
            ..HumanDemos71::default()
        };
        let turning = HumanDemos71 {
            tool_turn: 30f64.to_radians(),
            ..base
        };
        let still = base.generate(&chain).unwrap();
        let ds = turning.noiseless().generate(&chain).unwrap();
        for (demo, fixed) in ds.demonstrations.iter().zip(&still.demonstrations) {
            // Peak to peak about twice the amplitude (6 s = two periods of 3 s), where the
            // demonstrator who does not turn the tool only follows the posture drift.
            let range = yaw_range(&chain, demo).to_degrees();
            let fixed_range = yaw_range(&chain, fixed).to_degrees();
            assert!(
                range > 45.0 && range < 75.0,
                "seed {seed}: yaw range {range}°"
            );
            assert!(fixed_range < 0.5 * range, "{fixed_range}° vs {range}°");
            // The turn is a task below the surface constraint: the table still holds.
            let truth = &demo.annotations()[0].truth;
            let n = Vector3::from_column_slice(&truth["plane_normal"]);
            let c = Vector3::from_column_slice(&truth["plane_point"]);
            for t in 0..demo.len() {
                let (q, u) = (&demo.q()[7 * t..7 * t + 7], &demo.u()[7 * t..7 * t + 7]);
                let (r, _) = table_residual(&chain, q, u, &n, &c, turning.press_depth, turning.k_p);
                assert!(r < 1e-9, "seed {seed}, sample {t}: ‖A u - b‖ = {r:e}");
            }
        }
    }
}

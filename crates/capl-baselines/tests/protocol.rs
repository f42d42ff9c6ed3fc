//! The 2-D comparison protocol generates what its specification says.

use capl_baselines::{Protocol2d, add_noise, policy_2d};

#[test]
fn trajectories_follow_the_specification() {
    for with_task in [false, true] {
        let p = Protocol2d {
            with_task,
            ..Protocol2d::default()
        };
        let data = p.generate(7).unwrap();
        assert_eq!(data.len(), 50);
        let mut angles = Vec::new();
        for t in &data {
            assert_eq!(t.x.len(), 100);
            let norm = (t.a[0] * t.a[0] + t.a[1] * t.a[1]).sqrt();
            assert!((norm - 1.0).abs() < 1e-15);
            angles.push(t.a[1].atan2(t.a[0]));
            if with_task {
                assert!(t.b.abs() <= 0.3);
            } else {
                assert_eq!(t.b, 0.0);
            }
            assert!(t.x[0].iter().all(|v| v.abs() <= 1.0));
            for k in 0..100 {
                // A u = b, and the null-space part is N π.
                let u = t.u[k];
                assert!((t.a[0] * u[0] + t.a[1] * u[1] - t.b).abs() < 1e-14);
                let pi = policy_2d(t.x[k]);
                assert_eq!(pi, t.pi[k]);
                let n = t.projector();
                let ns = [n[0] * pi[0] + n[1] * pi[1], n[2] * pi[0] + n[3] * pi[1]];
                let ts = [t.a[0] * t.b, t.a[1] * t.b];
                assert!((ns[0] + ts[0] - u[0]).abs() < 1e-14);
                assert!((ns[1] + ts[1] - u[1]).abs() < 1e-14);
                if k + 1 < 100 {
                    // Euler at 50 Hz.
                    assert!((t.x[k + 1][0] - t.x[k][0] - 0.02 * u[0]).abs() < 1e-15);
                }
            }
        }
        // t₀ covers the circle: every quadrant is drawn.
        for q in 0..4 {
            let lo = -std::f64::consts::PI + q as f64 * std::f64::consts::FRAC_PI_2;
            assert!(
                angles
                    .iter()
                    .any(|a| *a >= lo && *a < lo + std::f64::consts::FRAC_PI_2)
            );
        }
    }
}

#[test]
fn policy_is_the_polar_field() {
    // ṙ = r(-0.5 - r²), θ̇ = 1 at r = 0.5, θ = 0.3.
    let (r, th) = (0.5f64, 0.3f64);
    let x = [r * th.cos(), r * th.sin()];
    let v = policy_2d(x);
    let rdot = (x[0] * v[0] + x[1] * v[1]) / r;
    let thdot = (x[0] * v[1] - x[1] * v[0]) / (r * r);
    assert!((rdot - r * (-0.5 - r * r)).abs() < 1e-14);
    assert!((thdot - 1.0).abs() < 1e-14);
}

#[test]
fn noise_has_the_requested_snr() {
    let data = Protocol2d::default().generate(3).unwrap();
    let mut snr = 50.0;
    while snr >= 10.0 {
        let (noisy, measured) = add_noise(&data, snr, 11).unwrap();
        assert!(
            (measured - snr).abs() < 0.5,
            "asked {snr} dB, measured {measured} dB"
        );
        // Measured independently from the data: signal power over the power of the difference.
        let (mut ps, mut pn) = (0.0, 0.0);
        for (a, b) in data.iter().zip(&noisy) {
            for (u, v) in a.u.iter().zip(&b.u) {
                ps += u[0] * u[0] + u[1] * u[1];
                pn += (u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2);
            }
        }
        let independent = 10.0 * (ps / pn).log10();
        assert!((independent - snr).abs() < 0.5, "{independent} vs {snr}");
        snr -= 2.0;
    }
    assert!(add_noise(&data, f64::NAN, 1).is_err());
    assert!(
        Protocol2d {
            samples: 0,
            ..Protocol2d::default()
        }
        .generate(1)
        .is_err()
    );
}

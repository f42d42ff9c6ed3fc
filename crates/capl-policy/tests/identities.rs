//! Property tests of the identities the planar-task policy relies on, for random joint states,
//! table constraints and parameters on the KUKA iiwa7:
//!
//! * `T E = I` for the square `T = [Â; J^z; J^η]` (eq 35, 3 + 2 + 2 rows on 7 joints);
//! * `N π = π` (`Â π = 0`) for `π` of eq 38, under the constraint it was evaluated with;
//! * Lemma 1: `J = J1 + J2` with the constraint's orthonormal rows (Note 1).

use capl_constraint::{ConstraintModel, PlanarSurface, Samples};
use capl_kinematics::SerialChain;
use capl_linalg::faer::Mat;
use capl_linalg::{DampingSchedule, RankTolerance};
use capl_policy::{KappaBasis, PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame, costs};
use proptest::prelude::*;

fn iiwa() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_iiwa7_r800.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "iiwa_link_0", "wiping_tool_tip").unwrap()
}

const Q0: [f64; 7] = [0.1, 0.6, -0.2, -1.3, 0.3, 1.1, 0.2];

/// The table constraint `A = blockdiag(nᵀ) J_T` (eq 31) for the normal `n`.
fn table(chain: &SerialChain, n: [f64; 3]) -> ConstraintModel<PlanarSurface> {
    let w_a = Mat::from_fn(3, 9, |i, j| if j / 3 == i { n[j % 3] } else { 0.0 });
    ConstraintModel::from_parameters(
        PlanarSurface::without_task(chain.clone()),
        w_a,
        Mat::zeros(3, 0),
        RankTolerance::Relative(1e-10),
    )
    .unwrap()
}

/// A policy with parameters `w` (cubic κ, η = joints 1 and 7, undamped so `E = T⁻¹`).
fn policy(chain: &SerialChain, w: &[f64]) -> PlanarTaskPolicy {
    let features = PlanarTaskFeatures::new(
        chain.clone(),
        PlaneFrame::default(),
        KappaBasis::Cubic,
        &[0, 6],
    )
    .unwrap()
    .with_origin([0.5, 0.0, 0.4])
    .with_damping(DampingSchedule::NONE);
    PlanarTaskPolicy::from_parameters(features, w.to_vec()).unwrap()
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

prop_compose! {
    /// A joint state near the wiping pose, a table normal within about 40° of the tool axis'
    /// opposite (so `T` is well conditioned), and parameters of the 26-entry model.
    fn case()(
        dq in prop::array::uniform7(-0.4f64..0.4),
        tilt in prop::array::uniform2(-0.7f64..0.7),
        w in prop::collection::vec(-2.0f64..2.0, 26),
    ) -> ([f64; 7], [f64; 3], Vec<f64>) {
        let chain = iiwa();
        let q: [f64; 7] = std::array::from_fn(|i| Q0[i] + dq[i]);
        let mut d = chain.data();
        chain.tool_features(&q, &mut d).unwrap();
        let z = d.z_t();
        let n = unit([z.x + tilt[0], z.y + tilt[1], z.z]);
        (q, n, w)
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn t_e_is_identity_and_pi_lies_in_the_null_space((q, n, w) in case()) {
        let chain = iiwa();
        let c = table(&chain, n);
        let p = policy(&chain, &w);
        let mut ws = p.workspace(&c);
        let mut pi = vec![0.0; 7];
        p.evaluate(&c, &mut ws, &q, &mut pi).unwrap();
        let r = ws.constraint().rank();
        prop_assert_eq!(r, 3);
        let a = &ws.constraint().a_orthonormal()[..3 * 7];
        let js = ws.features().j_s();
        let (eb, es) = (ws.inverse().e_b(), ws.inverse().e_s());
        // T = [Â; J_s] (7 x 7, rows), E = [E_b E_s] (7 x 7, E_b n x 3, E_s n x 4 row-major).
        let t_row = |i: usize| if i < 3 { &a[i * 7..i * 7 + 7] } else { &js[(i - 3) * 7..(i - 2) * 7] };
        let e = |row: usize, col: usize| if col < 3 { eb[row * 3 + col] } else { es[row * 4 + col - 3] };
        let mut worst: f64 = 0.0;
        for i in 0..7 {
            let ti = t_row(i);
            for j in 0..7 {
                let v: f64 = (0..7).map(|k| ti[k] * e(k, j)).sum();
                worst = worst.max((v - if i == j { 1.0 } else { 0.0 }).abs());
            }
        }
        let scale = 1.0 + es.iter().chain(eb).fold(0.0f64, |m, v| m.max(v.abs()));
        prop_assert!(worst < 1e-9 * scale, "T E - I = {worst}");
        // N π = π: Â π = 0 (eq 38, b = 0).
        let norm = pi.iter().map(|v| v * v).sum::<f64>().sqrt();
        for row in a.chunks_exact(7) {
            let ap: f64 = row.iter().zip(&pi).map(|(x, y)| x * y).sum();
            prop_assert!(ap.abs() <= 1e-10 * (1.0 + norm), "Â π = {ap}, |π| = {norm}");
        }
    }

    #[test]
    fn lemma1_costs_add_up((q, n, w) in case(), u in prop::collection::vec(-1.0f64..1.0, 7 * 5), dq in prop::collection::vec(-0.05f64..0.05, 7 * 5)) {
        let chain = iiwa();
        let c = table(&chain, n);
        let p = policy(&chain, &w);
        let x = Mat::from_fn(7, 5, |i, k| q[i] + dq[7 * k + i]);
        let um = Mat::from_fn(7, 5, |i, k| u[7 * k + i]);
        let s = Samples::new(x.as_ref(), um.as_ref()).unwrap();
        let k = costs(&c, &p.under(&c).unwrap(), &s).unwrap();
        prop_assert!(k.j1 >= 0.0 && k.j2 >= 0.0);
        prop_assert!((k.j - (k.j1 + k.j2)).abs() <= 1e-9 * (1.0 + k.j), "J {} J1 {} J2 {}", k.j, k.j1, k.j2);
        // The bound policy's own costs (one constraint evaluation per sample): the same bits.
        let own = p.under(&c).unwrap().costs(&s).unwrap();
        prop_assert_eq!([own.j, own.j1, own.j2].map(f64::to_bits), [k.j, k.j1, k.j2].map(f64::to_bits));
    }
}

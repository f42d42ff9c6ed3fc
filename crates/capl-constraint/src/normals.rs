//! The surface normals a learnt planar-surface constraint implies (eq 29).
//!
//! A flat surface with unit normal `n` puts three rows on `J_T = [J_p; J_x; J_y]`:
//! `[n 0 0]` (the tool point stays at its height), `[0 n 0]` and `[0 0 n]` (the tool's
//! in-plane axes stay in the plane: no tilt). A learnt `w_A` holds some basis of its row space,
//! mixed by any invertible `s x s` matrix, so the normals are read from the row space's
//! orthogonal projector `P = W⁺ W`: the position normal `n_p` maximises `[n 0 0] P [n 0 0]ᵀ`
//! (the top eigenvector of `P`'s position block), the tilt normal `n_t` maximises
//! `[0 n 0] P [0 n 0]ᵀ + [0 0 n] P [0 0 n]ᵀ`; each structured row's distance from the learnt
//! span is `√(1 - rᵀ P r)` for the unit row `r`.

use capl_linalg::faer::{Mat, Side};

use crate::error::{ConstraintError, Result};

/// The span distance of a unit structured row below which it counts as held by the learnt
/// constraint (≈ 6° between the row and the learnt row space): the tilt rows are then
/// identified by the data. It is a statement about the model's structure, not a scale of the
/// data: every distance is relative to a unit row.
pub const PLANAR_ROW_TOLERANCE: f64 = 0.1;

/// What a learnt planar-surface `w_A` (`s x 9`, over `J_T = [J_p; J_x; J_y]`) says about the
/// surface normal.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarNormals {
    /// The normal read from the position row (`s ≥ 1`), signed with a positive largest entry.
    pub position: [f64; 3],
    /// The distance of the unit row `[n_p 0 0]` from the learnt row space.
    pub position_distance: f64,
    /// The normal read from the tilt rows, signed towards [`position`](Self::position);
    /// `None` when the learnt rows hold no tilt row at all (`s = 1`).
    pub tilt: Option<[f64; 3]>,
    /// The distances of `[0 n_t 0]` and `[0 0 n_t]` from the learnt row space.
    pub tilt_distance: Option<[f64; 2]>,
    /// The angle (rad) between the two normals.
    pub angle: Option<f64>,
    /// The distances of `[0 n_p 0]` and `[0 0 n_p]` (the tilt rows of the position row's
    /// normal) from the learnt row space: how far the learnt rows are from the three rows of
    /// one flat surface.
    pub structured_tilt_distance: [f64; 2],
}

impl PlanarNormals {
    /// The normals of a learnt `w_A` over `J_T` (9 columns, any `s ≥ 1` rows).
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] unless `w_a` has 9 columns and at least one row;
    /// [`ConstraintError::Linalg`] when an eigen-decomposition fails.
    pub fn of(w_a: &Mat<f64>) -> Result<Self> {
        if w_a.ncols() != 9 || w_a.nrows() == 0 {
            return Err(ConstraintError::DimensionMismatch {
                what: "w_A of a planar-surface constraint (s x 9 over J_T = [J_p; J_x; J_y])",
                expected: 9,
                found: if w_a.nrows() == 0 { 0 } else { w_a.ncols() },
            });
        }
        let p = row_projector(w_a)?;
        let block = |a: usize, b: usize| Mat::from_fn(3, 3, |i, j| p[(3 * a + i, 3 * b + j)]);
        let quad = |m: &Mat<f64>, n: &[f64; 3]| -> f64 {
            (0..3)
                .map(|i| (0..3).map(|j| n[i] * m[(i, j)] * n[j]).sum::<f64>())
                .sum()
        };
        let dist = |held: f64| (1.0 - held).max(0.0).sqrt();
        let p_pp = block(0, 0);
        let (position, held_p) = top_eigenvector(&p_pp)?;
        let position = sign_largest_positive(position);
        let tilt_block = Mat::from_fn(3, 3, |i, j| p[(3 + i, 3 + j)] + p[(6 + i, 6 + j)]);
        let structured_tilt_distance = [
            dist(quad(&block(1, 1), &position)),
            dist(quad(&block(2, 2), &position)),
        ];
        let (n_t, held_t) = top_eigenvector(&tilt_block)?;
        let (tilt, tilt_distance, angle) = if held_t > 1e-6 {
            let dot: f64 = n_t.iter().zip(&position).map(|(a, b)| a * b).sum();
            let n_t = if dot < 0.0 { n_t.map(|v| -v) } else { n_t };
            let cos = dot.abs().min(1.0);
            (
                Some(n_t),
                Some([
                    dist(quad(&block(1, 1), &n_t)),
                    dist(quad(&block(2, 2), &n_t)),
                ]),
                Some(cos.acos()),
            )
        } else {
            (None, None, None)
        };
        Ok(Self {
            position,
            position_distance: dist(held_p),
            tilt,
            tilt_distance,
            angle,
            structured_tilt_distance,
        })
    }

    /// Whether the learnt rows hold the two tilt rows of the position row's normal, each
    /// within [`PLANAR_ROW_TOLERANCE`]: the tilt constraints are identified.
    pub fn tilt_identified(&self) -> bool {
        self.structured_tilt_distance
            .iter()
            .all(|&d| d <= PLANAR_ROW_TOLERANCE)
    }

    /// The largest distance of the three rows of a flat surface with normal `n` (unit, any
    /// sign) from the learnt row space of `w_a`: 0 when the learnt constraint holds exactly
    /// that surface's rows (e.g. a demonstration's recorded normal).
    ///
    /// # Errors
    /// As [`of`](Self::of).
    pub fn distance_to(w_a: &Mat<f64>, n: [f64; 3]) -> Result<[f64; 3]> {
        if w_a.ncols() != 9 || w_a.nrows() == 0 {
            return Err(ConstraintError::DimensionMismatch {
                what: "w_A of a planar-surface constraint (s x 9 over J_T = [J_p; J_x; J_y])",
                expected: 9,
                found: if w_a.nrows() == 0 { 0 } else { w_a.ncols() },
            });
        }
        let norm = n.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return Err(ConstraintError::InvalidOption {
                name: "surface normal (its length)",
                value: norm,
                hint: "a finite non-zero vector",
            });
        }
        let n = n.map(|v| v / norm);
        let p = row_projector(w_a)?;
        let mut out = [0.0; 3];
        for (b, o) in out.iter_mut().enumerate() {
            let held: f64 = (0..3)
                .map(|i| {
                    (0..3)
                        .map(|j| n[i] * p[(3 * b + i, 3 * b + j)] * n[j])
                        .sum::<f64>()
                })
                .sum();
            *o = (1.0 - held).max(0.0).sqrt();
        }
        Ok(out)
    }
}

/// The orthogonal projector onto the row space of `w` (`9 x 9`), from an orthonormal basis of
/// its rows (rows below `1e-12` of the largest after orthogonalisation carry no direction).
fn row_projector(w: &Mat<f64>) -> Result<Mat<f64>> {
    let c = w.ncols();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let scale = (0..w.nrows())
        .map(|i| (0..c).map(|j| w[(i, j)].powi(2)).sum::<f64>().sqrt())
        .fold(0.0f64, f64::max);
    for i in 0..w.nrows() {
        let mut v: Vec<f64> = (0..c).map(|j| w[(i, j)]).collect();
        // Two passes of Gram-Schmidt keep the basis orthonormal to rounding.
        for _ in 0..2 {
            for b in &basis {
                let d: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
                v.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-12 * scale && norm.is_finite() {
            basis.push(v.into_iter().map(|x| x / norm).collect());
        }
    }
    Ok(Mat::from_fn(c, c, |i, j| {
        basis.iter().map(|b| b[i] * b[j]).sum()
    }))
}

/// The unit eigenvector of the largest eigenvalue of a symmetric `3 x 3` matrix, and that
/// eigenvalue.
fn top_eigenvector(m: &Mat<f64>) -> Result<([f64; 3], f64)> {
    let sym = Mat::from_fn(3, 3, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
    let evd = sym.self_adjoint_eigen(Side::Lower).map_err(|_| {
        capl_linalg::LinalgError::NoConvergence {
            what: "the eigenvectors of a planar constraint's projector block",
        }
    })?;
    let u = evd.U();
    let s = evd.S();
    let k = (0..3).max_by(|&a, &b| s[a].total_cmp(&s[b])).unwrap_or(2);
    Ok(([u[(0, k)], u[(1, k)], u[(2, k)]], s[k]))
}

fn sign_largest_positive(n: [f64; 3]) -> [f64; 3] {
    let k = (0..3)
        .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
        .unwrap_or(0);
    if n[k] < 0.0 { n.map(|v| -v) } else { n }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.map(|x| x / n)
    }

    fn surface_rows(n: [f64; 3]) -> Mat<f64> {
        Mat::from_fn(3, 9, |r, c| if c / 3 == r { n[c % 3] } else { 0.0 })
    }

    proptest! {
        /// Any mixing of a surface's three rows gives back its normal from both the
        /// position and the tilt rows, at distance 0.
        #[test]
        fn normals_of_mixed_surface_rows(
            n in prop::array::uniform3(-1.0f64..1.0),
            mix in prop::array::uniform9(-1.0f64..1.0),
        ) {
            let norm = n.iter().map(|x| x * x).sum::<f64>().sqrt();
            prop_assume!(norm > 0.1);
            let n = unit(n);
            let m = Mat::from_fn(3, 3, |i, j| mix[3 * i + j] + if i == j { 2.0 } else { 0.0 });
            let w = &m * surface_rows(n);
            let got = PlanarNormals::of(&w).unwrap();
            let cos: f64 = got.position.iter().zip(&n).map(|(a, b)| a * b).sum();
            prop_assert!(cos.abs() > 1.0 - 1e-9);
            prop_assert!(got.angle.unwrap() < 1e-6);
            prop_assert!(got.tilt_identified());
            prop_assert!(got.position_distance < 1e-6);
            let d = PlanarNormals::distance_to(&w, n).unwrap();
            prop_assert!(d.iter().all(|&v| v < 1e-6));
        }
    }

    #[test]
    fn height_row_alone_has_no_tilt_normal() {
        let n = unit([0.1, -0.2, 1.0]);
        let w = Mat::from_fn(1, 9, |_, c| if c < 3 { 3.0 * n[c] } else { 0.0 });
        let got = PlanarNormals::of(&w).unwrap();
        assert!(got.tilt.is_none() && got.angle.is_none());
        assert!(!got.tilt_identified());
        assert!((got.structured_tilt_distance[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_row_outside_the_structure_is_measured() {
        // Height row plus one tilt row and an in-plane rotation row [0 y 0]: the second tilt
        // row is outside (distance 1).
        let n = [0.0, 0.0, 1.0];
        let mut w = Mat::zeros(3, 9);
        w[(0, 2)] = 1.0;
        w[(1, 5)] = 1.0;
        w[(2, 4)] = 1.0; // [0 e2 0]
        let d = PlanarNormals::distance_to(&w, n).unwrap();
        assert!(d[0] < 1e-12 && d[1] < 1e-12 && (d[2] - 1.0).abs() < 1e-12);
        assert!(!PlanarNormals::of(&w).unwrap().tilt_identified());
        assert!(PlanarNormals::of(&Mat::zeros(0, 9)).is_err());
        assert!(PlanarNormals::distance_to(&w, [0.0; 3]).is_err());
    }
}

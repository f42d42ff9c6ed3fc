//! Rigid surfaces with signed distance, closest point and analytic normal.

use capl_kinematics::nalgebra::{Unit, Vector3};

use crate::error::{Result, SimError};

/// The surface point closest to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// The closest point on the surface.
    pub point: Vector3<f64>,
    /// Outward unit normal there (pointing to the side the tool comes from).
    pub normal: Vector3<f64>,
    /// Signed distance of the query point: positive outside (free space), negative inside.
    pub distance: f64,
}

/// A rigid surface the tool can touch.
pub trait Surface: Send + Sync + std::fmt::Debug {
    /// Closest point, outward normal and signed distance of `p`. Never allocates.
    fn closest(&self, p: &Vector3<f64>) -> SurfacePoint;

    /// Short description for reports (`"plane n=[..] d=.."`).
    fn describe(&self) -> String;
}

fn unit(v: [f64; 3], what: &'static str) -> Result<Unit<Vector3<f64>>> {
    let v = Vector3::from(v);
    let norm = v.norm();
    if !(norm.is_finite() && norm > 1e-12) {
        return Err(SimError::InvalidParameter {
            name: what,
            value: norm,
            hint: "a direction must be finite and non-zero",
        });
    }
    Ok(Unit::new_unchecked(v / norm))
}

fn finite3(v: [f64; 3], what: &'static str) -> Result<Vector3<f64>> {
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(SimError::InvalidParameter {
            name: what,
            value: *x,
            hint: "coordinates must be finite",
        });
    }
    Ok(Vector3::from(v))
}

fn positive(v: f64, what: &'static str) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(SimError::InvalidParameter {
            name: what,
            value: v,
            hint: "must be finite and positive",
        })
    }
}

/// The plane `nᵀ(p - p₀) = 0` with outward normal `n` (any pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    point: Vector3<f64>,
    normal: Unit<Vector3<f64>>,
}

impl Plane {
    /// The plane through `point` with outward normal `normal` (normalised).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a zero or non-finite normal or point.
    pub fn new(point: [f64; 3], normal: [f64; 3]) -> Result<Self> {
        Ok(Self {
            point: finite3(point, "plane point")?,
            normal: unit(normal, "plane normal")?,
        })
    }

    /// A point on the plane.
    pub fn point(&self) -> Vector3<f64> {
        self.point
    }

    /// The outward unit normal.
    pub fn normal(&self) -> Vector3<f64> {
        self.normal.into_inner()
    }
}

impl Surface for Plane {
    fn closest(&self, p: &Vector3<f64>) -> SurfacePoint {
        let n = self.normal.into_inner();
        let d = n.dot(&(p - self.point));
        SurfacePoint {
            point: p - n * d,
            normal: n,
            distance: d,
        }
    }

    fn describe(&self) -> String {
        let (n, c) = (self.normal, self.point);
        format!(
            "plane n=[{:.3}, {:.3}, {:.3}] through [{:.3}, {:.3}, {:.3}]",
            n.x, n.y, n.z, c.x, c.y, c.z
        )
    }
}

/// A sphere, touched from outside (`outward`) or from inside (a bowl).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    centre: Vector3<f64>,
    radius: f64,
    inside: bool,
}

impl Sphere {
    /// A sphere of `radius` about `centre`, the tool outside it.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a non-positive radius or non-finite centre.
    pub fn new(centre: [f64; 3], radius: f64) -> Result<Self> {
        Ok(Self {
            centre: finite3(centre, "sphere centre")?,
            radius: positive(radius, "sphere radius")?,
            inside: false,
        })
    }

    /// The same sphere touched from inside (a bowl): free space is inside.
    pub fn from_inside(mut self) -> Self {
        self.inside = true;
        self
    }
}

impl Surface for Sphere {
    fn closest(&self, p: &Vector3<f64>) -> SurfacePoint {
        let r = p - self.centre;
        let norm = r.norm();
        let dir = if norm > 1e-15 { r / norm } else { Vector3::z() };
        let point = self.centre + dir * self.radius;
        let (normal, distance) = if self.inside {
            (-dir, self.radius - norm)
        } else {
            (dir, norm - self.radius)
        };
        SurfacePoint {
            point,
            normal,
            distance,
        }
    }

    fn describe(&self) -> String {
        let c = self.centre;
        format!(
            "sphere centre [{:.3}, {:.3}, {:.3}] radius {:.3}{}",
            c.x,
            c.y,
            c.z,
            self.radius,
            if self.inside { " (inside)" } else { "" }
        )
    }
}

/// An infinite circular cylinder about an axis, touched from outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder {
    point: Vector3<f64>,
    axis: Unit<Vector3<f64>>,
    radius: f64,
}

impl Cylinder {
    /// The cylinder of `radius` about the line through `point` along `axis`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad geometry.
    pub fn new(point: [f64; 3], axis: [f64; 3], radius: f64) -> Result<Self> {
        Ok(Self {
            point: finite3(point, "cylinder axis point")?,
            axis: unit(axis, "cylinder axis")?,
            radius: positive(radius, "cylinder radius")?,
        })
    }
}

impl Surface for Cylinder {
    fn closest(&self, p: &Vector3<f64>) -> SurfacePoint {
        let a = self.axis.into_inner();
        let r = p - self.point;
        let along = a * a.dot(&r);
        let radial = r - along;
        let norm = radial.norm();
        let dir = if norm > 1e-15 {
            radial / norm
        } else {
            a.cross(&Vector3::x())
                .try_normalize(1e-12)
                .unwrap_or(Vector3::y())
        };
        SurfacePoint {
            point: self.point + along + dir * self.radius,
            normal: dir,
            distance: norm - self.radius,
        }
    }

    fn describe(&self) -> String {
        let (c, a) = (self.point, self.axis);
        format!(
            "cylinder through [{:.3}, {:.3}, {:.3}] axis [{:.3}, {:.3}, {:.3}] radius {:.3}",
            c.x, c.y, c.z, a.x, a.y, a.z, self.radius
        )
    }
}

/// A smooth curved panel, like the front of a train (Fig 1): in a local frame with origin
/// `origin`, axes `e_u`, `e_v` along the panel and `n₀ = e_u × e_v` out of it, the surface is the
/// height field
///
/// ```text
/// h(s, t) = -(s² / (2 R_u) + t² / (2 R_v))
/// ```
///
/// (`s`, `t` the local coordinates, radii of curvature `R_u`, `R_v` at the origin; the panel
/// bends away from the tool, convex like a train nose). Normals are analytic:
/// `n ∝ n₀ - h_s e_u - h_t e_v`. The closest point is found by Newton iterations on the
/// foot-point equations from the vertical projection (converges in 2-4 iterations for points
/// within a few centimetres of the panel, as the contact needs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvedPanel {
    origin: Vector3<f64>,
    e_u: Vector3<f64>,
    e_v: Vector3<f64>,
    n0: Vector3<f64>,
    radius_u: f64,
    radius_v: f64,
}

impl CurvedPanel {
    /// A panel through `origin` with outward normal `normal` at the origin, in-panel direction
    /// `u_dir` (made orthogonal to the normal), and radii of curvature `radius_u`, `radius_v`
    /// along `u` and `v`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for bad geometry (parallel normal and `u_dir`,
    /// non-positive radii).
    pub fn new(
        origin: [f64; 3],
        normal: [f64; 3],
        u_dir: [f64; 3],
        radius_u: f64,
        radius_v: f64,
    ) -> Result<Self> {
        let n0 = unit(normal, "panel normal")?.into_inner();
        let u = Vector3::from(u_dir);
        let e_u = unit(
            (u - n0 * n0.dot(&u)).into(),
            "panel u direction (not along the normal)",
        )?
        .into_inner();
        Ok(Self {
            origin: finite3(origin, "panel origin")?,
            e_u,
            e_v: n0.cross(&e_u),
            n0,
            radius_u: positive(radius_u, "panel radius u")?,
            radius_v: positive(radius_v, "panel radius v")?,
        })
    }

    /// The panel the paper's curved-surface validation resembles (Figs 8, 11): in front of a
    /// 7-DoF arm's base at `centre`, facing up-and-back, 0.35 m radius across and 0.6 m along.
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn train_front(centre: [f64; 3]) -> Result<Self> {
        Self::new(centre, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], 0.35, 0.6)
    }

    fn height(&self, s: f64, t: f64) -> (f64, f64, f64) {
        (
            -(s * s / (2.0 * self.radius_u) + t * t / (2.0 * self.radius_v)),
            -s / self.radius_u,
            -t / self.radius_v,
        )
    }
}

impl Surface for CurvedPanel {
    fn closest(&self, p: &Vector3<f64>) -> SurfacePoint {
        let r = p - self.origin;
        let (ps, pt, pz) = (r.dot(&self.e_u), r.dot(&self.e_v), r.dot(&self.n0));
        // Foot point (s, t): minimise (s - ps)² + (t - pt)² + (h(s, t) - pz)².
        let (mut s, mut t) = (ps, pt);
        for _ in 0..8 {
            let (h, hs, ht) = self.height(s, t);
            let (hss, htt) = (-1.0 / self.radius_u, -1.0 / self.radius_v);
            let g1 = (s - ps) + (h - pz) * hs;
            let g2 = (t - pt) + (h - pz) * ht;
            let a11 = 1.0 + hs * hs + (h - pz) * hss;
            let a22 = 1.0 + ht * ht + (h - pz) * htt;
            let a12 = hs * ht;
            let det = a11 * a22 - a12 * a12;
            if det.abs() < 1e-12 {
                break;
            }
            let ds = (a22 * g1 - a12 * g2) / det;
            let dt = (a11 * g2 - a12 * g1) / det;
            s -= ds;
            t -= dt;
            if ds.abs() + dt.abs() < 1e-10 {
                break;
            }
        }
        let (h, hs, ht) = self.height(s, t);
        let point = self.origin + self.e_u * s + self.e_v * t + self.n0 * h;
        let normal = (self.n0 - self.e_u * hs - self.e_v * ht).normalize();
        SurfacePoint {
            point,
            normal,
            distance: normal.dot(&(p - point)),
        }
    }

    fn describe(&self) -> String {
        let (c, n) = (self.origin, self.n0);
        format!(
            "curved panel at [{:.3}, {:.3}, {:.3}] normal [{:.3}, {:.3}, {:.3}] radii {:.2} / {:.2} m",
            c.x, c.y, c.z, n.x, n.y, n.z, self.radius_u, self.radius_v
        )
    }
}

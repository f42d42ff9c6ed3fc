//! The reusable workspace (pinocchio's `Data`) and the kinematics algorithms that fill it.

use nalgebra::{
    Dyn, Isometry3, Matrix3, OMatrix, Rotation3, SVector, U6, U9, UnitQuaternion, Vector3,
};

use crate::chain::{JointKind, SerialChain};
use crate::error::{KinematicsError, Result};

/// `6 x n` matrix (geometric Jacobians).
pub type Matrix6xN = OMatrix<f64, U6, Dyn>;
/// `9 x n` matrix (the tool Jacobian `J_T`, eq 29).
pub type Matrix9xN = OMatrix<f64, U9, Dyn>;

/// Every per-evaluation buffer of a [`SerialChain`], allocated once by [`SerialChain::data`].
///
/// Evaluations ([`SerialChain::forward_kinematics`], [`SerialChain::jacobian`],
/// [`SerialChain::tool_features`]) overwrite it in place and never allocate. Read the results
/// through the accessors.
///
/// # Conventions
/// All quantities are expressed in the chain's **base frame** ("world" below). The geometric
/// Jacobian is *world-aligned* with rows `[v; ω]`: `v` is the linear velocity of the tool-frame
/// origin and `ω` the angular velocity, both in base-frame coordinates (pinocchio's
/// `LOCAL_WORLD_ALIGNED`, KDL's reference point at the tool with base-frame axes).
#[derive(Debug, Clone)]
pub struct ChainData {
    dof: usize,
    /// World rotation / position of each moving link frame (after joint i's motion).
    link_r: Vec<Matrix3<f64>>,
    link_p: Vec<Vector3<f64>>,
    /// World joint axes and joint origins.
    axis: Vec<Vector3<f64>>,
    origin: Vec<Vector3<f64>>,
    /// `sin q_i`, `cos q_i` of each joint, padded to whole trig passes (FK scratch).
    sin: Vec<f64>,
    cos: Vec<f64>,
    tool_r: Matrix3<f64>,
    tool_p: Vector3<f64>,
    jacobian: Matrix6xN,
    tool_jacobian: Matrix9xN,
    phi_b: SVector<f64, 10>,
}

impl ChainData {
    fn new(dof: usize) -> Self {
        Self {
            dof,
            link_r: vec![Matrix3::identity(); dof],
            link_p: vec![Vector3::zeros(); dof],
            axis: vec![Vector3::zeros(); dof],
            origin: vec![Vector3::zeros(); dof],
            sin: vec![0.0; crate::trig::padded_len(dof)],
            cos: vec![1.0; crate::trig::padded_len(dof)],
            tool_r: Matrix3::identity(),
            tool_p: Vector3::zeros(),
            jacobian: Matrix6xN::zeros(dof),
            tool_jacobian: Matrix9xN::zeros(dof),
            phi_b: SVector::zeros(),
        }
    }

    /// Number of joints this workspace was sized for.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Copies `other`'s evaluation into this workspace without allocating (`clone_from` would
    /// allocate every buffer again).
    ///
    /// # Errors
    /// [`KinematicsError::DofMismatch`] when the two were sized for chains of different
    /// numbers of joints.
    pub fn copy_from(&mut self, other: &ChainData) -> Result<()> {
        if other.dof != self.dof || other.sin.len() != self.sin.len() {
            return Err(KinematicsError::DofMismatch {
                what: "the workspace copied from",
                expected: self.dof,
                found: other.dof,
                joints: String::new(),
            });
        }
        self.link_r.copy_from_slice(&other.link_r);
        self.link_p.copy_from_slice(&other.link_p);
        self.axis.copy_from_slice(&other.axis);
        self.origin.copy_from_slice(&other.origin);
        self.sin.copy_from_slice(&other.sin);
        self.cos.copy_from_slice(&other.cos);
        self.tool_r = other.tool_r;
        self.tool_p = other.tool_p;
        self.jacobian.copy_from(&other.jacobian);
        self.tool_jacobian.copy_from(&other.tool_jacobian);
        self.phi_b = other.phi_b;
        Ok(())
    }

    /// Tool position `p_T` in the base frame.
    pub fn tool_position(&self) -> &Vector3<f64> {
        &self.tool_p
    }

    /// Tool rotation (columns `x_T`, `y_T`, `z_T`) in the base frame.
    pub fn tool_rotation(&self) -> &Matrix3<f64> {
        &self.tool_r
    }

    /// Tool pose in the base frame.
    pub fn tool_pose(&self) -> Isometry3<f64> {
        pose(&self.tool_r, &self.tool_p)
    }

    /// Tool axis `x_T`.
    pub fn x_t(&self) -> Vector3<f64> {
        self.tool_r.column(0).into_owned()
    }

    /// Tool axis `y_T`.
    pub fn y_t(&self) -> Vector3<f64> {
        self.tool_r.column(1).into_owned()
    }

    /// Tool axis `z_T` (the approach / surface-normal axis of the paper's tool).
    pub fn z_t(&self) -> Vector3<f64> {
        self.tool_r.column(2).into_owned()
    }

    /// World pose of moving link `i` (the child frame of joint `i`), `i < dof`.
    ///
    /// # Errors
    /// [`KinematicsError::LinkIndex`] when `i >= dof`.
    pub fn link_pose(&self, i: usize) -> Result<Isometry3<f64>> {
        if i >= self.dof {
            return Err(KinematicsError::LinkIndex {
                index: i,
                dof: self.dof,
            });
        }
        Ok(pose(&self.link_r[i], &self.link_p[i]))
    }

    /// World joint axes, base to tip.
    pub fn joint_axes(&self) -> &[Vector3<f64>] {
        &self.axis
    }

    /// World positions of the joint origins, base to tip.
    pub fn joint_origins(&self) -> &[Vector3<f64>] {
        &self.origin
    }

    /// The `6 x n` world-aligned geometric Jacobian `[v; ω]` of the tool frame (filled by
    /// [`SerialChain::jacobian`] and [`SerialChain::tool_features`]).
    pub fn jacobian(&self) -> &Matrix6xN {
        &self.jacobian
    }

    /// The tool Jacobian `J_T` of eq 29, `9 x n`: rows `∂p_T/∂q`, `∂x_T/∂q = -[x_T]ₓ J_ω`,
    /// `∂y_T/∂q = -[y_T]ₓ J_ω` (filled by [`SerialChain::tool_features`]).
    pub fn tool_jacobian(&self) -> &Matrix9xN {
        &self.tool_jacobian
    }

    /// `Φ_b = [p_T; x_T; y_T; 1]` of eq 30 (filled by [`SerialChain::tool_features`]).
    pub fn phi_b(&self) -> &SVector<f64, 10> {
        &self.phi_b
    }
}

fn pose(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        (*p).into(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
    )
}

/// A 3-vector in four lanes (the last one zero) for the forward-kinematics recursion.
type Lane4 = [f64; 4];

#[inline(always)]
fn lin1(a: &Lane4, ka: f64) -> Lane4 {
    std::array::from_fn(|l| a[l] * ka)
}

#[inline(always)]
fn lin2(a: &Lane4, ka: f64, b: &Lane4, kb: f64) -> Lane4 {
    std::array::from_fn(|l| a[l] * ka + b[l] * kb)
}

#[inline(always)]
fn add(a: &Lane4, b: &Lane4) -> Lane4 {
    std::array::from_fn(|l| a[l] + b[l])
}

/// `R v` for the columns `R` of a rotation in lanes.
#[inline(always)]
fn mat_vec(r: &[Lane4; 3], v: &Vector3<f64>) -> Lane4 {
    std::array::from_fn(|l| r[0][l] * v.x + r[1][l] * v.y + r[2][l] * v.z)
}

/// The rotation whose columns are `r` in lanes.
#[inline(always)]
fn matrix3(r: &[Lane4; 3]) -> Matrix3<f64> {
    Matrix3::from_columns(&[vec3(&r[0]), vec3(&r[1]), vec3(&r[2])])
}

#[inline(always)]
fn vec3(a: &Lane4) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// Column of the world-aligned geometric Jacobian `[v; ω]` at `point` for a joint with world
/// axis `z` through `origin`: `(z × (point - origin), z)` when rotational, `(z, 0)` when prismatic.
#[inline(always)]
fn joint_column(
    kind: JointKind,
    z: &Vector3<f64>,
    origin: &Vector3<f64>,
    point: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    if kind.is_rotational() {
        (z.cross(&(point - origin)), *z)
    } else {
        (*z, Vector3::zeros())
    }
}

impl SerialChain {
    /// A workspace sized for this chain.
    pub fn data(&self) -> ChainData {
        ChainData::new(self.dof())
    }

    fn check(&self, q: &[f64], data: &ChainData) -> Result<()> {
        let n = self.dof();
        if q.len() != n {
            return Err(KinematicsError::DofMismatch {
                what: "q",
                expected: n,
                found: q.len(),
                joints: self.joint_list(),
            });
        }
        if data.dof != n {
            return Err(KinematicsError::DofMismatch {
                what: "ChainData (made for another chain)",
                expected: n,
                found: data.dof,
                joints: self.joint_list(),
            });
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(KinematicsError::NonFiniteJoint {
                index: i,
                joint: self.joints()[i].name().to_string(),
                value: q[i],
            });
        }
        Ok(())
    }

    /// Forward kinematics: every link frame, joint axis and origin, and the tool pose, into
    /// `data`. No allocation.
    ///
    /// # Errors
    /// [`KinematicsError::DofMismatch`] or [`KinematicsError::NonFiniteJoint`]; `data` is then
    /// left unchanged.
    pub fn forward_kinematics(&self, q: &[f64], data: &mut ChainData) -> Result<()> {
        self.check(q, data)?;
        self.fk_unchecked(q, data);
        Ok(())
    }

    fn fk_unchecked(&self, q: &[f64], data: &mut ChainData) {
        // SSE code (this function's, and libm's in the trig fix-up) is up to ~30x slower on
        // Intel CPUs while faer's kernels' upper SIMD state is dirty.
        capl_linalg::clear_upper_simd_state();
        // All sines and cosines first, eight joints per pass (`trig`): independent of the frame
        // recursion, where each would wait on the previous joint's matrix product.
        crate::trig::sin_cos_padded(q, &mut data.sin, &mut data.cos);
        // The recursion in axis-frame coordinates (`FkStep`): `R' ← R' D_i Rz(q_i)`, the
        // joint origin `p + R' p0_i`, the world axis the third column of `R'`. Columns are
        // kept as 4-lane arrays (the fourth lane zero): every step is then whole-register
        // multiplies and adds by broadcast scalars, without the shuffles of 3-vectors.
        let mut r: [Lane4; 3] = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let mut p: Lane4 = [0.0; 4];
        let outputs = data
            .origin
            .iter_mut()
            .zip(data.axis.iter_mut())
            .zip(data.link_r.iter_mut().zip(data.link_p.iter_mut()));
        for (((step, &qi), (&s, &c)), ((o_out, a_out), (r_out, p_out))) in self
            .fk
            .iter()
            .zip(q)
            .zip(data.sin.iter().zip(&data.cos))
            .zip(outputs)
        {
            let o = add(&p, &mat_vec(&r, &step.p0));
            let d = &step.d;
            let m0 = mat_vec(&r, &d.column(0).into_owned());
            let m1 = mat_vec(&r, &d.column(1).into_owned());
            let m2 = mat_vec(&r, &d.column(2).into_owned());
            if step.rotational {
                r = [lin2(&m0, c, &m1, s), lin2(&m1, c, &m0, -s), m2];
                p = o;
            } else {
                r = [m0, m1, m2];
                p = add(&o, &lin1(&m2, qi));
            }
            *o_out = vec3(&o);
            *a_out = vec3(&m2);
            let link = matrix3(&r);
            *r_out = match &step.c_t {
                None => link,
                Some(c_t) => link * c_t,
            };
            *p_out = vec3(&p);
        }
        let r = matrix3(&r);
        data.tool_p = vec3(&p) + r * self.end_p;
        data.tool_r = r * self.end_r;
    }

    fn jacobian_columns(&self, data: &mut ChainData) {
        let pt = data.tool_p;
        for (i, j) in self.joints().iter().enumerate() {
            let (v, w) = joint_column(j.kind(), &data.axis[i], &data.origin[i], &pt);
            let mut col = data.jacobian.column_mut(i);
            col.fixed_rows_mut::<3>(0).copy_from(&v);
            col.fixed_rows_mut::<3>(3).copy_from(&w);
        }
    }

    /// Forward kinematics and the `6 x n` world-aligned geometric Jacobian `[v; ω]` of the tool
    /// frame. No allocation.
    ///
    /// # Errors
    /// As [`forward_kinematics`](Self::forward_kinematics).
    pub fn jacobian(&self, q: &[f64], data: &mut ChainData) -> Result<()> {
        self.check(q, data)?;
        self.fk_unchecked(q, data);
        self.jacobian_columns(data);
        Ok(())
    }

    /// In one pass: forward kinematics, the geometric Jacobian, the tool Jacobian `J_T`
    /// (eq 29) and `Φ_b = [p_T; x_T; y_T; 1]` (eq 30), the regressors of the paper's planar
    /// task. No allocation.
    ///
    /// For a rotational joint with world axis `z_i`, `∂x_T/∂q_i = z_i × x_T` (`= -[x_T]ₓ J_ω`),
    /// likewise for `y_T`; prismatic joints do not rotate the tool.
    ///
    /// # Errors
    /// As [`forward_kinematics`](Self::forward_kinematics).
    pub fn tool_features(&self, q: &[f64], data: &mut ChainData) -> Result<()> {
        self.check(q, data)?;
        self.fk_unchecked(q, data);
        let pt = data.tool_p;
        let xt: Vector3<f64> = data.tool_r.column(0).into_owned();
        let yt: Vector3<f64> = data.tool_r.column(1).into_owned();
        // J = [v; ω] and J_T = [v; ω × x_T; ω × y_T] column by column in one loop, from
        // registers (ω = 0 for prismatic joints): no store of J read straight back.
        for (i, j) in self.joints().iter().enumerate() {
            let (v, w) = joint_column(j.kind(), &data.axis[i], &data.origin[i], &pt);
            let mut col = data.jacobian.column_mut(i);
            col.fixed_rows_mut::<3>(0).copy_from(&v);
            col.fixed_rows_mut::<3>(3).copy_from(&w);
            let mut col = data.tool_jacobian.column_mut(i);
            col.fixed_rows_mut::<3>(0).copy_from(&v);
            col.fixed_rows_mut::<3>(3).copy_from(&w.cross(&xt));
            col.fixed_rows_mut::<3>(6).copy_from(&w.cross(&yt));
        }
        data.phi_b.fixed_rows_mut::<3>(0).copy_from(&pt);
        data.phi_b.fixed_rows_mut::<3>(3).copy_from(&xt);
        data.phi_b.fixed_rows_mut::<3>(6).copy_from(&yt);
        data.phi_b[9] = 1.0;
        Ok(())
    }

    /// The world-aligned geometric Jacobian `[v; ω]` (`6 x n`) of a point fixed to moving link
    /// `link` (`0..n`), given by its coordinates `offset` in that link's frame: the elbow or
    /// wrist quantities `η` of §4.2. Columns of joints after `link` are zero.
    ///
    /// Reads the frames of the last evaluation: call it after
    /// [`forward_kinematics`](Self::forward_kinematics) (or any evaluation) with the same `q`.
    ///
    /// # Errors
    /// [`KinematicsError::LinkIndex`], or [`KinematicsError::DofMismatch`] when `data` or `out`
    /// do not have `n` columns.
    pub fn frame_jacobian(
        &self,
        data: &ChainData,
        link: usize,
        offset: &Vector3<f64>,
        out: &mut Matrix6xN,
    ) -> Result<()> {
        let n = self.dof();
        if data.dof != n || out.ncols() != n {
            return Err(KinematicsError::DofMismatch {
                what: "frame Jacobian buffers",
                expected: n,
                found: if data.dof != n { data.dof } else { out.ncols() },
                joints: self.joint_list(),
            });
        }
        if link >= n {
            return Err(KinematicsError::LinkIndex {
                index: link,
                dof: n,
            });
        }
        let point = data.link_p[link] + data.link_r[link] * offset;
        for (i, j) in self.joints().iter().enumerate() {
            let mut col = out.column_mut(i);
            if i > link {
                col.fill(0.0);
                continue;
            }
            let (v, w) = joint_column(j.kind(), &data.axis[i], &data.origin[i], &point);
            col.fixed_rows_mut::<3>(0).copy_from(&v);
            col.fixed_rows_mut::<3>(3).copy_from(&w);
        }
        Ok(())
    }
}

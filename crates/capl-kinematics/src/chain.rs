//! Serial chains extracted from URDF: the immutable model (pinocchio's `Model`).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::{KinematicsError, Result};

/// Kind of a movable joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, bounded by position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    /// `true` for revolute and continuous joints.
    pub fn is_rotational(self) -> bool {
        !matches!(self, Self::Prismatic)
    }
}

/// Position, velocity and effort limits of one joint, in SI units (rad or m, rad/s or m/s, N m
/// or N).
///
/// Continuous joints have infinite position limits. A velocity or effort of 0 in the URDF (the
/// value urdf-rs reports when the attribute is absent) is read as "not given": infinite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit.
    pub lower: f64,
    /// Upper position limit.
    pub upper: f64,
    /// Maximum absolute velocity.
    pub velocity: f64,
    /// Maximum absolute effort.
    pub effort: f64,
}

impl JointLimits {
    /// No limits at all.
    pub const UNBOUNDED: Self = Self {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        velocity: f64::INFINITY,
        effort: f64::INFINITY,
    };

    /// `true` when `q` is within `[lower, upper]`.
    pub fn contains(&self, q: f64) -> bool {
        q >= self.lower && q <= self.upper
    }
}

/// One movable joint of a chain, with the fixed transforms before it folded into its origin.
#[derive(Debug, Clone)]
pub struct Joint {
    name: String,
    kind: JointKind,
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    limits: JointLimits,
    /// The joint's axis frame `C` (`C e_z = axis`; the identity for the usual `z` axis, an
    /// exact signed permutation for any coordinate axis): `Rot(axis, q) = C Rz(q) Cᵀ`.
    pub(crate) axis_frame: Matrix3<f64>,
}

/// Rotation `C` with third column `axis`: the identity for `+z`, columns taken exactly from the
/// coordinate axes for `±x`, `±y`, `-z`, a right-handed orthonormal completion otherwise.
fn axis_frame(axis: &Vector3<f64>) -> Matrix3<f64> {
    if *axis == Vector3::z() {
        return Matrix3::identity();
    }
    let helper = if axis.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let x = helper.cross(axis).normalize();
    let y = axis.cross(&x);
    Matrix3::from_columns(&[x, y, *axis])
}

/// One joint of the forward-kinematics recursion, precomputed by [`SerialChain`] in
/// *axis-frame* coordinates (the link frame `R_i` rotated by the joint's axis frame `C_i`, so
/// that every joint turns about its own `z`): with `R'_i = R_i C_i`,
/// `R'_i = R'_{i-1} D_i Rz(q_i)`, `D_i = C_{i-1}ᵀ R0_i C_i`, and the joint's origin is
/// `p_{i-1} + R'_{i-1} (C_{i-1}ᵀ p0_i)`. `Rz(q)` mixes two columns (12 products instead of a
/// 3 x 3 matrix product) and the world joint axis is the third column of `R'_i`.
#[derive(Debug, Clone)]
pub(crate) struct FkStep {
    pub(crate) d: Matrix3<f64>,
    pub(crate) p0: Vector3<f64>,
    /// `C_iᵀ` when `C_i` is not the identity (the link frame is `R'_i C_iᵀ`).
    pub(crate) c_t: Option<Matrix3<f64>>,
    pub(crate) rotational: bool,
}

impl Joint {
    /// A joint from its parts. `origin` is the pose of the joint frame in the previous link's
    /// frame at `q = 0`; `axis` is expressed in the joint frame.
    pub fn new(
        name: impl Into<String>,
        kind: JointKind,
        origin: Isometry3<f64>,
        axis: Unit<Vector3<f64>>,
        limits: JointLimits,
    ) -> Self {
        Self {
            name: name.into(),
            kind,
            origin,
            axis,
            limits,
            axis_frame: axis_frame(&axis),
        }
    }

    /// The URDF joint name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Revolute, continuous or prismatic.
    pub fn kind(&self) -> JointKind {
        self.kind
    }

    /// Pose of the joint frame in the previous moving link's frame at `q = 0` (fixed joints in
    /// between folded in).
    pub fn origin(&self) -> &Isometry3<f64> {
        &self.origin
    }

    /// Unit joint axis in the joint frame (URDF axes are normalised on load).
    pub fn axis(&self) -> &Unit<Vector3<f64>> {
        &self.axis
    }

    /// Position, velocity and effort limits.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }
}

/// An immutable serial kinematic chain between two links, plus an optional fixed tool
/// transform after the tip (a sponge, a force/torque sensor frame).
///
/// Evaluate it with a [`crate::ChainData`] workspace from [`SerialChain::data`]: the chain is
/// shared and read-only, the workspace holds every per-call buffer.
#[derive(Debug, Clone)]
pub struct SerialChain {
    robot: String,
    base: String,
    tip: String,
    joints: Vec<Joint>,
    /// Fixed transform from the last moving link to the tip link.
    tip_offset: Isometry3<f64>,
    /// User tool transform after the tip link.
    tool: Isometry3<f64>,
    /// The forward-kinematics recursion, one step per joint (see [`FkStep`]).
    pub(crate) fk: Vec<FkStep>,
    /// `tip_offset * tool` in the last joint's axis frame (`C_nᵀ R_end`, `C_nᵀ p_end`).
    pub(crate) end_r: Matrix3<f64>,
    pub(crate) end_p: Vector3<f64>,
    /// [`kinematics_digest`](Self::kinematics_digest), kept with every change of the above.
    digest: u64,
}

pub(crate) fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

fn positive_or_inf(v: f64) -> f64 {
    if v > 0.0 { v } else { f64::INFINITY }
}

impl SerialChain {
    /// A chain from joints already built in code (no URDF), with the fixed transform from the
    /// last moving link to the tip.
    ///
    /// # Errors
    /// [`KinematicsError::NoMovableJoints`] when `joints` is empty.
    pub fn from_joints(
        robot: impl Into<String>,
        base: impl Into<String>,
        tip: impl Into<String>,
        joints: Vec<Joint>,
        tip_offset: Isometry3<f64>,
    ) -> Result<Self> {
        let (base, tip) = (base.into(), tip.into());
        if joints.is_empty() {
            return Err(KinematicsError::NoMovableJoints { base, tip });
        }
        let mut chain = Self {
            robot: robot.into(),
            base,
            tip,
            joints,
            tip_offset,
            tool: Isometry3::identity(),
            fk: Vec::new(),
            end_r: Matrix3::identity(),
            end_p: Vector3::zeros(),
            digest: 0,
        };
        let mut prev_t = Matrix3::identity();
        for j in &chain.joints {
            let r0 = j.origin.rotation.to_rotation_matrix().into_inner();
            let c = j.axis_frame;
            chain.fk.push(FkStep {
                d: prev_t * r0 * c,
                p0: prev_t * j.origin.translation.vector,
                c_t: (c != Matrix3::identity()).then(|| c.transpose()),
                rotational: j.kind.is_rotational(),
            });
            prev_t = c.transpose();
        }
        chain.update_end();
        Ok(chain)
    }

    /// Loads the chain from `base` to `tip` of a URDF file.
    ///
    /// # Errors
    /// [`KinematicsError::UrdfFile`] when the file cannot be read or parsed, otherwise as
    /// [`SerialChain::from_robot`].
    pub fn from_urdf_file(path: impl AsRef<Path>, base: &str, tip: &str) -> Result<Self> {
        let path = path.as_ref();
        let text = read_urdf_file(path)?;
        let robot = urdf_rs::read_from_string(&text).map_err(|e| KinematicsError::UrdfFile {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_robot(&robot, base, tip)
    }

    /// Loads the chain from `base` to `tip` of a URDF document.
    ///
    /// # Errors
    /// [`KinematicsError::UrdfParse`], otherwise as [`SerialChain::from_robot`].
    pub fn from_urdf_str(urdf: &str, base: &str, tip: &str) -> Result<Self> {
        check_urdf_text(urdf).map_err(|message| KinematicsError::UrdfParse { message })?;
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| KinematicsError::UrdfParse {
            message: e.to_string(),
        })?;
        Self::from_robot(&robot, base, tip)
    }

    /// Extracts the serial chain between links `base` and `tip` of a parsed URDF, folding fixed
    /// joints into the origin of the next movable joint (or into the tip offset).
    ///
    /// # Errors
    /// [`KinematicsError::LinkNotFound`], [`KinematicsError::TipNotBelowBase`],
    /// [`KinematicsError::UnsupportedJoint`] (floating, planar, spherical),
    /// [`KinematicsError::MimicJoint`], [`KinematicsError::ZeroAxis`],
    /// [`KinematicsError::NonFiniteUrdf`] or [`KinematicsError::NoMovableJoints`].
    pub fn from_robot(robot: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Self> {
        for (kind, names) in [
            (
                "link",
                robot
                    .links
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>(),
            ),
            (
                "joint",
                robot.joints.iter().map(|j| j.name.as_str()).collect(),
            ),
        ] {
            let mut seen = std::collections::HashSet::with_capacity(names.len());
            if let Some(name) = names.into_iter().find(|n| !seen.insert(*n)) {
                return Err(KinematicsError::DuplicateName {
                    robot: robot.name.clone(),
                    kind,
                    name: name.to_owned(),
                });
            }
        }
        for link in [base, tip] {
            if !robot.links.iter().any(|l| l.name == link) {
                let mut available: Vec<&str> = robot
                    .links
                    .iter()
                    .take(12)
                    .map(|l| l.name.as_str())
                    .collect();
                if robot.links.len() > 12 {
                    available.push("...");
                }
                return Err(KinematicsError::LinkNotFound {
                    link: link.to_string(),
                    robot: robot.name.clone(),
                    available: available.join(", "),
                });
            }
        }
        let by_child: HashMap<&str, &urdf_rs::Joint> = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let mut path = Vec::new();
        let mut cur = tip;
        while cur != base {
            match by_child.get(cur) {
                Some(j) if path.len() <= robot.joints.len() => {
                    path.push(*j);
                    cur = j.parent.link.as_str();
                }
                _ => {
                    return Err(KinematicsError::TipNotBelowBase {
                        base: base.to_string(),
                        tip: tip.to_string(),
                        robot: robot.name.clone(),
                        root: cur.to_string(),
                    });
                }
            }
        }
        path.reverse();

        let mut joints = Vec::new();
        let mut acc = Isometry3::identity();
        for j in path {
            let (xyz, rpy) = (j.origin.xyz.0, j.origin.rpy.0);
            if xyz.iter().any(|v| !v.is_finite()) {
                return Err(KinematicsError::NonFiniteUrdf {
                    joint: j.name.clone(),
                    field: "origin xyz",
                });
            }
            if rpy.iter().any(|v| !v.is_finite()) {
                return Err(KinematicsError::NonFiniteUrdf {
                    joint: j.name.clone(),
                    field: "origin rpy",
                });
            }
            let origin = iso(xyz, rpy);
            let kind = match j.joint_type {
                urdf_rs::JointType::Fixed => {
                    acc *= origin;
                    continue;
                }
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Floating => return Err(unsupported(j, "floating")),
                urdf_rs::JointType::Planar => return Err(unsupported(j, "planar")),
                urdf_rs::JointType::Spherical => return Err(unsupported(j, "spherical")),
            };
            if let Some(m) = &j.mimic {
                return Err(KinematicsError::MimicJoint {
                    joint: j.name.clone(),
                    mimicked: m.joint.clone(),
                });
            }
            let a = j.axis.xyz.0;
            if a.iter().any(|v| !v.is_finite()) {
                return Err(KinematicsError::NonFiniteUrdf {
                    joint: j.name.clone(),
                    field: "axis xyz",
                });
            }
            // Scaled first, so that huge finite components keep their direction.
            let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let v = if scale > 0.0 {
                Vector3::new(a[0], a[1], a[2]) / scale
            } else {
                Vector3::zeros()
            };
            let norm = v.norm();
            if !(norm.is_finite() && norm > 1e-12 && scale > 1e-300) {
                return Err(KinematicsError::ZeroAxis {
                    joint: j.name.clone(),
                    axis: a,
                });
            }
            let l = &j.limit;
            if kind != JointKind::Continuous
                && !(l.lower.is_finite() && l.upper.is_finite() && l.lower <= l.upper)
            {
                return Err(KinematicsError::BadLimits {
                    joint: j.name.clone(),
                    lower: l.lower,
                    upper: l.upper,
                });
            }
            let limits = match kind {
                JointKind::Continuous => JointLimits {
                    velocity: positive_or_inf(l.velocity),
                    effort: positive_or_inf(l.effort),
                    ..JointLimits::UNBOUNDED
                },
                _ => JointLimits {
                    lower: l.lower,
                    upper: l.upper,
                    velocity: positive_or_inf(l.velocity),
                    effort: positive_or_inf(l.effort),
                },
            };
            joints.push(Joint::new(
                j.name.clone(),
                kind,
                acc * origin,
                Unit::new_unchecked(v / norm),
                limits,
            ));
            acc = Isometry3::identity();
        }
        if joints.is_empty() {
            return Err(KinematicsError::NoMovableJoints {
                base: base.to_string(),
                tip: tip.to_string(),
            });
        }
        Self::from_joints(robot.name.clone(), base, tip, joints, acc)
    }

    /// Sets the fixed tool transform after the tip link (pose of the tool frame in the tip
    /// frame), replacing any previous one. Every pose and Jacobian then refers to the tool frame.
    ///
    /// # Errors
    /// [`KinematicsError::NonFiniteTool`] for a non-finite transform (the chain is unchanged).
    pub fn set_tool(&mut self, tool: Isometry3<f64>) -> Result<()> {
        let t = tool.translation.vector;
        let q = tool.rotation.coords;
        if t.iter().chain(q.iter()).any(|v| !v.is_finite()) {
            return Err(KinematicsError::NonFiniteTool);
        }
        self.tool = tool;
        self.update_end();
        Ok(())
    }

    /// Builder form of [`set_tool`](Self::set_tool).
    ///
    /// # Errors
    /// As [`set_tool`](Self::set_tool).
    pub fn with_tool(mut self, tool: Isometry3<f64>) -> Result<Self> {
        self.set_tool(tool)?;
        Ok(self)
    }

    fn update_end(&mut self) {
        let end = self.tip_offset * self.tool;
        let c_t = self
            .joints
            .last()
            .map_or_else(Matrix3::identity, |j| j.axis_frame.transpose());
        self.end_r = c_t * end.rotation.to_rotation_matrix().into_inner();
        self.end_p = c_t * end.translation.vector;
        self.digest = self.digest_of_kinematics();
    }

    /// A digest of everything the kinematics are computed from (each joint's step and kind,
    /// the tip and tool transforms): two chains with the same digest give the same poses and
    /// Jacobians, bit for bit, at every state (up to a 64-bit hash collision). Lets a caller
    /// that holds another's evaluation at the same state reuse it instead of computing it again.
    pub fn kinematics_digest(&self) -> u64 {
        self.digest
    }

    fn digest_of_kinematics(&self) -> u64 {
        use std::hash::{DefaultHasher, Hash, Hasher};
        let mut h = DefaultHasher::new();
        let mut put = |m: &[f64]| m.iter().for_each(|v| v.to_bits().hash(&mut h));
        for (step, joint) in self.fk.iter().zip(&self.joints) {
            put(step.d.as_slice());
            put(step.p0.as_slice());
            match &step.c_t {
                Some(c) => put(c.as_slice()),
                None => put(&[f64::NAN]),
            }
            put(&[
                f64::from(u8::from(step.rotational)),
                joint.kind as u8 as f64,
            ]);
        }
        put(self.end_r.as_slice());
        put(self.end_p.as_slice());
        put(&[self.fk.len() as f64]);
        h.finish()
    }

    /// The tool transform after the tip (identity unless set).
    pub fn tool(&self) -> &Isometry3<f64> {
        &self.tool
    }

    /// Fixed transform from the last moving link to the tip link (folded fixed joints).
    pub fn tip_offset(&self) -> &Isometry3<f64> {
        &self.tip_offset
    }

    /// Number of movable joints `n`.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The movable joints, base to tip.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Joint names, base to tip (the order of `q`).
    pub fn joint_names(&self) -> impl ExactSizeIterator<Item = &str> {
        self.joints.iter().map(|j| j.name.as_str())
    }

    /// Limits of every joint, base to tip.
    pub fn limits(&self) -> impl ExactSizeIterator<Item = &JointLimits> {
        self.joints.iter().map(|j| &j.limits)
    }

    /// Name of the robot in the URDF.
    pub fn robot_name(&self) -> &str {
        &self.robot
    }

    /// Base link name.
    pub fn base_link(&self) -> &str {
        &self.base
    }

    /// Tip link name.
    pub fn tip_link(&self) -> &str {
        &self.tip
    }

    pub(crate) fn joint_list(&self) -> String {
        self.joints
            .iter()
            .map(|j| j.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn unsupported(j: &urdf_rs::Joint, kind: &'static str) -> KinematicsError {
    KinematicsError::UnsupportedJoint {
        joint: j.name.clone(),
        kind,
    }
}

/// Reads a URDF file's text with the checks every URDF read has: a regular file, at most
/// [`URDF_SIZE_LIMIT`] bytes, nesting at most [`URDF_DEPTH_LIMIT`] deep.
///
/// # Errors
/// [`KinematicsError::UrdfFile`] naming the file and the problem.
pub fn read_urdf_file(path: impl AsRef<Path>) -> Result<String> {
    use std::io::Read;
    let path = path.as_ref();
    let fail = |message: String| KinematicsError::UrdfFile {
        path: path.to_path_buf(),
        message,
    };
    // Checked before opening: opening a named pipe blocks until something writes to it.
    let meta = std::fs::metadata(path).map_err(|e| fail(e.to_string()))?;
    if !meta.is_file() {
        return Err(fail(
            "not a regular file (a directory, pipe or device)".into(),
        ));
    }
    // Refused by its size before a byte is read (and the read stays bounded if it grows).
    if meta.len() > URDF_SIZE_LIMIT as u64 {
        return Err(fail(format!(
            "{} MiB, larger than {} MiB: not a robot description (meshes belong in their own \
             files)",
            meta.len() >> 20,
            URDF_SIZE_LIMIT >> 20
        )));
    }
    let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let mut text = String::new();
    file.take(URDF_SIZE_LIMIT as u64 + 1)
        .read_to_string(&mut text)
        .map_err(|e| fail(e.to_string()))?;
    check_urdf_text(&text).map_err(fail)?;
    Ok(text)
}

/// Largest URDF read (16 MiB; robot descriptions without meshes are a few hundred KiB).
pub const URDF_SIZE_LIMIT: usize = 16 << 20;

/// Deepest element nesting accepted in a URDF (URDFs nest about 4 levels).
pub const URDF_DEPTH_LIMIT: usize = 256;

/// Checks a URDF's text before the XML parser sees it: at most [`URDF_SIZE_LIMIT`] bytes, and
/// elements nested at most [`URDF_DEPTH_LIMIT`] deep (a linear scan, so hostile nesting
/// cannot exhaust the parser's stack).
pub(crate) fn check_urdf_text(text: &str) -> std::result::Result<(), String> {
    if text.len() > URDF_SIZE_LIMIT {
        return Err(format!(
            "larger than {} MiB: not a robot description (meshes belong in their own files)",
            URDF_SIZE_LIMIT >> 20
        ));
    }
    let b = text.as_bytes();
    let (mut depth, mut i) = (0usize, 0usize);
    let find = |from: usize, pat: &[u8]| {
        b[from..]
            .windows(pat.len())
            .position(|w| w == pat)
            .map(|p| from + p + pat.len())
    };
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &b[i..];
        let end = if rest.starts_with(b"<!--") {
            find(i, b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            find(i, b"]]>")
        } else if rest.starts_with(b"<?") {
            find(i, b"?>")
        } else {
            let close = find(i, b">");
            if let Some(c) = close {
                if rest.starts_with(b"</") {
                    depth = depth.saturating_sub(1);
                } else if !rest.starts_with(b"<!") && b[c - 2] != b'/' {
                    depth += 1;
                    if depth > URDF_DEPTH_LIMIT {
                        return Err(format!(
                            "elements nested deeper than {URDF_DEPTH_LIMIT} levels: not a robot \
                             description"
                        ));
                    }
                }
            }
            close
        };
        match end {
            Some(e) => i = e,
            None => break,
        }
    }
    Ok(())
}

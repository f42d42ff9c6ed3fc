//! The one error type of `capl-kinematics`.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong loading a chain or evaluating its kinematics.
///
/// Messages name the file, joint or link involved and say what to do.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum KinematicsError {
    /// The URDF file could not be read or parsed.
    #[error("cannot read URDF {}: {message}", path.display())]
    UrdfFile {
        /// The file.
        path: PathBuf,
        /// What urdf-rs reported.
        message: String,
    },

    /// A URDF string could not be parsed.
    #[error("cannot parse URDF: {message}")]
    UrdfParse {
        /// What urdf-rs reported.
        message: String,
    },

    /// A named link is not in the URDF.
    #[error(
        "link '{link}' is not in robot '{robot}' (links: {available}): check the base/tip names"
    )]
    LinkNotFound {
        /// The missing link.
        link: String,
        /// The robot's name.
        robot: String,
        /// The first links of the robot, for the message.
        available: String,
    },

    /// Walking up from the tip never reaches the base.
    #[error(
        "link '{tip}' is not below link '{base}' in robot '{robot}': the chain from the tip up \
         reaches the root '{root}' without passing '{base}'; swap or correct the link names"
    )]
    TipNotBelowBase {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
        /// Robot name.
        robot: String,
        /// Where the upward walk ended.
        root: String,
    },

    /// A joint type the serial-chain model does not support lies on the chain.
    #[error(
        "joint '{joint}' on the chain is {kind}: only revolute, continuous, prismatic and fixed \
         joints are supported; choose a sub-chain without it"
    )]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its type.
        kind: &'static str,
    },

    /// A mimic joint lies on the chain.
    #[error(
        "joint '{joint}' on the chain mimics '{mimicked}': mimic joints are not independent \
         degrees of freedom and are not supported on a serial chain"
    )]
    MimicJoint {
        /// The joint.
        joint: String,
        /// The joint it mimics.
        mimicked: String,
    },

    /// A movable joint has a zero (or non-finite) axis.
    #[error(
        "joint '{joint}' has axis {axis:?}, which has no direction: give a non-zero <axis xyz>"
    )]
    ZeroAxis {
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },

    /// Two links or two joints of the URDF have the same name (a chain would silently take one).
    #[error("robot '{robot}' has two {kind}s named '{name}': names must be unique, fix the URDF")]
    DuplicateName {
        /// The robot.
        robot: String,
        /// `"link"` or `"joint"`.
        kind: &'static str,
        /// The repeated name.
        name: String,
    },

    /// A joint's position limits are NaN, infinite or reversed.
    #[error(
        "joint '{joint}' has limits lower {lower} > upper {upper} or not finite: give finite \
         <limit lower upper> with lower ≤ upper"
    )]
    BadLimits {
        /// The joint.
        joint: String,
        /// `lower` as written.
        lower: f64,
        /// `upper` as written.
        upper: f64,
    },

    /// A joint origin or limit in the URDF is NaN or infinite.
    #[error("joint '{joint}' has a non-finite {field}: fix the URDF")]
    NonFiniteUrdf {
        /// The joint.
        joint: String,
        /// Which field (`origin xyz`, `origin rpy`).
        field: &'static str,
    },

    /// The chain between base and tip has no movable joint.
    #[error("the chain from '{base}' to '{tip}' has no movable joint: choose links further apart")]
    NoMovableJoints {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },

    /// A joint vector has the wrong length.
    #[error("{what} has {found} entries but the chain has {expected} joints ({joints})")]
    DofMismatch {
        /// Which input (`q`, a workspace, an output buffer).
        what: &'static str,
        /// The chain's number of joints.
        expected: usize,
        /// The length given.
        found: usize,
        /// The joint names, for the message.
        joints: String,
    },

    /// A joint position is NaN or infinite.
    #[error("q[{index}] (joint '{joint}') is {value}: joint positions must be finite")]
    NonFiniteJoint {
        /// Index in the chain.
        index: usize,
        /// Joint name.
        joint: String,
        /// The value.
        value: f64,
    },

    /// A link index is out of range.
    #[error("link index {index} is out of range: the chain has {dof} moving links (0..{dof})")]
    LinkIndex {
        /// The index given.
        index: usize,
        /// Number of moving links.
        dof: usize,
    },

    /// A tool transform is not finite.
    #[error("the tool transform is not finite: give a finite translation and rotation")]
    NonFiniteTool,
}

/// Shorthand for `Result<T, KinematicsError>`.
pub type Result<T, E = KinematicsError> = std::result::Result<T, E>;

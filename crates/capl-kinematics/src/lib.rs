//! Serial-chain kinematics for constraint-aware policy learning: URDF chains, forward
//! kinematics, geometric Jacobians and the paper's tool regressors `J_T` (eq 29) and `Φ_b`
//! (eq 30), at a cost that allows evaluation at every sample and every control step.
//!
//! The design follows pinocchio's `Model`/`Data` split: a [`SerialChain`] is immutable and
//! shareable; a [`ChainData`] workspace from [`SerialChain::data`] holds every buffer, so
//! evaluations never allocate.
//!
//! ```
//! use capl_kinematics::SerialChain;
//!
//! let urdf = std::fs::read_to_string(concat!(
//!     env!("CARGO_MANIFEST_DIR"),
//!     "/../../datasets/robots/kuka_iiwa7_r800.urdf"
//! ))
//! .unwrap();
//! let chain = SerialChain::from_urdf_str(&urdf, "iiwa_link_0", "iiwa_link_ee").unwrap();
//! let mut data = chain.data();
//! chain.tool_features(&[0.0; 7], &mut data).unwrap();
//! assert!((data.tool_position().z - 1.266).abs() < 1e-12);
//! let j_t = data.tool_jacobian(); // 9 x 7, eq 29
//! let phi_b = data.phi_b(); // [p_T; x_T; y_T; 1], eq 30
//! assert_eq!((j_t.nrows(), j_t.ncols(), phi_b[9]), (9, 7, 1.0));
//! ```
//!
//! Robot models written from published parameters live in `datasets/robots/`
//! (`kuka_iiwa7_r800.urdf`, `kuka_lwr4plus.urdf`).

mod chain;
mod data;
pub mod error;
mod tree;
mod trig;
mod wrench;

pub use chain::{
    Joint, JointKind, JointLimits, SerialChain, URDF_DEPTH_LIMIT, URDF_SIZE_LIMIT, read_urdf_file,
};
pub use data::{ChainData, Matrix6xN, Matrix9xN};
pub use error::{KinematicsError, Result};
pub use nalgebra;
pub use tree::{LinkTransform, LinkTree, TreeBinding};
pub use wrench::Wrench;

//! capl: constraint-aware learning of policies by demonstration (Armesto et al., "Constraint-
//! aware learning of policies by demonstration", IJRR 2018), in one dependency.
//!
//! The workspace's crates, re-exported under short names, and the [`pipeline`] of steps that
//! `cargo xtask reproduce-paper`, the `capl` CLI and the Python package share. Figures are
//! the capl-plot crate's.
//!
//! | module | crate | job |
//! |---|---|---|
//! | [`linalg`] | capl-linalg | GEVP/SVD kernels, projectors, least squares |
//! | [`kinematics`] | capl-kinematics | URDF chains, FK, Jacobians, wrenches |
//! | [`dataset`] | capl-dataset | MCAP datasets, ROS 2 import |
//! | [`constraint`] | capl-constraint | constraint learning (eqs 13-21), similarity (eq 46) |
//! | [`policy`] | capl-policy | null-space policies (eqs 24-39), model files |
//! | [`sim`] | capl-sim | simulated wiping world and generators |
//! | [`control`] | capl-control | force-based controller (eqs 40-44) |
//!
//! Data flows one way: dataset → kinematic features → constraint → null-space split →
//! policy fit → model file → controller → report.

pub use capl_constraint as constraint;
pub use capl_control as control;
pub use capl_dataset as dataset;
pub use capl_io as io;
pub use capl_kinematics as kinematics;
pub use capl_linalg as linalg;
pub use capl_policy as policy;
pub use capl_sim as sim;

pub mod error;
pub mod pipeline;
pub mod scene;

pub use error::{PipelineError, Result};

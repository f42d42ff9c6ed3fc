//! The force-based surface-alignment controller of Armesto et al., IJRR 2018 (§5), and the
//! closed-loop execution of learnt null-space policies (eqs 42-44).
//!
//! | paper | item |
//! |---|---|
//! | force task `e_F`, `J_F` (eqs 40-41), PD against sponge vibration | [`PrimaryTask::Force`], [`ControllerConfig`] |
//! | geometric alignment task on a known plane (eq 27, Fig 10) | [`PrimaryTask::Geometric`] |
//! | `u = T_o⁻¹ [b_o; κ; γ]` (eqs 42-43); `u = A_o⁺ b_o + N_o π` | [`Controller::step`] |
//! | gains from the servo bandwidth, latency and contact; stability margins | [`ControllerConfig::retune`], [`ControllerConfig::margins`], [`tuning`] |
//! | approach / wipe / retreat / stop / fault | [`Mode`], [`Command`] |
//! | any policy, a user's own included | [`ControlPolicy`], [`JointSpace`], [`PlanarTask`], [`Controller::with_policy`] |
//!
//! ```no_run
//! # use capl_control::{Controller, ControllerConfig, PrimaryTask};
//! # fn demo(chain: capl_kinematics::SerialChain, policy: capl_policy::LoadedPolicy,
//! #         q: &[f64], wrench: capl_kinematics::Wrench) -> capl_control::Result<()> {
//! let mut ctl = Controller::new(chain, policy, PrimaryTask::Force, ControllerConfig::default())?;
//! // In the 1 kHz loop: joint positions and the F/T reading in, joint velocities out.
//! let cmd = ctl.step(q, &wrench, 1e-3)?;
//! println!("{:?}: {:?}", cmd.mode, cmd.u);
//! # Ok(()) }
//! ```

mod config;
mod controller;
pub mod error;
mod policy;
pub mod tuning;

pub use config::{CONTACT_CHECK_TIME, ControllerConfig, Margins, PrimaryTask, TUNING_INPUTS};
pub use controller::{Command, Controller, FaultKind, Mode};
pub use error::{ControlError, Result};
pub use policy::{ControlPolicy, JointSpace, PlanarTask, from_model};

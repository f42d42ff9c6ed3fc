//! The earlier methods capl is compared with, and the comparison itself: what `cargo xtask
//! compare` runs. capl's own method never needs any of it, and no core crate depends on this
//! one.
//!
//! | module | contents |
//! |---|---|
//! | [`lin2015`] | Lin et al. 2015: constant (hyperspherical search) and state-dependent (`θ(x) = W φ(x)`, Levenberg-Marquardt) constraint estimates |
//! | [`policies`] | Howard et al. 2009 (policy from `r̂ r̂ᵀ` of the actions) and Towell et al. 2010 (null-space components per trajectory) |
//! | [`nls`] | Levenberg-Marquardt behind a slice interface (the `levenberg-marquardt` crate, with its own nalgebra) |
//! | [`protocol`] | the 2-D protocol of the field's comparisons ([`Protocol2d`]) |
//! | [`compare`] | every [`Method`] on one train/test split ([`compare_methods`]) |

pub mod compare;
mod error;
pub mod lin2015;
pub mod nls;
pub mod policies;
pub mod protocol;

pub use compare::{CompareConfig, Method, MethodScore, compare_methods};
pub use error::{BaselineError, Result};
pub use lin2015::{
    Lin2015Constant, Lin2015Options, Lin2015StateDependent, lin2015_constant,
    lin2015_state_dependent,
};
pub use nls::{LmOptions, LmReport, NonlinearLeastSquares, levenberg_marquardt};
pub use policies::{Towell2010, fit_howard2009, towell2010};
pub use protocol::{Protocol2d, Trajectory2d, add_noise, policy_2d};

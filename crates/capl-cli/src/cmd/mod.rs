//! One module per command; each parses nothing (clap did), calls the `capl` pipeline, and
//! prints text or one JSON document.

pub(crate) mod evaluate;
pub(crate) mod import;
pub(crate) mod inspect;
pub(crate) mod kinematics;
pub(crate) mod learn;
pub(crate) mod segment;
pub(crate) mod simulate;
pub(crate) mod stats;

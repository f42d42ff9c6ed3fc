//! Nothing to build: the script exists so that the build-dependencies (the proc-macros' `syn`
//! features) take part in feature resolution.
fn main() {}

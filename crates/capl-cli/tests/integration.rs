//! capl-cli's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod cli;
mod hostile;
mod tracker;
mod tutorial;

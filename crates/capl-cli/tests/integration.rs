//! capl-cli's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod cli;
mod hostile;
mod live;
mod tracker;
mod tutorial;

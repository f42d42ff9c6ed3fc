//! capl-sim's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod generators;
mod physics;

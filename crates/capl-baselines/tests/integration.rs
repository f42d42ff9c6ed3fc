//! capl-baselines's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod lin2015;
mod policies;
mod protocol;

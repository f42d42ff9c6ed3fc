//! capl-policy's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod circle;
mod fuzz;
mod identities;
mod limit_cycle;
mod particle;
mod planar_task;

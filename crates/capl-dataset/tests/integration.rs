//! capl-dataset's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod checksums;
mod fuzz;
mod glitches;
mod ros2_import;
mod roundtrip;
mod streaming;

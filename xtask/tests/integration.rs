//! xtask's tests, gathered in one test binary so that the workspace is linked once for them.

mod architecture;
mod tasks;

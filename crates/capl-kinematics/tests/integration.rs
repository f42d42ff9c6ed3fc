//! capl-kinematics's integration tests, gathered in one test binary so that the workspace is linked once
//! for them (the allocation-counting tests keep their own process: they install a global
//! allocator).

mod fuzz;
mod hostile_urdf;
mod kinematics;
mod tree;

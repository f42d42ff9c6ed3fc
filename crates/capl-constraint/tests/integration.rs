//! capl-constraint's integration tests, gathered in one test binary so that the workspace is linked once
//! for them (the allocation-counting tests keep their own process: they install a global
//! allocator).

mod support;

mod bad_input;
mod estimation;
mod properties;
mod robust;
mod segmentation;

//! capl's integration tests, gathered in one test binary so that the workspace is linked once
//! for them.

mod curved_constraints;
mod identifiable_constraints;
mod loop_fit;
mod other_chains;
mod scene;
mod segmentation_from_data;
mod streaming_learn;
mod tracker_flow;

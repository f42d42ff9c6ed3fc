//! Python bindings of capl: the extension module `capl._capl`, re-exported by the Python
//! package `capl` (`python/capl/__init__.py`, stubs in `__init__.pyi`).
//!
//! A thin layer: arguments are checked and converted (numpy arrays in, samples as rows), the
//! GIL is released, and the workspace's crates do the work. Errors become the `capl.Error`
//! hierarchy with the Rust message.

mod arrays;
mod constraint;
mod control;
mod data;
mod error;
mod kinematics;
mod policy;

use pyo3::prelude::*;

/// The extension module.
#[pymodule]
fn _capl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<kinematics::Chain>()?;
    m.add_class::<data::Demonstration>()?;
    m.add_class::<data::Dataset>()?;
    m.add_function(wrap_pyfunction!(data::read_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(data::write_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(data::import_ros2, m)?)?;
    m.add_class::<constraint::ConstraintModel>()?;
    m.add_function(wrap_pyfunction!(constraint::learn_constraint, m)?)?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<policy::Model>()?;
    m.add_function(wrap_pyfunction!(policy::fit_policy, m)?)?;
    m.add_function(wrap_pyfunction!(policy::learn, m)?)?;
    m.add_function(wrap_pyfunction!(policy::learn_recordings, m)?)?;
    m.add_function(wrap_pyfunction!(policy::recording_stats, m)?)?;
    m.add_function(wrap_pyfunction!(policy::learn_from_stats, m)?)?;
    m.add_function(wrap_pyfunction!(policy::merge_stats, m)?)?;
    m.add_function(wrap_pyfunction!(policy::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(policy::nupe, m)?)?;
    m.add_function(wrap_pyfunction!(policy::nppe, m)?)?;
    m.add_function(wrap_pyfunction!(policy::ncpe, m)?)?;
    m.add_class::<control::Controller>()?;
    m.add_class::<control::Surface>()?;
    m.add_class::<control::World>()?;
    m.add_function(wrap_pyfunction!(control::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(control::serve_live, m)?)?;
    Ok(())
}

//! `capl.Demonstration` and `capl.Dataset`: capl datasets and ROS 2 recordings as numpy
//! arrays.
//!
//! Reading copies each series once into numpy-owned, read-only arrays; the attributes then
//! return those arrays without copying. Building a `Demonstration` from arrays copies them
//! once into the validated Rust demonstration.

use std::collections::BTreeMap;
use std::path::PathBuf;

use capl::dataset::{
    self, Dataset as RsDataset, DatasetMetadata, Demonstration as RsDemo, Differentiator,
    GlitchOptions, OutlierPolicy, Ros2Import, TimeSource, VelocityChoice, VelocitySource,
    WrenchSeries,
};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::Arg;
use crate::error::{OrRaise, PyRes, input};
use crate::kinematics::Chain;

/// One demonstration: times `t` (s, from the first sample), positions `q` and actions `u`
/// (`(T, n)`), optionally a wrench `(T, 6)`, with names and metadata.
#[pyclass(module = "capl", name = "Demonstration", frozen)]
pub(crate) struct Demonstration {
    pub(crate) inner: RsDemo,
    t: Py<PyArray1<f64>>,
    q: Py<PyArray2<f64>>,
    u: Py<PyArray2<f64>>,
    wrench: Option<Py<PyArray2<f64>>>,
}

fn read_only<'py, D: numpy::ndarray::Dimension>(
    a: Bound<'py, numpy::PyArray<f64, D>>,
) -> Bound<'py, numpy::PyArray<f64, D>> {
    // Python-side mutation would desynchronise the arrays from the validated demonstration.
    let _ = a.call_method1("setflags", (false,));
    a
}

impl Demonstration {
    /// Wraps a validated demonstration (one copy of each series into numpy).
    pub(crate) fn wrap(py: Python<'_>, inner: RsDemo) -> PyRes<Self> {
        let (n, t) = (inner.dof(), inner.len());
        let shape = |v: &[f64], c: usize| {
            Array2::from_shape_vec((t, c), v.to_vec())
                .map_err(|e| input(format!("internal shape error: {e}")))
        };
        let times = read_only(Array1::from_vec(inner.times_s()).into_pyarray(py)).unbind();
        let q = read_only(shape(inner.q(), n)?.into_pyarray(py)).unbind();
        let u = read_only(shape(inner.u(), n)?.into_pyarray(py)).unbind();
        let wrench = match inner.wrench() {
            Some(w) => Some(read_only(shape(&w.data, 6)?.into_pyarray(py)).unbind()),
            None => None,
        };
        Ok(Self {
            inner,
            t: times,
            q,
            u,
            wrench,
        })
    }
}

fn stamps_from_seconds(t: &[f64]) -> PyRes<Vec<u64>> {
    t.iter()
        .enumerate()
        .map(|(k, &s)| {
            if !(0.0..1.8e10).contains(&s) {
                Err(input(format!(
                    "t[{k}] = {s}: times are seconds, finite and non-negative (subtract the first \
                     time of an epoch clock if needed)"
                )))
            } else {
                Ok((s * 1e9).round() as u64)
            }
        })
        .collect()
}

#[pymethods]
impl Demonstration {
    /// A demonstration named `name` of the joints `joint_names` (chain order), with times `t`
    /// (`(T,)`, seconds, strictly increasing), positions `q` and actions `u` (`(T, n)`).
    /// `u=None` differentiates `q` (second-order central differences on the actual times).
    /// `wrench` (`(T, 6)`: force then torque) is in the frame `wrench_frame`.
    #[new]
    #[pyo3(signature = (name, joint_names, t, q, u=None, wrench=None, wrench_frame="ft_sensor", metadata=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        name: String,
        joint_names: Vec<String>,
        t: &Bound<'_, PyAny>,
        q: &Bound<'_, PyAny>,
        u: Option<&Bound<'_, PyAny>>,
        wrench: Option<&Bound<'_, PyAny>>,
        wrench_frame: &str,
        metadata: Option<BTreeMap<String, String>>,
    ) -> PyRes<Self> {
        let n = joint_names.len();
        let t_arg = Arg::new("t", t)?;
        t_arg.expect_ndim(&[1], "a (T,) array of times in seconds")?;
        let stamps = stamps_from_seconds(&t_arg.c_order())?;
        let t_len = stamps.len();
        let rows = |arg: &Arg<'_>, cols: usize| -> PyRes<Vec<f64>> {
            let s = arg.samples(Some(cols))?;
            if s.len() != t_len {
                return Err(input(format!(
                    "{}: {} rows but t has {} times",
                    arg.name(),
                    s.len(),
                    t_len
                )));
            }
            Ok(crate::arrays::rows_of(s.mat()))
        };
        let q = rows(&Arg::new("q", q)?, n)?;
        let (u, source) = match u {
            Some(u) => (rows(&Arg::new("u", u)?, n)?, VelocitySource::Commanded),
            None => {
                let m = Differentiator::Central;
                (
                    py.detach(|| dataset::differentiate(&stamps, &q, n, m))
                        .or_raise()?,
                    VelocitySource::Differentiated(m.describe()),
                )
            }
        };
        let mut demo = py
            .detach(|| RsDemo::new(name, joint_names, stamps, q, u, source))
            .or_raise()?;
        if let Some(w) = wrench {
            let data = rows(&Arg::new("wrench", w)?, 6)?;
            demo = demo
                .with_wrench(WrenchSeries {
                    frame: wrench_frame.to_owned(),
                    data,
                })
                .or_raise()?;
        }
        for (k, v) in metadata.unwrap_or_default() {
            demo = demo.with_metadata(k, v);
        }
        Self::wrap(py, demo)
    }

    /// The name.
    #[getter]
    fn name(&self) -> &str {
        self.inner.name()
    }

    /// Joint names, in the column order of `q` and `u`.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.joint_names().to_vec()
    }

    /// Times (s) from the first sample, `(T,)` (read-only, no copy).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.t.bind(py).clone()
    }

    /// Timestamps (ns), `(T,)` uint64 (a copy).
    #[getter]
    fn stamps_ns<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        self.inner.stamps_ns().to_vec().into_pyarray(py)
    }

    /// Joint positions, `(T, n)` (read-only, no copy).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.q.bind(py).clone()
    }

    /// Actions (joint velocities), `(T, n)` (read-only, no copy).
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.u.bind(py).clone()
    }

    /// Wrench `(T, 6)` (force then torque) or `None` (read-only, no copy).
    #[getter]
    fn wrench<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.wrench.as_ref().map(|w| w.bind(py).clone())
    }

    /// Frame of the wrench, or `None`.
    #[getter]
    fn wrench_frame(&self) -> Option<String> {
        self.inner.wrench().map(|w| w.frame.clone())
    }

    /// Where `u` came from: `"measured"`, `"commanded"` or `"differentiated: …"`.
    #[getter]
    fn velocity_source(&self) -> String {
        self.inner.velocity_source().as_text()
    }

    /// Free-form metadata.
    #[getter]
    fn metadata(&self) -> BTreeMap<String, String> {
        self.inner.metadata().clone()
    }

    /// Labelled segments: `(label, start_s, end_s)` each.
    #[getter]
    fn annotations(&self) -> Vec<(String, f64, f64)> {
        self.inner
            .annotations()
            .iter()
            .map(|a| (a.label.clone(), a.start_s, a.end_s))
            .collect()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Demonstration(name='{}', samples={}, dof={}, wrench={})",
            self.inner.name(),
            self.inner.len(),
            self.inner.dof(),
            self.inner.wrench().is_some()
        )
    }
}

/// Demonstrations with the dataset's metadata (robot, URDF file and hash).
#[pyclass(module = "capl", name = "Dataset", frozen)]
pub(crate) struct Dataset {
    metadata: DatasetMetadata,
    demos: Vec<Py<Demonstration>>,
}

#[pymethods]
impl Dataset {
    /// The robot's name.
    #[getter]
    fn robot(&self) -> &str {
        &self.metadata.robot
    }

    /// The URDF file the joint order refers to, if recorded.
    #[getter]
    fn urdf_file(&self) -> Option<&str> {
        self.metadata.urdf_file.as_deref()
    }

    /// SHA-256 of that URDF, if recorded.
    #[getter]
    fn urdf_sha256(&self) -> Option<&str> {
        self.metadata.urdf_sha256.as_deref()
    }

    /// The demonstrations, in order.
    #[getter]
    pub(crate) fn demonstrations(&self, py: Python<'_>) -> Vec<Py<Demonstration>> {
        self.demos.iter().map(|d| d.clone_ref(py)).collect()
    }

    fn __len__(&self) -> usize {
        self.demos.len()
    }

    fn __getitem__(&self, py: Python<'_>, i: isize) -> PyRes<Py<Demonstration>> {
        let n = self.demos.len() as isize;
        let k = if i < 0 { i + n } else { i };
        if !(0..n).contains(&k) {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "demonstration {i} of {n}"
            )));
        }
        Ok(self.demos[k as usize].clone_ref(py))
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset(robot='{}', demonstrations={})",
            self.metadata.robot,
            self.demos.len()
        )
    }
}

/// Reads a capl dataset file (MCAP).
#[pyfunction]
pub(crate) fn read_dataset(py: Python<'_>, path: PathBuf) -> PyRes<Dataset> {
    let ds = py.detach(|| dataset::read_dataset(&path)).or_raise()?;
    let demos = ds
        .demonstrations
        .into_iter()
        .map(|d| Py::new(py, Demonstration::wrap(py, d)?))
        .collect::<PyRes<Vec<_>>>()?;
    Ok(Dataset {
        metadata: ds.metadata,
        demos,
    })
}

/// Writes `demonstrations` as a capl dataset file (atomically). With `chain` the dataset
/// records its robot, URDF file and hash, so `capl learn` can check them, and carries what
/// Foxglove's 3D panel draws: the URDF, every link's transform at every sample, the tool's
/// path.
#[pyfunction]
#[pyo3(signature = (path, demonstrations, chain=None, robot=None))]
pub(crate) fn write_dataset(
    py: Python<'_>,
    path: PathBuf,
    demonstrations: Vec<Py<Demonstration>>,
    chain: Option<&Chain>,
    robot: Option<String>,
) -> PyRes<()> {
    let mut metadata = DatasetMetadata::new(
        robot
            .or_else(|| chain.map(|c| c.chain.robot_name().to_owned()))
            .unwrap_or_else(|| "unknown".into()),
    );
    if let Some(c) = chain {
        metadata.urdf_file = Some(c.robot.urdf_file.clone());
        metadata.urdf_sha256 = Some(c.robot.urdf_sha256.clone());
    }
    metadata.generator = Some(format!("capl-py {}", env!("CARGO_PKG_VERSION")));
    let ds = RsDataset {
        metadata,
        demonstrations: demonstrations
            .iter()
            .map(|d| d.get().inner.clone())
            .collect(),
    };
    py.detach(|| match chain {
        Some(c) => {
            let mut scene = capl::scene::RobotScene::for_dataset(&c.urdf, &c.chain, &ds)?;
            dataset::write_dataset_with_scene(&path, &ds, &mut scene)?;
            Ok::<_, capl::PipelineError>(())
        }
        None => Ok(dataset::write_dataset(&path, &ds)?),
    })
    .or_raise()
}

/// `time` of the ROS 2 readers: `"header"` or `"log"`.
pub(crate) fn time_source_of(time: &str) -> PyRes<TimeSource> {
    match time {
        "header" => Ok(TimeSource::HeaderStamp),
        "log" => Ok(TimeSource::LogTime),
        v => Err(input(format!("time: '{v}' is not one of 'header', 'log'"))),
    }
}

/// `outliers` of the ROS 2 readers: `"drop"`, `"keep"` or `"error"`.
pub(crate) fn outlier_policy_of(outliers: &str) -> PyRes<OutlierPolicy> {
    match outliers {
        "drop" => Ok(OutlierPolicy::Drop),
        "keep" => Ok(OutlierPolicy::Keep),
        "error" => Ok(OutlierPolicy::Error),
        v => Err(input(format!(
            "outliers: '{v}' is not one of 'drop', 'keep', 'error'"
        ))),
    }
}

/// Imports a ROS 2 recording (MCAP: `sensor_msgs/JointState`, optionally
/// `geometry_msgs/WrenchStamped`) as a demonstration, with what the import saw as a dict.
///
/// With `chain`, the joints are taken in chain order and the chain's speed limits find
/// glitches. `velocity`: `"message"` (the JointState velocities), `"central"` (differentiate
/// the positions) or `"savgol"` (Savitzky-Golay, `window`/`order`). `time`: `"header"` or
/// `"log"`. `outliers`: `"drop"`, `"keep"` or `"error"`.
#[pyfunction]
#[pyo3(signature = (path, chain=None, joint_topic="/joint_states", wrench_topic=None, velocity="message", window=11, order=3, time="header", outliers="drop", name=None, skip_damaged_chunks=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn import_ros2<'py>(
    py: Python<'py>,
    path: PathBuf,
    chain: Option<&Chain>,
    joint_topic: &str,
    wrench_topic: Option<String>,
    velocity: &str,
    window: usize,
    order: usize,
    time: &str,
    outliers: &str,
    name: Option<String>,
    skip_damaged_chunks: bool,
) -> PyRes<(Demonstration, Bound<'py, PyDict>)> {
    let velocity = match velocity {
        "message" => VelocityChoice::FromMessage,
        "central" => VelocityChoice::Differentiate(Differentiator::Central),
        "savgol" => VelocityChoice::Differentiate(Differentiator::SavitzkyGolay { window, order }),
        v => {
            return Err(input(format!(
                "velocity: '{v}' is not one of 'message', 'central', 'savgol'"
            )));
        }
    };
    let (time_source, policy) = (time_source_of(time)?, outlier_policy_of(outliers)?);
    let opts = Ros2Import {
        joint_topic: joint_topic.to_owned(),
        wrench_topic,
        joint_names: chain.map(|c| c.chain.joint_names().map(str::to_owned).collect()),
        time_source,
        velocity,
        name,
        glitches: GlitchOptions {
            policy,
            speed_limits: chain.map(|c| c.chain.limits().map(|l| l.velocity).collect()),
            ..GlitchOptions::default()
        },
        skip_damaged_chunks,
    };
    let (demo, report) = py
        .detach(|| dataset::import_ros2(&path, &opts))
        .or_raise()?;
    let d = PyDict::new(py);
    d.set_item("joint_messages", report.joint_messages)?;
    d.set_item("wrench_messages", report.wrench_messages)?;
    d.set_item("other_messages", report.other_messages)?;
    d.set_item("stamp_fallbacks", report.stamp_fallbacks)?;
    d.set_item("wrench_held", report.wrench_held)?;
    d.set_item("truncated_at", report.truncation.as_ref().map(|t| t.offset))?;
    d.set_item("glitches_repeated_stamps", report.glitches.repeated_stamps)?;
    d.set_item("glitches_over_speed", report.glitches.over_speed)?;
    d.set_item("glitches_jumps", report.glitches.jumps)?;
    d.set_item("dropped", report.glitches.dropped)?;
    d.set_item(
        "skipped_chunks",
        report
            .skipped_chunks
            .iter()
            .map(|c| (c.offset, c.length, c.error.to_string()))
            .collect::<Vec<_>>(),
    )?;
    Ok((Demonstration::wrap(py, demo)?, d))
}

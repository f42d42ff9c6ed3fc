//! The data model: demonstrations (joint states, actions, optional wrench, annotations) and
//! datasets of them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};

/// Where the actions `u` came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum VelocitySource {
    /// Recorded joint velocities (JointState `velocity`).
    Measured,
    /// Differentiated from the positions (paper Note 3); the string describes the method.
    Differentiated(String),
    /// Commanded or generated (e.g. a simulator's velocity commands).
    Commanded,
}

impl VelocitySource {
    /// A stable text form, stored in dataset files.
    pub fn as_text(&self) -> String {
        match self {
            Self::Measured => "measured".into(),
            Self::Commanded => "commanded".into(),
            Self::Differentiated(m) => format!("differentiated: {m}"),
        }
    }

    /// Parses [`as_text`](Self::as_text).
    pub fn from_text(s: &str) -> Option<Self> {
        match s {
            "measured" => Some(Self::Measured),
            "commanded" => Some(Self::Commanded),
            _ => s
                .strip_prefix("differentiated: ")
                .map(|m| Self::Differentiated(m.to_owned())),
        }
    }
}

/// A force/torque series: 6 x T, force then torque, in a named frame.
#[derive(Debug, Clone, PartialEq)]
pub struct WrenchSeries {
    /// Frame the wrench is expressed in (e.g. the sensor frame).
    pub frame: String,
    /// `6 x T` column-major: `[f_x, f_y, f_z, m_x, m_y, m_z]` per sample.
    pub data: Vec<f64>,
}

/// A labelled time segment of a demonstration, optionally with ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Annotation {
    /// Label (e.g. `"table 3"`, `"transition"`).
    pub label: String,
    /// Start, seconds from the demonstration's first sample.
    pub start_s: f64,
    /// End, seconds from the demonstration's first sample.
    pub end_s: f64,
    /// Ground-truth values for simulated data, e.g. `"plane_normal": [nx, ny, nz]`,
    /// `"plane_point": [px, py, pz]`.
    #[serde(default)]
    pub truth: BTreeMap<String, Vec<f64>>,
}

/// One demonstration: `T` samples of joint positions `q` and actions `u` (`n x T`,
/// column-major), timestamps in nanoseconds, and optional wrench, annotations and metadata.
///
/// Built with [`Demonstration::new`], which validates sizes, finiteness and strictly increasing
/// timestamps; the fields are then read through accessors so the invariants hold.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    name: String,
    joint_names: Vec<String>,
    stamps_ns: Vec<u64>,
    q: Vec<f64>,
    u: Vec<f64>,
    velocity_source: VelocitySource,
    wrench: Option<WrenchSeries>,
    annotations: Vec<Annotation>,
    metadata: BTreeMap<String, String>,
}

impl Demonstration {
    /// A demonstration named `name` for joints `joint_names` (`n`, chain order), with
    /// timestamps `stamps_ns` (`T`, nanoseconds, strictly increasing), positions `q` and actions
    /// `u` (`n x T` column-major each).
    ///
    /// # Errors
    /// [`DatasetError::DimensionMismatch`], [`DatasetError::NonMonotonicTime`] (with the index),
    /// [`DatasetError::NonFinite`] (field, component, index and time),
    /// [`DatasetError::InvalidOption`] for an empty name or no joints.
    pub fn new(
        name: impl Into<String>,
        joint_names: Vec<String>,
        stamps_ns: Vec<u64>,
        q: Vec<f64>,
        u: Vec<f64>,
        velocity_source: VelocitySource,
    ) -> Result<Self> {
        let name = name.into();
        if name.is_empty() {
            return Err(DatasetError::InvalidOption {
                name: "demonstration name",
                value: String::new(),
                hint: "give every demonstration a name",
            });
        }
        let n = joint_names.len();
        if n == 0 {
            return Err(DatasetError::InvalidOption {
                name: "joint names",
                value: "[]".into(),
                hint: "a demonstration needs at least one joint",
            });
        }
        let t = stamps_ns.len();
        let what = format!("demonstration '{name}'");
        for (field, v) in [("q", &q), ("u", &u)] {
            if v.len() != n * t {
                return Err(DatasetError::DimensionMismatch {
                    what: format!("{what}: {field} entries (joints x samples)"),
                    expected: n * t,
                    found: v.len(),
                });
            }
        }
        check_monotonic(&what, &stamps_ns)?;
        check_finite(&what, "position", &q, n, &stamps_ns)?;
        check_finite(&what, "velocity", &u, n, &stamps_ns)?;
        Self::new_prevalidated(name, joint_names, stamps_ns, q, u, velocity_source)
    }

    /// [`new`](Self::new) without the stamp and value checks, for data the caller has already
    /// validated (the import checks them while naming file and topic). Sizes must be right.
    pub(crate) fn new_prevalidated(
        name: String,
        joint_names: Vec<String>,
        stamps_ns: Vec<u64>,
        q: Vec<f64>,
        u: Vec<f64>,
        velocity_source: VelocitySource,
    ) -> Result<Self> {
        let (n, t) = (joint_names.len(), stamps_ns.len());
        if name.is_empty() || n == 0 || q.len() != n * t || u.len() != n * t {
            return Err(DatasetError::DimensionMismatch {
                what: format!("demonstration '{name}': joints x samples"),
                expected: n * t,
                found: q.len().max(u.len()),
            });
        }
        Ok(Self {
            name,
            joint_names,
            stamps_ns,
            q,
            u,
            velocity_source,
            wrench: None,
            annotations: Vec::new(),
            metadata: BTreeMap::new(),
        })
    }

    /// Adds a wrench series (`6 x T`).
    ///
    /// # Errors
    /// [`DatasetError::DimensionMismatch`] or [`DatasetError::NonFinite`].
    pub fn with_wrench(mut self, wrench: WrenchSeries) -> Result<Self> {
        let t = self.len();
        if wrench.data.len() != 6 * t {
            return Err(DatasetError::DimensionMismatch {
                what: format!(
                    "demonstration '{}': wrench entries (6 x samples)",
                    self.name
                ),
                expected: 6 * t,
                found: wrench.data.len(),
            });
        }
        let what = format!("demonstration '{}'", self.name);
        check_finite(&what, "wrench", &wrench.data, 6, &self.stamps_ns)?;
        self.wrench = Some(wrench);
        Ok(self)
    }

    /// Adds an annotation.
    ///
    /// # Errors
    /// [`DatasetError::InvalidOption`] when `end_s < start_s` or a bound is not finite.
    pub fn with_annotation(mut self, a: Annotation) -> Result<Self> {
        if !(a.start_s.is_finite() && a.end_s.is_finite() && a.end_s >= a.start_s) {
            return Err(DatasetError::InvalidOption {
                name: "annotation interval",
                value: format!("[{}, {}]", a.start_s, a.end_s),
                hint: "start and end must be finite with end >= start",
            });
        }
        self.annotations.push(a);
        Ok(self)
    }

    /// Sets a free metadata entry.
    pub fn with_metadata(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.metadata.insert(key.into(), value.into());
        self
    }

    /// Name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Joint names, chain order.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Number of joints `n`.
    pub fn dof(&self) -> usize {
        self.joint_names.len()
    }

    /// Number of samples `T`.
    pub fn len(&self) -> usize {
        self.stamps_ns.len()
    }

    /// `true` without samples.
    pub fn is_empty(&self) -> bool {
        self.stamps_ns.is_empty()
    }

    /// Timestamps, nanoseconds (absolute, as recorded).
    pub fn stamps_ns(&self) -> &[u64] {
        &self.stamps_ns
    }

    /// Times in seconds from the first sample.
    pub fn times_s(&self) -> Vec<f64> {
        let t0 = self.stamps_ns.first().copied().unwrap_or(0);
        self.stamps_ns
            .iter()
            .map(|&t| (t - t0) as f64 * 1e-9)
            .collect()
    }

    /// Joint positions `q`, `n x T` column-major.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Actions `u` (joint velocities), `n x T` column-major.
    pub fn u(&self) -> &[f64] {
        &self.u
    }

    /// Where `u` came from.
    pub fn velocity_source(&self) -> &VelocitySource {
        &self.velocity_source
    }

    /// The wrench series, if recorded.
    pub fn wrench(&self) -> Option<&WrenchSeries> {
        self.wrench.as_ref()
    }

    /// Annotations.
    pub fn annotations(&self) -> &[Annotation] {
        &self.annotations
    }

    /// Free metadata.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }
}

/// Dataset-wide metadata.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DatasetMetadata {
    /// Robot name (e.g. `"kuka_iiwa7_r800"`).
    pub robot: String,
    /// URDF file name the joint order refers to.
    pub urdf_file: Option<String>,
    /// SHA-256 of that URDF (hex), see [`sha256_hex`].
    pub urdf_sha256: Option<String>,
    /// Units (default description: SI, rad, rad/s, s, N, N m).
    pub units: String,
    /// Generator of simulated data (e.g. `"capl-sim 0.1.0: iiwa7 wiping"`).
    pub generator: Option<String>,
    /// Seed of simulated data.
    pub seed: Option<u64>,
    /// Anything else.
    pub extra: BTreeMap<String, String>,
}

impl DatasetMetadata {
    /// Metadata for `robot` with SI units and nothing else.
    pub fn new(robot: impl Into<String>) -> Self {
        Self {
            robot: robot.into(),
            units: UNITS.into(),
            ..Self::default()
        }
    }
}

/// The units capl datasets use.
pub const UNITS: &str = "SI: positions rad (revolute) or m (prismatic), velocities rad/s or m/s, \
                         time s (stamps ns), force N, torque N m";

/// Demonstrations plus dataset metadata.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Dataset {
    /// Dataset metadata.
    pub metadata: DatasetMetadata,
    /// The demonstrations, in order.
    pub demonstrations: Vec<Demonstration>,
}

/// Lowercase hex SHA-256 of `bytes` (for [`DatasetMetadata::urdf_sha256`]).
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

pub(crate) fn check_monotonic(what: &str, stamps: &[u64]) -> Result<()> {
    for (i, w) in stamps.windows(2).enumerate() {
        if w[1] <= w[0] {
            return Err(DatasetError::NonMonotonicTime {
                what: what.to_owned(),
                index: i + 1,
                time_ns: w[1],
                previous_ns: w[0],
            });
        }
    }
    Ok(())
}

pub(crate) fn check_finite(
    what: &str,
    field: &'static str,
    v: &[f64],
    rows: usize,
    stamps: &[u64],
) -> Result<()> {
    if let Some(k) = v.iter().position(|x| !x.is_finite()) {
        let index = k / rows.max(1);
        let t0 = stamps.first().copied().unwrap_or(0);
        return Err(DatasetError::NonFinite {
            what: what.to_owned(),
            field,
            component: k % rows.max(1),
            index,
            time_s: stamps.get(index).map_or(0.0, |&t| (t - t0) as f64 * 1e-9),
            value: v[k],
        });
    }
    Ok(())
}

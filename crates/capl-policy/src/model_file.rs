//! Model files: a learnt constraint and policy with the robot they belong to, as versioned JSON
//! written atomically.
//!
//! ```text
//! {
//!   "format": "capl-policy", "version": 1,
//!   "robot": { "name", "urdf_file", "urdf_sha256", "base_link", "tip_link", "dof",
//!              "joint_names", "tool_xyz", "tool_quaternion_xyzw" },
//!   "constraint": { "regressor": {"kind": "planar-surface", "task": false} | {"kind": "constant", ...},
//!                   "w_a": [[...] s rows], "w_b": [[...]], "eigenvalues": [...] },
//!   "policy": { "kind": "planar-task" | "linear" | "locally-weighted", ... parameters },
//!   "training": { "demonstrations": [{ "name", "samples", "j", "j1", "j2" }], "notes": [...] }
//! }
//! ```
//!
//! Loading checks the format name and version; [`LearnedPolicy::check_robot`] checks robot
//! name, degrees of freedom, joint names and URDF SHA-256 against the chain the user loads, and
//! refuses a mismatch with an error that says which field differs.

use std::io::Write;
use std::path::{Path, PathBuf};

use capl_constraint::{
    AnyRegressor, Constant, ConstraintModel, ConstraintRegressor, LocallyWeighted, PlanarSurface,
    ReceptiveFields,
};
use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use capl_linalg::RankTolerance;
use capl_linalg::faer::Mat;
use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};
use crate::features::{LinearFeatures, LocallyWeightedFeatures, LocallyWeightedScratch};
use crate::planar::{
    Constrained, KappaBasis, PlanarTaskFeatures, PlanarTaskPolicy, PlanarTaskWorkspace, PlaneFrame,
};
use crate::policy::{LinearPolicy, Policy, PolicyWorkspace};

/// The format name written in every model file.
pub const MODEL_FORMAT: &str = "capl-policy";
/// The model-file version this build writes and reads.
pub const MODEL_VERSION: u32 = 1;

/// The robot a model was learnt on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotInfo {
    /// Robot name from the URDF.
    pub name: String,
    /// URDF file name (informational).
    pub urdf_file: String,
    /// SHA-256 (lower-case hex) of the URDF bytes.
    pub urdf_sha256: String,
    /// Chain base link.
    pub base_link: String,
    /// Chain tip link.
    pub tip_link: String,
    /// Degrees of freedom.
    pub dof: usize,
    /// Joint names in chain order.
    pub joint_names: Vec<String>,
    /// Tool transform after the tip: translation (m).
    pub tool_xyz: [f64; 3],
    /// Tool transform after the tip: rotation as a unit quaternion `[x, y, z, w]`.
    pub tool_quaternion_xyzw: [f64; 4],
}

impl RobotInfo {
    /// The description of `chain`, loaded from the URDF file `urdf` (hashed here).
    ///
    /// # Errors
    /// [`PolicyError::ModelFile`] when the URDF cannot be read.
    pub fn from_chain(chain: &SerialChain, urdf: impl AsRef<Path>) -> Result<Self> {
        let urdf = urdf.as_ref();
        let bytes = std::fs::read(urdf).map_err(|e| PolicyError::ModelFile {
            path: urdf.to_owned(),
            message: format!("cannot read the URDF to hash it: {e}"),
        })?;
        Ok(Self::from_chain_bytes(
            chain,
            &urdf
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            &bytes,
        ))
    }

    /// The description of `chain` whose URDF text is `urdf_bytes`.
    pub fn from_chain_bytes(chain: &SerialChain, urdf_file: &str, urdf_bytes: &[u8]) -> Self {
        use sha2::Digest;
        let digest = sha2::Sha256::digest(urdf_bytes);
        let tool = chain.tool();
        let q = tool.rotation.quaternion();
        Self {
            name: chain.robot_name().to_owned(),
            urdf_file: urdf_file.to_owned(),
            urdf_sha256: digest.iter().map(|b| format!("{b:02x}")).collect(),
            base_link: chain.base_link().to_owned(),
            tip_link: chain.tip_link().to_owned(),
            dof: chain.dof(),
            joint_names: chain.joint_names().map(str::to_owned).collect(),
            tool_xyz: tool.translation.vector.into(),
            tool_quaternion_xyzw: [q.i, q.j, q.k, q.w],
        }
    }

    /// The tool transform.
    pub fn tool(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.tool_quaternion_xyzw;
        Isometry3::from_parts(
            Translation3::from(self.tool_xyz),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// The constraint regressors of a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum RegressorSpec {
    /// [`Constant`] over `n` actions, with or without the constant task.
    Constant {
        /// Action length.
        n: usize,
        /// Whether `Φ_b = [1]`.
        task: bool,
    },
    /// [`PlanarSurface`] on the file's robot, with or without the task term.
    PlanarSurface {
        /// Whether `Φ_b = [p_T; x_T; y_T; 1]`.
        task: bool,
    },
}

/// A learnt constraint: regressors and parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstraintSpec {
    /// The regressors.
    pub regressor: RegressorSpec,
    /// `w_A`, `s` rows of `w_A` entries.
    pub w_a: Vec<Vec<f64>>,
    /// `w_b`, `s` rows of `w_b` entries (empty rows for `b = 0`).
    pub w_b: Vec<Vec<f64>>,
    /// The estimation's eigenvalues (empty when not learnt).
    pub eigenvalues: Vec<f64>,
    /// Receptive fields of a position-dependent constraint (`capl_constraint::fit_local`):
    /// `A(x) = Σ_m ρ̄_m(x) w_{A,m} Φ_A(x)`, each `w_a` row holding the fields' rows one after
    /// another. Absent: one constraint everywhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fields: Option<FieldsSpec>,
}

/// Receptive fields: centres and diagonal variances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldsSpec {
    /// Centres, one per field.
    pub centres: Vec<Vec<f64>>,
    /// Diagonal variances, one per field.
    pub variances: Vec<Vec<f64>>,
}

impl FieldsSpec {
    /// The spec of `fields`.
    pub fn of(fields: &ReceptiveFields) -> Self {
        Self {
            centres: (0..fields.len())
                .map(|m| fields.centre(m).to_vec())
                .collect(),
            variances: (0..fields.len())
                .map(|m| fields.variance(m).to_vec())
                .collect(),
        }
    }

    fn build(&self) -> Result<ReceptiveFields> {
        Ok(ReceptiveFields::new(&self.centres, &self.variances)?)
    }
}

/// A learnt policy and its regressor configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PolicySpec {
    /// [`LinearPolicy`] with [`LinearFeatures`].
    Linear {
        /// State length.
        state_dim: usize,
        /// Action length.
        n: usize,
        /// Whether `φ = [x; 1]`.
        bias: bool,
        /// Parameters.
        w: Vec<f64>,
    },
    /// [`LinearPolicy`] with [`LocallyWeightedFeatures`] over [`LinearFeatures`].
    LocallyWeighted {
        /// State length.
        state_dim: usize,
        /// Action length.
        n: usize,
        /// Whether each local model has a bias.
        bias: bool,
        /// The receptive fields.
        fields: FieldsSpec,
        /// Parameters, model-major.
        w: Vec<f64>,
    },
    /// [`PlanarTaskPolicy`] on the file's robot.
    PlanarTask {
        /// [`PlaneFrame`] reference axis.
        frame_reference: [f64; 3],
        /// `κ` basis name (`"cubic"`, `"linear"` or `"circle"`).
        kappa: String,
        /// For the `"circle"` basis, its centre and radius `[c_x, c_y, ρ]` (m).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        kappa_circle: Option<[f64; 3]>,
        /// η joints (0-based).
        eta_joints: Vec<usize>,
        /// Plane-coordinate origin.
        origin: [f64; 3],
        /// Receptive fields, when locally weighted.
        fields: Option<FieldsSpec>,
        /// Parameters.
        w: Vec<f64>,
    },
}

impl PolicySpec {
    /// The spec of a planar-task policy.
    pub fn planar_task(policy: &PlanarTaskPolicy) -> Self {
        let f = policy.features();
        Self::PlanarTask {
            frame_reference: f.frame().reference(),
            kappa: f.kappa_basis().name().into(),
            kappa_circle: match f.kappa_basis() {
                KappaBasis::Circle { centre, radius } => Some([centre[0], centre[1], radius]),
                _ => None,
            },
            eta_joints: f.eta_joints().to_vec(),
            origin: f.origin(),
            fields: f.fields().map(FieldsSpec::of),
            w: policy.parameters().to_vec(),
        }
    }

    /// The spec of a linear policy.
    pub fn linear(policy: &LinearPolicy<LinearFeatures>) -> Self {
        let f = policy.features();
        Self::Linear {
            state_dim: crate::PolicyFeatures::state_dim(f),
            n: crate::PolicyFeatures::action_dim(f),
            bias: f.phi_len() > crate::PolicyFeatures::state_dim(f),
            w: policy.parameters().to_vec(),
        }
    }

    /// The spec of a locally weighted linear policy.
    pub fn locally_weighted(
        policy: &LinearPolicy<LocallyWeightedFeatures<LinearFeatures>>,
    ) -> Self {
        let f = policy.features();
        let base = f.base();
        Self::LocallyWeighted {
            state_dim: crate::PolicyFeatures::state_dim(base),
            n: crate::PolicyFeatures::action_dim(base),
            bias: base.phi_len() > crate::PolicyFeatures::state_dim(base),
            fields: FieldsSpec::of(f.fields()),
            w: policy.parameters().to_vec(),
        }
    }
}

/// Per-demonstration costs of the training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoCosts {
    /// Demonstration name.
    pub name: String,
    /// Samples used.
    pub samples: usize,
    /// `J` (eq 11).
    pub j: f64,
    /// `J1` (eq 13).
    pub j1: f64,
    /// `J2` (eq 14).
    pub j2: f64,
    /// The strength of each learnt constraint row: the data's violation as a share of
    /// arbitrary motion's (`RowStrength::ratio` of `capl-constraint`; small is well held).
    /// Optional: files without it load.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub row_strengths: Vec<f64>,
    /// The number of constraint rows the data support (the eigenvalue gap). Optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supported_constraints: Option<usize>,
}

/// What the training run measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// Costs per demonstration.
    pub demonstrations: Vec<DemoCosts>,
    /// Free-text notes (warnings, the eigenvalue diagnosis).
    pub notes: Vec<String>,
    /// A joint configuration to start executions from (the first training sample), when
    /// known. Optional: files without it load.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_pose: Option<Vec<f64>>,
}

/// A learnt constraint and policy with the robot and the training summary: the content of a
/// model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedPolicy {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`] when written by this build.
    pub version: u32,
    /// The robot.
    pub robot: RobotInfo,
    /// The constraint.
    pub constraint: ConstraintSpec,
    /// The policy.
    pub policy: PolicySpec,
    /// The training summary.
    pub training: TrainingSummary,
}

/// A policy loaded from a model file.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per loaded model
pub enum LoadedPolicy {
    /// See [`PolicySpec::Linear`].
    Linear(LinearPolicy<LinearFeatures>),
    /// See [`PolicySpec::LocallyWeighted`].
    LocallyWeighted(LinearPolicy<LocallyWeightedFeatures<LinearFeatures>>),
    /// See [`PolicySpec::PlanarTask`].
    PlanarTask(PlanarTaskPolicy),
}

impl LoadedPolicy {
    /// This policy as a joint-space [`Policy`] `π(q)` under `constraint`: a linear or locally
    /// weighted policy as it is (it does not depend on the constraint), a planar-task policy
    /// bound to it ([`PlanarTaskPolicy::under`]). What the costs and metrics evaluate.
    ///
    /// # Errors
    /// As [`PlanarTaskPolicy::under`].
    pub fn under<'a, R: ConstraintRegressor>(
        &'a self,
        constraint: &'a ConstraintModel<R>,
    ) -> Result<LoadedUnder<'a, R>> {
        Ok(match self {
            Self::Linear(p) => LoadedUnder::Linear(p),
            Self::LocallyWeighted(p) => LoadedUnder::LocallyWeighted(p),
            Self::PlanarTask(p) => LoadedUnder::PlanarTask(p.under(constraint)?),
        })
    }
}

/// A [`LoadedPolicy`] under one constraint ([`LoadedPolicy::under`]), a [`Policy`].
#[derive(Debug, Clone, Copy)]
pub enum LoadedUnder<'a, R> {
    /// See [`LoadedPolicy::Linear`].
    Linear(&'a LinearPolicy<LinearFeatures>),
    /// See [`LoadedPolicy::LocallyWeighted`].
    LocallyWeighted(&'a LinearPolicy<LocallyWeightedFeatures<LinearFeatures>>),
    /// See [`LoadedPolicy::PlanarTask`].
    PlanarTask(Constrained<'a, R>),
}

/// Scratch of a [`LoadedUnder`], one variant per policy kind.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one per evaluation loop, never moved per sample
pub enum LoadedUnderWorkspace<W> {
    /// Of a linear policy.
    Linear(PolicyWorkspace<()>),
    /// Of a locally weighted policy.
    LocallyWeighted(PolicyWorkspace<LocallyWeightedScratch<()>>),
    /// Of a planar-task policy.
    PlanarTask(PlanarTaskWorkspace<W>),
}

impl<R: ConstraintRegressor> Policy for LoadedUnder<'_, R> {
    type Workspace = LoadedUnderWorkspace<R::Workspace>;

    fn state_dim(&self) -> usize {
        match self {
            Self::Linear(p) => p.state_dim(),
            Self::LocallyWeighted(p) => p.state_dim(),
            Self::PlanarTask(p) => p.state_dim(),
        }
    }

    fn action_dim(&self) -> usize {
        match self {
            Self::Linear(p) => p.action_dim(),
            Self::LocallyWeighted(p) => p.action_dim(),
            Self::PlanarTask(p) => p.action_dim(),
        }
    }

    fn workspace(&self) -> Self::Workspace {
        match self {
            Self::Linear(p) => LoadedUnderWorkspace::Linear(p.workspace()),
            Self::LocallyWeighted(p) => LoadedUnderWorkspace::LocallyWeighted(p.workspace()),
            Self::PlanarTask(p) => LoadedUnderWorkspace::PlanarTask(p.workspace()),
        }
    }

    fn evaluate(&self, ws: &mut Self::Workspace, x: &[f64], out: &mut [f64]) -> Result<()> {
        match (self, ws) {
            (Self::Linear(p), LoadedUnderWorkspace::Linear(w)) => p.evaluate(w, x, out),
            (Self::LocallyWeighted(p), LoadedUnderWorkspace::LocallyWeighted(w)) => {
                p.evaluate(w, x, out)
            }
            (Self::PlanarTask(p), LoadedUnderWorkspace::PlanarTask(w)) => p.evaluate(w, x, out),
            (p, ws) => {
                // A workspace of another policy: replace it (allocates once).
                *ws = p.workspace();
                p.evaluate(ws, x, out)
            }
        }
    }
}

fn rows_to_mat(what: &'static str, rows: &[Vec<f64>], cols: usize) -> Result<Mat<f64>> {
    if let Some(r) = rows.iter().find(|r| r.len() != cols) {
        return Err(PolicyError::DimensionMismatch {
            what,
            expected: cols,
            found: r.len(),
        });
    }
    Ok(Mat::from_fn(rows.len(), cols, |i, j| rows[i][j]))
}

/// The spec of a learnt constraint.
pub fn constraint_spec<R: ConstraintRegressor>(
    model: &ConstraintModel<R>,
    regressor: RegressorSpec,
) -> ConstraintSpec {
    let to_rows = |m: &Mat<f64>| {
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
            .collect()
    };
    ConstraintSpec {
        regressor,
        w_a: to_rows(model.w_a()),
        w_b: to_rows(model.w_b()),
        eigenvalues: model.eigenvalues().to_vec(),
        fields: None,
    }
}

/// The spec of a learnt position-dependent constraint (its fields included).
pub fn local_constraint_spec<R: ConstraintRegressor>(
    model: &ConstraintModel<LocallyWeighted<R>>,
    regressor: RegressorSpec,
) -> ConstraintSpec {
    ConstraintSpec {
        fields: Some(FieldsSpec::of(model.regressor().fields())),
        ..constraint_spec(model, regressor)
    }
}

/// Largest model file read (64 MiB: thousands of local models).
pub const MODEL_SIZE_LIMIT: u64 = 64 << 20;

/// Largest magnitude of any number in a model file (parameters, poses, costs): far above what
/// learning produces, far below where products overflow.
pub const MODEL_VALUE_LIMIT: f64 = 1e12;

/// The first number of `v` beyond [`MODEL_VALUE_LIMIT`], with its JSON path.
fn out_of_range(v: &serde_json::Value, at: String) -> Option<(String, f64)> {
    match v {
        serde_json::Value::Number(n) => n
            .as_f64()
            .filter(|x| !x.is_finite() || x.abs() > MODEL_VALUE_LIMIT)
            .map(|x| (at, x)),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, x)| out_of_range(x, format!("{at}[{i}]"))),
        serde_json::Value::Object(o) => o.iter().find_map(|(k, x)| {
            out_of_range(
                x,
                if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                },
            )
        }),
        _ => None,
    }
}

impl LearnedPolicy {
    /// A model of `policy` under `constraint` for `robot`.
    pub fn new(
        robot: RobotInfo,
        constraint: ConstraintSpec,
        policy: PolicySpec,
        training: TrainingSummary,
    ) -> Self {
        Self {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            robot,
            constraint,
            policy,
            training,
        }
    }

    /// Writes the model as pretty JSON, atomically ([`capl_io::write_with`]: a temporary file
    /// in the same directory, synced, then renamed over `path`; a crash leaves the old file
    /// intact).
    ///
    /// # Errors
    /// [`PolicyError::ModelFile`] naming the path.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let err = |message: String| PolicyError::ModelFile {
            path: path.to_owned(),
            message,
        };
        capl_io::write_with(path, |f| {
            serde_json::to_writer_pretty(&mut *f, self)?;
            f.write_all(b"\n")
        })
        .map_err(|e| {
            err(format!(
                "cannot write it: {}: {}",
                e.step,
                capl_io::describe(&e.source)
            ))
        })
    }

    /// Reads a model file, checking its format name and version.
    ///
    /// # Errors
    /// [`PolicyError::ModelFile`] for an unreadable or malformed file (with serde's line and
    /// column), another format, or another version.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let err = |message: String| PolicyError::ModelFile {
            path: path.to_owned(),
            message,
        };
        // Checked before reading: a named pipe would block, a huge file is no model.
        let meta = std::fs::metadata(path).map_err(|e| err(format!("cannot read: {e}")))?;
        if !meta.is_file() {
            return Err(err(
                "not a regular file (a directory, pipe or device)".into()
            ));
        }
        if meta.len() > MODEL_SIZE_LIMIT {
            return Err(err(format!(
                "{} bytes, larger than the {} MiB a model file can be",
                meta.len(),
                MODEL_SIZE_LIMIT >> 20
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
        let probe: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| err(format!("not JSON: {e}")))?;
        let format = probe.get("format").and_then(|v| v.as_str()).unwrap_or("");
        if format != MODEL_FORMAT {
            return Err(err(format!(
                "format is {format:?}, not {MODEL_FORMAT:?}: this is not a capl model file"
            )));
        }
        let version = probe.get("version").and_then(serde_json::Value::as_u64);
        if version != Some(u64::from(MODEL_VERSION)) {
            return Err(err(format!(
                "model-file version {version:?}; this build reads version {MODEL_VERSION}: \
                 re-learn the model or use the capl release that wrote it"
            )));
        }
        if let Some((at, v)) = out_of_range(&probe, String::new()) {
            return Err(err(format!(
                "{at} = {v:e} is beyond ±{MODEL_VALUE_LIMIT:e}: no learnt model holds such a \
                 value; the file is damaged or forged"
            )));
        }
        let model: Self =
            serde_json::from_str(&text).map_err(|e| err(format!("malformed model: {e}")))?;
        let q = model.robot.tool_quaternion_xyzw;
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(err(format!(
                "robot.tool_quaternion_xyzw has norm {norm}, not a unit quaternion (within 1e-6)"
            )));
        }
        if model.robot.joint_names.len() != model.robot.dof {
            return Err(err(format!(
                "robot.joint_names has {} names for robot.dof = {}",
                model.robot.joint_names.len(),
                model.robot.dof
            )));
        }
        Ok(model)
    }

    /// Refuses a chain that is not the one the model was learnt on: robot name, degrees of
    /// freedom and joint names must match; `urdf_sha256` (of the URDF the user loaded) must
    /// match unless `None`.
    ///
    /// # Errors
    /// [`PolicyError::RobotMismatch`] naming the field.
    pub fn check_robot(&self, chain: &SerialChain, urdf_sha256: Option<&str>) -> Result<()> {
        let mismatch = |field: &'static str, model: String, given: String| {
            Err(PolicyError::RobotMismatch {
                field,
                model,
                given,
            })
        };
        if chain.robot_name() != self.robot.name {
            return mismatch(
                "robot name",
                self.robot.name.clone(),
                chain.robot_name().into(),
            );
        }
        if chain.dof() != self.robot.dof {
            return mismatch("dof", self.robot.dof.to_string(), chain.dof().to_string());
        }
        let names: Vec<String> = chain.joint_names().map(str::to_owned).collect();
        if names != self.robot.joint_names {
            return mismatch(
                "joint names",
                self.robot.joint_names.join(","),
                names.join(","),
            );
        }
        if let Some(sha) = urdf_sha256
            && !sha.eq_ignore_ascii_case(&self.robot.urdf_sha256)
        {
            return mismatch("URDF SHA-256", self.robot.urdf_sha256.clone(), sha.into());
        }
        Ok(())
    }

    /// The constraint on `chain` (which gets the model's tool transform).
    ///
    /// # Errors
    /// [`PolicyError::RobotMismatch`] (see [`check_robot`](Self::check_robot), without the
    /// hash), dimension mismatches of the stored parameters.
    pub fn constraint_model(&self, chain: &SerialChain) -> Result<ConstraintModel<AnyRegressor>> {
        self.check_robot(chain, None)?;
        let regressor = match self.constraint.regressor {
            RegressorSpec::Constant { n, task } => AnyRegressor::Constant(if task {
                Constant::with_constant_task(n)
            } else {
                Constant::new(n)
            }),
            RegressorSpec::PlanarSurface { task } => {
                let chain = self.chain_with_tool(chain)?;
                AnyRegressor::PlanarSurface(if task {
                    PlanarSurface::new(chain)
                } else {
                    PlanarSurface::without_task(chain)
                })
            }
        };
        let regressor = match &self.constraint.fields {
            None => regressor,
            Some(f) => AnyRegressor::LocallyWeighted(Box::new(LocallyWeighted::new(
                regressor,
                f.build()?,
            )?)),
        };
        let w_a = rows_to_mat("w_A row length", &self.constraint.w_a, regressor.w_a())?;
        let w_b = rows_to_mat("w_b row length", &self.constraint.w_b, regressor.w_b())?;
        let w_b = if w_b.nrows() == 0 {
            Mat::zeros(w_a.nrows(), regressor.w_b())
        } else {
            w_b
        };
        Ok(ConstraintModel::from_parameters(
            regressor,
            w_a,
            w_b,
            RankTolerance::Relative(1e-10),
        )?)
    }

    fn chain_with_tool(&self, chain: &SerialChain) -> Result<SerialChain> {
        Ok(chain.clone().with_tool(self.robot.tool())?)
    }

    /// The policy on `chain`.
    ///
    /// # Errors
    /// [`PolicyError::RobotMismatch`], invalid stored fields or parameters.
    pub fn policy(&self, chain: &SerialChain) -> Result<LoadedPolicy> {
        self.check_robot(chain, None)?;
        Ok(match &self.policy {
            PolicySpec::Linear {
                state_dim,
                n,
                bias,
                w,
            } => LoadedPolicy::Linear(LinearPolicy::from_parameters(
                LinearFeatures::new(*state_dim, *n, *bias),
                w.clone(),
            )?),
            PolicySpec::LocallyWeighted {
                state_dim,
                n,
                bias,
                fields,
                w,
            } => LoadedPolicy::LocallyWeighted(LinearPolicy::from_parameters(
                LocallyWeightedFeatures::new(
                    LinearFeatures::new(*state_dim, *n, *bias),
                    fields.build()?,
                )?,
                w.clone(),
            )?),
            PolicySpec::PlanarTask {
                frame_reference,
                kappa,
                kappa_circle,
                eta_joints,
                origin,
                fields,
                w,
            } => {
                let kappa = match (kappa.as_str(), kappa_circle) {
                    ("cubic", None) => KappaBasis::Cubic,
                    ("linear", None) => KappaBasis::Linear,
                    ("circle", Some([cx, cy, radius])) => KappaBasis::Circle {
                        centre: [*cx, *cy],
                        radius: *radius,
                    },
                    (other, circle) => {
                        return Err(PolicyError::ModelFile {
                            path: PathBuf::new(),
                            message: format!(
                                "κ basis {other:?} with kappa_circle {circle:?}: this build knows \
                                 \"cubic\" and \"linear\" (no kappa_circle) and \"circle\" \
                                 (with kappa_circle [c_x, c_y, radius])"
                            ),
                        });
                    }
                };
                let mut features = PlanarTaskFeatures::new(
                    self.chain_with_tool(chain)?,
                    PlaneFrame::new(*frame_reference)?,
                    kappa,
                    eta_joints,
                )?
                .with_origin(*origin);
                if let Some(f) = fields {
                    features = features.with_fields(f.build()?)?;
                }
                LoadedPolicy::PlanarTask(PlanarTaskPolicy::from_parameters(features, w.clone())?)
            }
        })
    }
}

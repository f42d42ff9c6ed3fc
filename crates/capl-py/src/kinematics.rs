//! `capl.Chain`: a URDF serial chain, its forward kinematics, Jacobians and tool features for
//! one configuration or a batch.

use std::path::PathBuf;

use capl::kinematics::SerialChain;
use capl::pipeline::robots;
use capl::policy::RobotInfo;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::Arg;
use crate::error::{OrRaise, PyRes, input};

/// A serial kinematic chain from a URDF, between a base and a tip link.
#[pyclass(module = "capl", name = "Chain", frozen, skip_from_py_object)]
#[derive(Clone)]
pub(crate) struct Chain {
    pub(crate) chain: SerialChain,
    pub(crate) robot: RobotInfo,
    /// The URDF text, for the robot description datasets carry.
    pub(crate) urdf: String,
}

/// Configurations as rows: `(n,)` is one, `(T, n)` a batch.
struct Configurations {
    q: Vec<f64>,
    t: usize,
    single: bool,
}

impl Chain {
    fn configurations(&self, q: &Bound<'_, PyAny>) -> PyRes<Configurations> {
        let arg = Arg::new("q", q)?;
        let n = self.chain.dof();
        arg.expect_ndim(&[1, 2], &format!("shape ({n},) or (T, {n})"))?;
        let shape = arg.shape();
        let (t, cols, single) = match *shape {
            [c] => (1, c, true),
            [t, c] => (t, c, false),
            _ => return Err(input(format!("q: expected shape ({n},) or (T, {n})"))),
        };
        if cols != n {
            return Err(input(format!(
                "q: the chain has {n} joints, got an array of shape {shape:?}"
            )));
        }
        arg.check_finite()?;
        Ok(Configurations {
            q: arg.c_order().into_owned(),
            t,
            single,
        })
    }

    /// Runs `f(q_k, data, out_k)` for every configuration with the GIL released, into
    /// `per` entries per configuration.
    fn batch(
        &self,
        py: Python<'_>,
        c: &Configurations,
        per: usize,
        f: impl Fn(&SerialChain, &[f64], &mut capl::kinematics::ChainData, &mut [f64]) -> PyRes<()>
        + Send
        + Sync,
    ) -> PyRes<Vec<f64>> {
        let n = self.chain.dof();
        py.detach(|| {
            let mut data = self.chain.data();
            let mut out = vec![0.0; per * c.t];
            for (k, o) in out.chunks_exact_mut(per).enumerate() {
                f(&self.chain, &c.q[k * n..(k + 1) * n], &mut data, o)?;
            }
            Ok(out)
        })
    }
}

#[pymethods]
impl Chain {
    /// The chain of the URDF file `path` from link `base` to link `tip`.
    #[staticmethod]
    fn from_urdf(py: Python<'_>, path: PathBuf, base: &str, tip: &str) -> PyRes<Self> {
        py.detach(|| {
            let chain = SerialChain::from_urdf_file(&path, base, tip).or_raise()?;
            let robot = RobotInfo::from_chain(&chain, &path).or_raise()?;
            let urdf = capl::kinematics::read_urdf_file(&path).or_raise()?;
            Ok(Self { chain, robot, urdf })
        })
    }

    /// A robot shipped with capl, up to its wiping tool tip: `"iiwa7"` (KUKA LBR iiwa 7 R800)
    /// or `"lwr4"` (KUKA LWR 4+ with the force/torque sensor).
    #[staticmethod]
    fn shipped(name: &str) -> PyRes<Self> {
        let r = match name {
            "iiwa7" => robots::iiwa7(),
            "lwr4" => robots::lwr4(),
            other => {
                return Err(input(format!(
                    "name: no shipped robot '{other}' (one of 'iiwa7', 'lwr4')"
                )));
            }
        }
        .or_raise()?;
        Ok(Self {
            chain: r.chain,
            robot: r.info,
            urdf: r.urdf,
        })
    }

    /// Number of joints `n`.
    #[getter]
    fn dof(&self) -> usize {
        self.chain.dof()
    }

    /// Joint names in chain order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.chain.joint_names().map(str::to_owned).collect()
    }

    /// The robot's name in the URDF.
    #[getter]
    fn robot_name(&self) -> &str {
        self.chain.robot_name()
    }

    /// Base link.
    #[getter]
    fn base_link(&self) -> &str {
        self.chain.base_link()
    }

    /// Tip link.
    #[getter]
    fn tip_link(&self) -> &str {
        self.chain.tip_link()
    }

    /// SHA-256 (hex) of the URDF file, as model files record it.
    #[getter]
    fn urdf_sha256(&self) -> &str {
        &self.robot.urdf_sha256
    }

    /// `(lower, upper, velocity)` joint limits, each of shape `(n,)`.
    #[allow(clippy::type_complexity)]
    fn limits<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
    ) {
        let l: Vec<_> = self.chain.limits().collect();
        (
            Array1::from_iter(l.iter().map(|j| j.lower)).into_pyarray(py),
            Array1::from_iter(l.iter().map(|j| j.upper)).into_pyarray(py),
            Array1::from_iter(l.iter().map(|j| j.velocity)).into_pyarray(py),
        )
    }

    /// Tool pose(s) as homogeneous transforms in the base frame: `(4, 4)` for `q` of shape
    /// `(n,)`, `(T, 4, 4)` for `(T, n)`.
    fn fk<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyRes<Bound<'py, PyAny>> {
        let c = self.configurations(q)?;
        let out = self.batch(py, &c, 16, |chain, q, data, o| {
            chain.forward_kinematics(q, data).or_raise()?;
            let m = data.tool_pose().to_homogeneous();
            for r in 0..4 {
                for col in 0..4 {
                    o[4 * r + col] = m[(r, col)];
                }
            }
            Ok(())
        })?;
        stacked(py, out, c.t, &[4, 4], c.single)
    }

    /// Geometric Jacobian(s) `[v; ω]` of the tool point in the base frame: `(6, n)` or
    /// `(T, 6, n)`.
    fn jacobian<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyRes<Bound<'py, PyAny>> {
        let c = self.configurations(q)?;
        let n = self.chain.dof();
        let out = self.batch(py, &c, 6 * n, |chain, q, data, o| {
            chain.jacobian(q, data).or_raise()?;
            let j = data.jacobian();
            for r in 0..6 {
                for col in 0..n {
                    o[n * r + col] = j[(r, col)];
                }
            }
            Ok(())
        })?;
        stacked(py, out, c.t, &[6, n], c.single)
    }

    /// The planar task's regressors (eqs 29-30): the tool Jacobian `J_T` (`(9, n)`: the
    /// derivatives of `p_T`, `x_T`, `y_T`) and `Φ_b = [p_T; x_T; y_T; 1]` (`(10,)`); batched
    /// `(T, 9, n)` and `(T, 10)`.
    fn tool_features<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyRes<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let c = self.configurations(q)?;
        let n = self.chain.dof();
        let out = self.batch(py, &c, 9 * n + 10, |chain, q, data, o| {
            chain.tool_features(q, data).or_raise()?;
            let j = data.tool_jacobian();
            for r in 0..9 {
                for col in 0..n {
                    o[n * r + col] = j[(r, col)];
                }
            }
            o[9 * n..].copy_from_slice(data.phi_b().as_slice());
            Ok(())
        })?;
        let per = 9 * n + 10;
        let (mut jt, mut phi_b) = (
            Vec::with_capacity(9 * n * c.t),
            Vec::with_capacity(10 * c.t),
        );
        for o in out.chunks_exact(per) {
            jt.extend_from_slice(&o[..9 * n]);
            phi_b.extend_from_slice(&o[9 * n..]);
        }
        Ok((
            stacked(py, jt, c.t, &[9, n], c.single)?,
            stacked(py, phi_b, c.t, &[10], c.single)?,
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Chain(robot='{}', base='{}', tip='{}', dof={})",
            self.chain.robot_name(),
            self.chain.base_link(),
            self.chain.tip_link(),
            self.chain.dof()
        )
    }
}

/// `t` blocks of shape `inner` as one array: `inner` alone when `single`, else `(t, *inner)`.
pub(crate) fn stacked<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    t: usize,
    inner: &[usize],
    single: bool,
) -> PyRes<Bound<'py, PyAny>> {
    let bad = |e: numpy::ndarray::ShapeError| input(format!("internal shape error: {e}"));
    Ok(match (inner, single) {
        ([a], true) => Array1::from_shape_vec(*a, data)
            .map_err(bad)?
            .into_pyarray(py)
            .into_any(),
        ([a], false) => Array2::from_shape_vec((t, *a), data)
            .map_err(bad)?
            .into_pyarray(py)
            .into_any(),
        ([a, b], true) => Array2::from_shape_vec((*a, *b), data)
            .map_err(bad)?
            .into_pyarray(py)
            .into_any(),
        ([a, b], false) => Array3::from_shape_vec((t, *a, *b), data)
            .map_err(bad)?
            .into_pyarray(py)
            .into_any(),
        _ => return Err(input("internal: unsupported output rank")),
    })
}

/// A C-ordered `(rows, cols)` array from its entries.
pub(crate) fn matrix<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    rows: usize,
    cols: usize,
) -> PyRes<Bound<'py, PyArray2<f64>>> {
    Array2::from_shape_vec((rows, cols), data)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| input(format!("internal shape error: {e}")))
}

//! Demonstrations as the learners' input: borrowed `n x T` views of each demonstration's joint
//! positions and actions, validated once, and the tool-path quantities computed over them.

use capl_constraint::Samples;
use capl_dataset::{Dataset, Demonstration};
use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::Vector3;
use capl_linalg::faer::{Mat, MatRef};

use crate::error::{PipelineError, Result};

/// A demonstration's samples as the learners' `n x T` views of its joint positions `q` and
/// actions `u` (no copy: a [`Demonstration`] stores them sample by sample, which is the
/// column-major layout of `n x T`), checked once when made.
#[derive(Debug, Clone)]
pub struct DemoMats<'a> {
    /// Name of the demonstration (or of a segment of it).
    pub name: String,
    samples: Samples<'a>,
}

impl<'a> DemoMats<'a> {
    /// Views the samples of `demo`.
    ///
    /// # Errors
    /// [`PipelineError::Constraint`] for a non-finite entry (never for a demonstration read
    /// or built through capl-dataset, which refuses them).
    pub fn of(demo: &'a Demonstration) -> Result<Self> {
        let (n, t) = (demo.dof(), demo.len());
        let q = MatRef::from_column_major_slice(demo.q(), n, t);
        let u = MatRef::from_column_major_slice(demo.u(), n, t);
        Ok(Self {
            name: demo.name().to_owned(),
            samples: Samples::new(q, u)?,
        })
    }

    /// Samples already viewed and checked elsewhere (e.g. matrices of your own), named `name`.
    pub fn new(name: impl Into<String>, samples: Samples<'a>) -> Self {
        Self {
            name: name.into(),
            samples,
        }
    }

    /// The samples (states `x = q`, actions `u`).
    pub fn samples(&self) -> Samples<'a> {
        self.samples
    }

    /// Joint positions, `n x T`.
    pub fn q(&self) -> MatRef<'a, f64> {
        self.samples.x()
    }

    /// Actions (joint velocities), `n x T`.
    pub fn u(&self) -> MatRef<'a, f64> {
        self.samples.u()
    }

    /// Number of samples `T`.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// `true` without samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Samples `[start, end)` (clamped), a view of the same data.
    pub fn slice(&self, start: usize, end: usize) -> Self {
        let end = end.min(self.len());
        let start = start.min(end);
        Self {
            name: self.name.clone(),
            samples: self.samples.slice(start, end),
        }
    }
}

/// [`DemoMats`] of every demonstration of `dataset`, refusing a dataset whose joints are not
/// the chain's.
///
/// # Errors
/// [`PipelineError::JointMismatch`] naming the demonstration.
pub fn demo_mats<'a>(dataset: &'a Dataset, chain: &SerialChain) -> Result<Vec<DemoMats<'a>>> {
    let names: Vec<&str> = chain.joint_names().collect();
    dataset
        .demonstrations
        .iter()
        .map(|d| {
            let dn: Vec<&str> = d.joint_names().iter().map(String::as_str).collect();
            if dn != names {
                return Err(PipelineError::JointMismatch {
                    demonstration: d.name().to_owned(),
                    expected: names.join(","),
                    found: dn.join(","),
                });
            }
            DemoMats::of(d)
        })
        .collect()
}

/// Every training state side by side, `n x ΣT`.
pub(super) fn concat_states(demos: &[DemoMats<'_>]) -> Mat<f64> {
    let n = demos.first().map_or(0, |d| d.q().nrows());
    let t: usize = demos.iter().map(|d| d.q().ncols()).sum();
    let mut all = Mat::zeros(n, t);
    let mut c = 0;
    for d in demos {
        for k in 0..d.q().ncols() {
            for i in 0..n {
                all[(i, c)] = d.q()[(i, k)];
            }
            c += 1;
        }
    }
    all
}

/// Mean tool axis `z_T` over all samples (not normalised; the plane frame normalises it).
///
/// # Errors
/// Kinematic errors; [`PipelineError::Step`] when the axes cancel out (a tool turned through
/// every direction: give the axis).
pub fn mean_tool_axis(chain: &SerialChain, demos: &[DemoMats<'_>]) -> Result<[f64; 3]> {
    let mut d = chain.data();
    let mut sum = Vector3::zeros();
    let mut q = vec![0.0; chain.dof()];
    for demo in demos {
        for k in 0..demo.q().ncols() {
            for (i, v) in q.iter_mut().enumerate() {
                *v = demo.q()[(i, k)];
            }
            chain.forward_kinematics(&q, &mut d)?;
            sum += d.z_t();
        }
    }
    let count: usize = demos.iter().map(|d| d.q().ncols()).sum();
    tool_axis_of_sum(sum.into(), count)
}

/// [`mean_tool_axis`] from `Σ z_T` over `count` samples: the sum, refused when it is shorter
/// than half the count (the axis turns through more than a hemisphere).
pub(super) fn tool_axis_of_sum(sum: [f64; 3], count: usize) -> Result<[f64; 3]> {
    let norm = Vector3::from(sum).norm();
    let enough = norm > 0.5 * count as f64;
    if !enough {
        return Err(PipelineError::Step {
            step: "choosing the plane frame from the demonstrated tool axis".into(),
            source: Box::new(PipelineError::Invalid(format!(
                "the tool axis turns through more than a hemisphere over the demonstrations \
                 (mean length {:.2} of 1): give the tool's pressing axis (--tool-axis)",
                norm / count.max(1) as f64
            ))),
        });
    }
    Ok(sum)
}

/// Mean tool position over all samples.
///
/// # Errors
/// Kinematic errors.
pub fn mean_tool_position(chain: &SerialChain, demos: &[DemoMats<'_>]) -> Result<[f64; 3]> {
    let mut d = chain.data();
    let (mut sum, mut count) = (Vector3::zeros(), 0usize);
    let mut q = vec![0.0; chain.dof()];
    for demo in demos {
        for k in 0..demo.q().ncols() {
            for (i, v) in q.iter_mut().enumerate() {
                *v = demo.q()[(i, k)];
            }
            chain.forward_kinematics(&q, &mut d)?;
            sum += d.tool_position();
            count += 1;
        }
    }
    Ok((sum / count.max(1) as f64).into())
}

/// The tool positions of the joint states `q` (`n` per sample, sample-major, as
/// [`Demonstration::q`]).
///
/// # Errors
/// Kinematic errors (a wrong length, NaN).
pub fn tool_path(chain: &SerialChain, q: &[f64]) -> Result<Vec<[f64; 3]>> {
    let n = chain.dof().max(1);
    let mut d = chain.data();
    q.chunks_exact(n)
        .map(|qk| {
            chain.forward_kinematics(qk, &mut d)?;
            Ok((*d.tool_position()).into())
        })
        .collect()
}

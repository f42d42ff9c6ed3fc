//! §7.1 outcome checks: does the learnt wiping policy redraw each table's demonstrated circle
//! in closed loop (Fig 10), and how well does it predict tables it was not trained on.

use capl::constraint::{ConstraintModel, PlanarSurface};
use capl::control::PrimaryTask;
use capl::dataset::Dataset;
use capl::kinematics::SerialChain;
use capl::kinematics::nalgebra::Vector3;
use capl::pipeline::{self, ClosedLoop, DemoMats, KappaChoice, LoopFit, PlanarPolicyConfig};
use capl::policy::{LoadedPolicy, PlanarTaskPolicy};
use capl::sim::{HumanDemos71, Plane};
use capl_plot::{Chart, Series};
use rayon::prelude::*;

use crate::paper::{Res, err};

/// A run counts from this long after the first contact.
pub(crate) const SETTLE_S: f64 = pipeline::LOOP_SETTLE_S;
/// Largest relative error of a run's loop radius against the demonstrated one.
pub(crate) const RADIUS_TOLERANCE: f64 = 0.2;
/// Largest distance (m) of a run's loop centre from the demonstrated one, in the table plane.
pub(crate) const CENTRE_TOLERANCE: f64 = 0.015;

/// The §7.1 policy: one global planar-task model with `κ` of eq 39 for the circle the
/// demonstrated path traces ([`KappaChoice::Circle`]: an attracting limit cycle by
/// construction; the cubic monomials leave how the circle attracts to data off the circle,
/// and local linear models over the joint state cannot form a limit cycle) and no `η` rows:
/// affine `γ` in two joints explains almost none of a demonstrator's redundant motion, and
/// Lemma 3's joint-space weighting then lets that unexplained part bias `κ`.
pub(crate) fn policy_config(seed: u64) -> PlanarPolicyConfig {
    PlanarPolicyConfig {
        eta: Vec::new(),
        kappa: KappaChoice::Circle,
        fields: 0,
        seed,
        ..PlanarPolicyConfig::default()
    }
}

/// Constraints (one per table, eq 29, `b = 0`, s = 3) and the common policy.
pub(crate) fn learn<'a>(
    chain: &SerialChain,
    ds: &'a Dataset,
    cfg: &PlanarPolicyConfig,
) -> Res<(
    Vec<DemoMats<'a>>,
    Vec<ConstraintModel<PlanarSurface>>,
    PlanarTaskPolicy,
)> {
    let mats = pipeline::demo_mats(ds, chain).map_err(err("§7.1"))?;
    let constraints = pipeline::learn_constraints(chain, &mats, 3, false).map_err(err("§7.1"))?;
    let policy = pipeline::learn_planar_policy(chain, &mats, &constraints, cfg)
        .map_err(err("§7.1 policy"))?;
    Ok((mats, constraints, policy))
}

/// One closed-loop run on a training table against its demonstration.
#[derive(Debug, Clone)]
pub(crate) struct TableRun {
    /// Demonstration name.
    pub(crate) name: String,
    /// The demonstrated loop (whole demonstration).
    pub(crate) demo: LoopFit,
    /// The run's loop from [`SETTLE_S`] on (`None`: no contact or no loop).
    pub(crate) run: Option<LoopFit>,
    /// `run.radius / demo.radius - 1` (infinite without a loop).
    pub(crate) radius_error: f64,
    /// Centre distance in the table plane (m; infinite without a loop).
    pub(crate) centre_error: f64,
    /// Demonstrated and run paths in table-plane coordinates about the demonstrated centre.
    pub(crate) demo_path: Vec<(f64, f64)>,
    /// See `demo_path`.
    pub(crate) run_path: Vec<(f64, f64)>,
}

impl TableRun {
    /// Whether the run meets both tolerances.
    pub(crate) fn pass(&self) -> bool {
        self.radius_error.abs() <= RADIUS_TOLERANCE && self.centre_error <= CENTRE_TOLERANCE
    }

    /// The run as `results.json` has it.
    pub(crate) fn result(&self) -> crate::paper::results::TableResult {
        let finite = |v: f64| v.is_finite().then_some(v);
        crate::paper::results::TableResult {
            demo: self.name.clone(),
            demonstrated_radius_m: self.demo.radius,
            demonstrated_roundness: self.demo.roundness,
            loop_radius_m: self.run.map(|r| r.radius),
            loop_roundness: self.run.map(|r| r.roundness),
            radius_error: finite(self.radius_error),
            centre_error_m: finite(self.centre_error),
            pass: self.pass(),
        }
    }
}

/// Runs `policy` with the geometric task (eq 27) on every table of `ds` from its
/// demonstration's first pose, `seconds` s each, in parallel.
pub(crate) fn run_tables(
    chain: &SerialChain,
    ds: &Dataset,
    policy: &LoadedPolicy,
    press_depth: f64,
    seconds: f64,
    seed: u64,
) -> Res<Vec<TableRun>> {
    ds.demonstrations
        .par_iter()
        .enumerate()
        .map(|(k, demo)| {
            let truth = &demo
                .annotations()
                .first()
                .ok_or_else(|| format!("{}: no ground-truth annotation", demo.name()))?
                .truth;
            let v3 = |key: &str| -> Res<Vector3<f64>> {
                let v = truth
                    .get(key)
                    .filter(|v| v.len() == 3)
                    .ok_or_else(|| format!("{}: no {key} in the annotation", demo.name()))?;
                Ok(Vector3::new(v[0], v[1], v[2]))
            };
            let (n_out, c) = (v3("plane_normal")?, v3("plane_point")?);
            let point = c - n_out * press_depth;
            let plane = Plane::new(c.into(), n_out.into()).map_err(err("table plane"))?;
            let n = chain.dof();
            let mut cl = ClosedLoop::new(
                Box::new(plane),
                &demo.q()[..n],
                seconds,
                PrimaryTask::Geometric {
                    normal: n_out.into(),
                    point: point.into(),
                    k_p: 5.0,
                },
            );
            cl.seed = seed + k as u64;
            cl.settle = 0.0;
            let log = pipeline::execute(chain, policy.clone(), cl).map_err(err("table run"))?;
            let demo_pts = pipeline::tool_path(chain, demo.q()).map_err(err("demo path"))?;
            let demo_fit = pipeline::fit_loop(&demo_pts, Some(n_out.into()))
                .ok_or_else(|| format!("{}: no loop in the demonstration", demo.name()))?;
            let run_pts = log.path_after(SETTLE_S);
            let run_fit = pipeline::fit_loop(&run_pts, Some(n_out.into()));
            let (radius_error, centre_error) =
                run_fit.map_or((f64::INFINITY, f64::INFINITY), |r| {
                    let d = Vector3::from(r.centre) - Vector3::from(demo_fit.centre);
                    (
                        r.radius / demo_fit.radius - 1.0,
                        (d - n_out * n_out.dot(&d)).norm(),
                    )
                });
            let seed_axis = if n_out.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let e1 = (seed_axis - n_out * n_out.dot(&seed_axis)).normalize();
            let e2 = n_out.cross(&e1);
            let o = Vector3::from(demo_fit.centre);
            let flat = |p: &[f64; 3]| {
                let d = Vector3::from(*p) - o;
                (e1.dot(&d), e2.dot(&d))
            };
            Ok(TableRun {
                name: demo.name().to_owned(),
                demo: demo_fit,
                run: run_fit,
                radius_error,
                centre_error,
                demo_path: demo_pts.iter().step_by(10).map(flat).collect(),
                run_path: log.tool.iter().map(flat).collect(),
            })
        })
        .collect()
}

/// Fig 10 as small multiples: one chart per table in its plane's coordinates.
pub(crate) fn charts(runs: &[TableRun]) -> Vec<Chart> {
    runs.iter()
        .map(|r| {
            Chart::new(
                format!(
                    "{}: radius {:.1} cm run, {:.1} cm demonstrated",
                    r.name,
                    100.0 * r.run.map_or(f64::NAN, |f| f.radius),
                    100.0 * r.demo.radius
                ),
                "in-plane x (m)",
                "in-plane y (m)",
            )
            .equal()
            .with(Series::dots("demonstration", r.demo_path.clone()))
            .with(Series::line("policy", r.run_path.clone()))
        })
        .collect()
}

/// Pass count, largest |radius error| and largest centre error.
pub(crate) fn summary(runs: &[TableRun]) -> (usize, f64, f64) {
    (
        runs.iter().filter(|r| r.pass()).count(),
        runs.iter().fold(0.0, |a, r| a.max(r.radius_error.abs())),
        runs.iter().fold(0.0, |a, r| a.max(r.centre_error)),
    )
}

/// Leave-tables-out generalisation: `folds` rotations, each learning the policy on the other
/// tables and scoring NCPE on the held-out ones under their own learnt constraints.
pub(crate) fn leave_tables_out(
    chain: &SerialChain,
    mats: &[DemoMats<'_>],
    constraints: &[ConstraintModel<PlanarSurface>],
    cfg: &PlanarPolicyConfig,
    folds: usize,
) -> Res<Vec<(String, f64)>> {
    let t = mats.len();
    let folds = folds.clamp(2, t.max(2));
    let mut out = Vec::with_capacity(t);
    for f in 0..folds {
        let held: Vec<usize> = (0..t).filter(|i| i % folds == f).collect();
        let train: Vec<usize> = (0..t).filter(|i| i % folds != f).collect();
        let tm: Vec<DemoMats<'_>> = train.iter().map(|&i| mats[i].clone()).collect();
        let tc: Vec<ConstraintModel<PlanarSurface>> =
            train.iter().map(|&i| constraints[i].clone()).collect();
        let policy = LoadedPolicy::PlanarTask(
            pipeline::learn_planar_policy(chain, &tm, &tc, cfg)
                .map_err(err("leave-tables-out policy"))?,
        );
        for &i in &held {
            let s = pipeline::ncpe_under(&mats[i], &constraints[i], &policy)
                .map_err(err("leave-tables-out NCPE"))?;
            out.push((mats[i].name.clone(), s));
        }
    }
    out.sort_by_key(|(name, _)| {
        mats.iter()
            .position(|m| &m.name == name)
            .unwrap_or(usize::MAX)
    });
    Ok(out)
}

/// A stress case: `generator` learnt with `cfg` and run on its own tables.
pub(crate) fn stress_case(
    chain: &SerialChain,
    generator: &HumanDemos71,
    cfg: &PlanarPolicyConfig,
    seconds: f64,
    seed: u64,
) -> Res<Vec<TableRun>> {
    let ds = generator.generate(chain).map_err(err("§7.1 stress data"))?;
    let (_, _, policy) = learn(chain, &ds, cfg)?;
    run_tables(
        chain,
        &ds,
        &LoadedPolicy::PlanarTask(policy),
        generator.press_depth,
        seconds,
        seed,
    )
}

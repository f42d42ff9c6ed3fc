//! The planar-surface task (§4) from recordings too long to hold, in passes that keep sums:
//!
//! 1. each recording's constraint statistics (eq 29 regressors), action moments, first pose,
//!    `Σ p_T` and `Σ z_T` (the plane frame's axis and origin), states for local models;
//! 2. with the circle of eq 39, the moments of each recording's plane coordinates: the common
//!    circle and each recording's own ([`CircleMoments`]);
//! 3. Lemma 3's normal equations of the `κ`-only fit about each recording's own circle, the
//!    checks that the path goes round the circles ([`CircleCoverage`]) and how it wanders off
//!    them ([`CircleWander`]; a recording whose wander has not decorrelated within
//!    [`StreamOptions::wander_lags`] lags gets further passes, each of as many lags again);
//! 4. with `η` joints, the `γ` fit with `κ` held;
//! 5. the costs.
//!
//! The result is [`learn`](super::learn())'s on the imported recordings, to rounding.

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use capl_constraint::{ConstraintModel, PlanarSurface, ReceptiveFields};
use capl_kinematics::SerialChain;
use capl_policy::{
    CircleCoverage, CircleMoments, CircleWander, DemoCosts, DemoWander, FitOptions, KappaBasis,
    NormalEquations, PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame, PolicyError, RobotInfo,
    TrainingSummary,
};

use super::learn::{
    CUBIC_KAPPA_WARNING, KappaChoice, LearnConfig, Learned, finish, kmeans_on, step,
    surface_regressor, training_note, warn_variety,
};
use super::samples::tool_axis_of_sum;
use super::stream::{
    ConstraintSums, Progress, Recording, Reservoir, StreamLearned, StreamOptions, constraint_pass,
    constraints_of, cost_pass, equations_pass, merge_all, read, samples_of,
};
use crate::error::{PipelineError, Result};

/// Counts passes for the progress reports.
struct Passes<'a> {
    done: usize,
    planned: usize,
    total: usize,
    progress: &'a (dyn Fn(Progress) + Sync),
}

impl Passes<'_> {
    fn start(&mut self, what: &'static str) {
        self.done += 1;
        self.planned = self.planned.max(self.done);
        (self.progress)(Progress::Pass {
            pass: self.done,
            passes: self.planned,
            what,
            samples: (self.done > 1).then_some(self.total),
        });
    }
}

/// Where the passes after the first get each recording's sums: read here from the recordings
/// ([`Here`]), or held in statistics files with only one job's recordings read (the
/// `stats_file` module). The passes' order and what each needs follow from the sums before
/// them, so a job of a later pass recomputes them from the files as this process does.
pub(super) trait PassSums {
    /// Pass `key`'s sums of the recordings `which` (indices, in order), `pass(i)` reading
    /// recording `i`; `None` when not all are at hand (a job that read its own recordings, or
    /// a merge without that pass's files): the learn stops there.
    fn pass<T: Serialize + DeserializeOwned>(
        &mut self,
        key: &str,
        what: &'static str,
        which: &[usize],
        pass: &dyn Fn(usize) -> Result<T>,
    ) -> Result<Option<Vec<T>>>;

    /// `more` passes beyond those planned (for the progress reports).
    fn plan(&mut self, more: usize);
}

/// Every pass read here, in turn.
struct Here<'a> {
    passes: Passes<'a>,
}

impl PassSums for Here<'_> {
    fn pass<T: Serialize + DeserializeOwned>(
        &mut self,
        _key: &str,
        what: &'static str,
        which: &[usize],
        pass: &dyn Fn(usize) -> Result<T>,
    ) -> Result<Option<Vec<T>>> {
        self.passes.start(what);
        which
            .iter()
            .map(|&i| pass(i))
            .collect::<Result<_>>()
            .map(Some)
    }

    fn plan(&mut self, more: usize) {
        self.passes.planned += more;
    }
}

/// Pass 3's sums of one recording, while it is read.
#[derive(Clone)]
struct KappaSums {
    equations: Option<Vec<NormalEquations>>,
    common: Option<CircleCoverage>,
    own: Option<CircleCoverage>,
    wander: Option<CircleWander>,
}

impl KappaSums {
    fn merge(&mut self, other: Self) -> Result<()> {
        match (self.equations.as_mut(), other.equations) {
            (Some(a), Some(b)) => {
                for (x, y) in a.iter_mut().zip(&b) {
                    x.merge(y)?;
                }
            }
            (None, b) => self.equations = b,
            _ => {}
        }
        if let (Some(a), Some(b)) = (self.common.as_mut(), other.common.as_ref()) {
            a.merge(b);
        }
        if let (Some(a), Some(b)) = (self.own.as_mut(), other.own.as_ref()) {
            a.merge(b);
        }
        if let (Some(a), Some(b)) = (self.wander.as_mut(), other.wander) {
            a.merge(b);
        }
        Ok(())
    }
}

/// Pass 3's result for one recording: [`KappaSums`] with the wander finished.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct KappaPart {
    equations: Option<Vec<NormalEquations>>,
    common: Option<CircleCoverage>,
    own: Option<CircleCoverage>,
    wander: Option<DemoWander>,
}

fn policy_error(e: impl Into<PipelineError>) -> PipelineError {
    PipelineError::Step {
        step: "learning the planar-task policy".to_owned(),
        source: Box::new(e.into()),
    }
}

/// Passes planned at the start: statistics, κ equations and costs, with the moments for a
/// circle and the γ equations for η joints.
fn planned_passes(cfg: &LearnConfig) -> usize {
    let circle_wanted = matches!(cfg.kappa_choice(), KappaChoice::Circle | KappaChoice::Auto);
    3 + usize::from(circle_wanted) + usize::from(!cfg.eta.is_empty())
}

/// [`TaskKind::PlanarSurface`](super::TaskKind::PlanarSurface) for
/// [`learn_recordings`](super::learn_recordings): one constraint per recording and one
/// planar-task policy common to all (global or locally weighted), in the passes of this
/// module.
pub(super) fn learn_planar(
    robot: &RobotInfo,
    chain: &SerialChain,
    recs: &[Recording],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<StreamLearned> {
    let mut here = Here {
        passes: Passes {
            done: 0,
            planned: planned_passes(cfg),
            total: 0,
            progress,
        },
    };
    // Pass 1: constraint statistics and tool sums.
    here.passes.start("constraint statistics");
    let mut sums: Vec<(String, ConstraintSums)> = Vec::with_capacity(recs.len());
    let mut reports = Vec::with_capacity(recs.len());
    for (i, r) in recs.iter().enumerate() {
        let (s, report) = planar_first_pass(chain, r, i, cfg, opts, progress)?;
        sums.push((r.name.clone(), s));
        reports.push((r.path.clone(), report));
    }
    here.passes.total = sums.iter().map(|(_, s)| s.samples).sum();
    let rec_of = |i: usize| recs.get(i);
    let learned = planar_from_sums(
        robot,
        chain,
        &sums,
        cfg,
        opts.wander_lags,
        &rec_of,
        &mut here,
        progress,
    )?
    .ok_or_else(|| PipelineError::Invalid("a pass over the recordings gave no sums".into()))?;
    Ok(StreamLearned {
        learned,
        reports,
        passes: here.passes.done,
    })
}

/// Pass 1 over recording `i` (`rec`): constraint statistics (eq 29 regressors), action
/// moments, first pose, tool sums, states for local models.
pub(super) fn planar_first_pass(
    chain: &SerialChain,
    rec: &Recording,
    i: usize,
    cfg: &LearnConfig,
    opts: &StreamOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(ConstraintSums, capl_dataset::StreamReport)> {
    let reg = surface_regressor(chain, cfg.with_task);
    let reservoir = if cfg.local_models > 0 {
        opts.reservoir
    } else {
        0
    };
    constraint_pass(
        &reg,
        rec,
        u32::try_from(i).unwrap_or(u32::MAX),
        chain.dof(),
        reservoir,
        false,
        cfg.seed,
        Some(chain),
        progress,
    )
}

/// Passes 2 to 5 from the first pass's sums of each recording (named, in order), their sums
/// from `rounds`; `rec_of(i)` is recording `i` where it is read. `None` when `rounds`
/// lacks a pass.
#[allow(clippy::too_many_arguments)] // the learn call's pieces, passed through once
pub(super) fn planar_from_sums<'p, S: PassSums>(
    robot: &RobotInfo,
    chain: &SerialChain,
    sums: &[(String, ConstraintSums)],
    cfg: &LearnConfig,
    wander_lags: usize,
    rec_of: &dyn Fn(usize) -> Option<&'p Recording>,
    rounds: &mut S,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Option<Learned>> {
    let reg = surface_regressor(chain, cfg.with_task);
    let choice = cfg.kappa_choice();
    let wander_lags = wander_lags.max(1);
    let circle_wanted = matches!(choice, KappaChoice::Circle | KappaChoice::Auto);
    let total: usize = sums.iter().map(|(_, s)| s.samples).sum();
    let all: Vec<usize> = (0..sums.len()).collect();
    let rec = |i: usize| {
        rec_of(i).ok_or_else(|| {
            PipelineError::Invalid(format!("recording {i} has no file to read here"))
        })
    };
    let (constraints, sim) = constraints_of(&reg, chain, sums, cfg)?;

    // The plane frame and origin of the in-memory fit: mean tool axis and position.
    let (mut position, mut axis_sum) = ([0.0; 3], [0.0; 3]);
    for (name, s) in sums {
        let t = s.tool.as_ref().ok_or_else(|| {
            PipelineError::Invalid(format!("'{name}': first-pass sums without the tool's"))
        })?;
        for i in 0..3 {
            position[i] += t.position[i];
            axis_sum[i] += t.axis[i];
        }
    }
    let count = total.max(1) as f64;
    let origin = position.map(|v| v / count);
    let axis = match cfg.tool_axis {
        Some(a) => a,
        None => tool_axis_of_sum(axis_sum, total).map_err(policy_error)?,
    };
    let frame = PlaneFrame::new(axis).map_err(policy_error)?;
    let fields: Option<ReceptiveFields> = if cfg.local_models > 0 {
        let states = Reservoir::states(sums.iter().map(|(_, d)| d.reservoir.clone()).collect());
        Some(kmeans_on(states.as_ref(), cfg.local_models, cfg.seed).map_err(policy_error)?)
    } else {
        None
    };
    let features_of = |kappa: KappaBasis| -> Result<PlanarTaskFeatures> {
        let f = PlanarTaskFeatures::new(chain.clone(), frame, kappa, &cfg.eta)?.with_origin(origin);
        Ok(match &fields {
            Some(fl) => f.with_fields(fl.clone())?,
            None => f,
        })
    };
    let plane = PlanarTaskFeatures::new(chain.clone(), frame, KappaBasis::Linear, &[])
        .map_err(policy_error)?
        .with_origin(origin);
    let plane_path = |b: &capl_dataset::JointBlock<'_>| -> Result<Vec<[f64; 2]>> {
        let mut vs = Vec::with_capacity(b.len());
        plane.plane_path(&mut plane.workspace(), &samples_of(b)?, &mut vs)?;
        Ok(vs)
    };

    // Pass 2: the common circle and each recording's own, from plane-coordinate moments.
    let mut kappa = match choice {
        KappaChoice::Cubic => KappaBasis::Cubic,
        KappaChoice::Linear => KappaBasis::Linear,
        KappaChoice::Circle | KappaChoice::Auto => KappaBasis::Linear,
    };
    let mut own: Vec<std::result::Result<KappaBasis, PolicyError>> = Vec::new();
    if circle_wanted {
        let moments_of = |i: usize| -> Result<CircleMoments> {
            let (m, _) = read(
                rec(i)?,
                Some(sums[i].1.samples),
                CircleMoments::new,
                |acc: &mut CircleMoments, b| {
                    plane_path(b)?.iter().for_each(|v| acc.push(*v));
                    progress(Progress::Samples(b.len()));
                    Ok(())
                },
                |a, b| a.merge(&b),
            )?;
            Ok(m)
        };
        let Some(moments) =
            rounds.pass("moments", "plane-coordinate moments", &all, &moments_of)?
        else {
            return Ok(None);
        };
        let mut common = CircleMoments::new();
        for m in &moments {
            common.merge(m);
            own.push(m.circle());
        }
        kappa = match common.circle() {
            Ok(c) => c,
            Err(PolicyError::InvalidOption { .. }) if choice == KappaChoice::Auto => {
                KappaBasis::Cubic
            }
            Err(e) => return Err(policy_error(e)),
        };
    }

    // Pass 3: the κ-only fit, the circles' coverage and the wander.
    let fit = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let local = fields.is_some();
    let (equations, wanders, full) = loop {
        let full = features_of(kappa).map_err(policy_error)?;
        let kappa_only = full.without_eta();
        let circle = matches!(kappa, KappaBasis::Circle { .. });
        let own_ok: Option<Vec<KappaBasis>> = if circle {
            own.iter().map(|r| r.as_ref().ok().copied()).collect()
        } else {
            None
        };
        let own_features: Option<Vec<PlanarTaskFeatures>> = match &own_ok {
            Some(b) => Some(
                b.iter()
                    .map(|c| kappa_only.clone().with_kappa(*c))
                    .collect::<std::result::Result<_, _>>()
                    .map_err(policy_error)?,
            ),
            None => None,
        };
        let kappa_of = |i: usize| -> Result<KappaPart> {
            let centre = |b: KappaBasis| match b {
                KappaBasis::Circle { centre, .. } => centre,
                _ => [0.0; 2],
            };
            let own_basis = own_ok.as_ref().map(|o| o[i]);
            let empty = KappaSums {
                equations: None,
                common: circle.then(|| CircleCoverage::new(centre(kappa))),
                own: own_basis.map(|b| CircleCoverage::new(centre(b))),
                wander: own_basis.map(|b| CircleWander::new(b, 0, wander_lags)),
            };
            // With a circle but an own fit that failed, only the common circle's coverage
            // is needed (the failure is reported once that circle stands).
            let equations_of = match (&own_features, circle) {
                (Some(f), _) => Some(&f[i]),
                (None, false) => Some(&kappa_only),
                (None, true) => None,
            };
            let c = &constraints[i];
            let (s, _) = read(
                rec(i)?,
                Some(sums[i].1.samples),
                || empty.clone(),
                |acc: &mut KappaSums, b| {
                    let samples = samples_of(b)?;
                    // The plane path comes with the equations' kinematics where there are
                    // equations (the same frame and origin).
                    let mut vs = Vec::with_capacity(if circle { b.len() } else { 0 });
                    if let Some(f) = equations_of {
                        acc.equations = Some(if circle {
                            PlanarTaskPolicy::lemma3_equations_along(
                                f, c, &samples, local, &mut vs,
                            )?
                        } else {
                            PlanarTaskPolicy::lemma3_equations(f, c, &samples, local)?
                        });
                    } else if circle {
                        vs = plane_path(b)?;
                    }
                    if circle {
                        for v in &vs {
                            if let Some(cov) = acc.common.as_mut() {
                                cov.push(*v);
                            }
                            if let Some(cov) = acc.own.as_mut() {
                                cov.push(*v);
                            }
                        }
                        if let Some(w) = acc.wander.as_mut() {
                            *w = CircleWander::block(w, b.first, &vs);
                        }
                    }
                    progress(Progress::Samples(b.len()));
                    Ok(())
                },
                |a, b| {
                    // Equal parameter counts on both sides: the merge cannot fail.
                    let _ = a.merge(b);
                },
            )?;
            Ok(KappaPart {
                equations: s.equations,
                common: s.common,
                own: s.own,
                wander: match &s.wander {
                    Some(w) => Some(w.finish(DemoWander::default()).map_err(policy_error)?),
                    None => None,
                },
            })
        };
        let key = format!("kappa:{}", kappa_key(kappa));
        let Some(per_file) = rounds.pass(&key, "policy normal equations (κ)", &all, &kappa_of)?
        else {
            return Ok(None);
        };
        if circle {
            let mut common = CircleCoverage::new([0.0; 2]);
            for s in &per_file {
                if let Some(c) = &s.common {
                    common.merge(c);
                }
            }
            if let Err(e) = common.check() {
                if choice == KappaChoice::Auto {
                    kappa = KappaBasis::Cubic;
                    rounds.plan(1);
                    continue;
                }
                return Err(policy_error(e));
            }
            for (r, s) in own.iter_mut().zip(&per_file) {
                if r.is_err()
                    && let Err(e) = std::mem::replace(r, Ok(KappaBasis::Linear))
                {
                    return Err(policy_error(e));
                }
                if let Some(cov) = &s.own {
                    cov.check().map_err(policy_error)?;
                }
            }
        }
        let mut equations = None;
        let mut wanders = Vec::with_capacity(per_file.len());
        for s in per_file {
            if let Some(e) = s.equations {
                merge_all(&mut equations, e)?;
            }
            wanders.push(s.wander.unwrap_or_default());
        }
        break (equations.unwrap_or_default(), wanders, full);
    };

    // Further lags of the wander where it has not decorrelated yet.
    let mut wanders = wanders;
    let circle = matches!(kappa, KappaBasis::Circle { .. });
    let mut further = 0;
    while circle && wanders.iter().any(|w| !w.is_complete()) {
        further += 1;
        rounds.plan(1);
        let which: Vec<usize> = (0..wanders.len())
            .filter(|&i| !wanders[i].is_complete())
            .collect();
        let wander_of = |i: usize| -> Result<DemoWander> {
            let Some(Ok(basis)) = own.get(i) else {
                return Err(PipelineError::Invalid(format!(
                    "'{}': a wander without its own circle",
                    sums[i].0
                )));
            };
            // Windows double, so a wander that decorrelates late costs few passes.
            let from = wanders[i].lags();
            let empty = CircleWander::new(*basis, from, from.max(wander_lags));
            let (w, _) = read(
                rec(i)?,
                Some(sums[i].1.samples),
                || empty.clone(),
                |acc: &mut CircleWander, b| {
                    *acc = CircleWander::block(acc, b.first, &plane_path(b)?);
                    progress(Progress::Samples(b.len()));
                    Ok(())
                },
                |a, b| a.merge(b),
            )?;
            w.finish(wanders[i].clone()).map_err(policy_error)
        };
        let key = format!("wander:{further}");
        let Some(more) = rounds.pass(
            &key,
            "wander autocorrelation (further lags)",
            &which,
            &wander_of,
        )?
        else {
            return Ok(None);
        };
        for (i, w) in which.into_iter().zip(more) {
            wanders[i] = w;
        }
    }

    let mut first = step("learning the planar-task policy", || {
        Ok(PlanarTaskPolicy::from_lemma3_equations(
            full.without_eta(),
            &equations,
            fit,
            local,
            None,
        )?)
    })?;
    if circle {
        first.attract(&wanders);
    }

    // Pass 4: γ with κ held.
    let policy = if cfg.eta.is_empty() {
        first
    } else {
        let gamma_of = |i: usize| -> Result<Option<Vec<NormalEquations>>> {
            let c = &constraints[i];
            equations_pass(rec(i)?, sums[i].1.samples, progress, |samples| {
                Ok(PlanarTaskPolicy::lemma3_equations(
                    &full, c, samples, local,
                )?)
            })
        };
        let Some(parts) = rounds.pass("gamma", "policy normal equations (γ)", &all, &gamma_of)?
        else {
            return Ok(None);
        };
        let mut all_eq = None;
        for e in parts.into_iter().flatten() {
            merge_all(&mut all_eq, e)?;
        }
        step("learning the planar-task policy", || {
            Ok(PlanarTaskPolicy::from_lemma3_equations(
                full.clone(),
                &all_eq.unwrap_or_default(),
                fit,
                local,
                Some(first.parameters()),
            )?)
        })?
    };

    // Pass 5: J, J1, J2 of each recording under its own constraint.
    let costs_of = |i: usize| -> Result<DemoCosts> {
        let (name, d) = &sums[i];
        let under = policy.under(&constraints[i])?;
        cost_pass(rec(i)?, name, d.samples, progress, &|b| Ok(under.costs(b)?))
    };
    let Some(table) = rounds.pass("costs", "costs", &all, &costs_of)? else {
        return Ok(None);
    };

    let mut warnings = Vec::new();
    if choice == KappaChoice::Auto && policy.features().kappa_basis() == KappaBasis::Cubic {
        warnings.push(CUBIC_KAPPA_WARNING.to_owned());
    }
    warn_variety(&sim, &mut warnings);
    let mut model = super::planar_model_file(robot, &constraints[0], &policy, table, Vec::new());
    model.training = TrainingSummary {
        demonstrations: model.training.demonstrations,
        notes: std::iter::once(training_note(cfg))
            .chain(warnings.iter().cloned())
            .collect(),
        start_pose: sums.first().and_then(|(_, d)| d.first.clone()),
    };
    let diagnoses = sums
        .iter()
        .zip(&constraints)
        .map(
            |((name, _), c): (&(String, ConstraintSums), &ConstraintModel<PlanarSurface>)| {
                (name.clone(), c.diagnosis().clone())
            },
        )
        .collect();
    Ok(Some(finish(model, diagnoses, sim, warnings, cfg)?))
}

/// The κ basis's part of a pass key: which fit the pass's equations are of.
fn kappa_key(kappa: KappaBasis) -> &'static str {
    match kappa {
        KappaBasis::Circle { .. } => "circle",
        KappaBasis::Cubic => "cubic",
        KappaBasis::Linear => "linear",
    }
}

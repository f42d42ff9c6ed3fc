//! `cargo xtask compare`: capl's closed form against Lin 2015, Howard 2009, Towell 2010 and DPL
//! on the 2-D protocol of the field's comparisons (`capl_baselines::Protocol2d`,
//! `capl_baselines::compare_methods`), swept over SNR and training size.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use capl_baselines::{CompareConfig, Method, MethodScore, compare_methods};
use capl_baselines::{Protocol2d, Trajectory2d, add_noise};
use capl_plot::{Chart, Series, write_chart};
use rayon::prelude::*;
use serde::Serialize;

type Res<T> = Result<T, String>;

fn err<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

/// Options of the comparison.
pub(crate) struct Options {
    /// Output directory.
    pub(crate) out: PathBuf,
    /// Base seed.
    pub(crate) seed: u64,
    /// One dataset of 25 trajectories per point, two SNRs, two sizes (for tests only: not the
    /// protocol).
    pub(crate) quick: bool,
    /// Datasets per point (default 40, the protocol's).
    pub(crate) datasets: Option<u64>,
}

/// Median and 10th / 90th percentiles (nearest rank) of finite values; NaN when there are none.
fn quantiles(v: &[f64]) -> [f64; 3] {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return [f64::NAN; 3];
    }
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((p * (s.len() - 1) as f64).round() as usize).min(s.len() - 1)];
    [q(0.5), q(0.1), q(0.9)]
}

/// Every method's report name, in report order.
fn methods() -> [&'static str; 6] {
    Method::ALL.map(Method::name)
}

/// Scores of every method on every dataset, by method.
type Table = BTreeMap<&'static str, Vec<MethodScore>>;

fn collect(runs: Vec<Vec<MethodScore>>) -> Table {
    let mut t: Table = BTreeMap::new();
    for run in runs {
        for s in run {
            t.entry(s.method.name()).or_default().push(s);
        }
    }
    t
}

/// Median and 10th / 90th percentiles of one score over a point's datasets.
#[derive(Debug, Clone, Copy, Serialize)]
struct Quantiles {
    median: f64,
    p10: f64,
    p90: f64,
}

/// One method's scores at one point of a sweep (`None` where it has no such score).
#[derive(Debug, Clone, Serialize)]
struct MethodSummary {
    nupe: Option<Quantiles>,
    ncpe: Option<Quantiles>,
    b_error: Option<Quantiles>,
    constraint_ms: Option<Quantiles>,
    policy_ms: Option<Quantiles>,
    datasets: usize,
}

/// Every method's scores at one point, by method name.
type Summary = BTreeMap<String, MethodSummary>;

/// One score of a method's summary.
type Score = fn(&MethodSummary) -> Option<Quantiles>;

/// The median of `score` of method `m` in `s`.
fn median(s: &Summary, m: &str, score: Score) -> Option<f64> {
    s.get(m).and_then(score).map(|q| q.median)
}

/// One point of the SNR sweep.
#[derive(Debug, Serialize)]
struct SnrPoint {
    snr_db: f64,
    measured_snr_db: f64,
    methods: Summary,
}

/// The SNR sweep of one variant (with or without a task).
#[derive(Debug, Serialize)]
struct SnrSweep {
    variant: &'static str,
    points: Vec<SnrPoint>,
}

/// One point of the training-size sweep.
#[derive(Debug, Serialize)]
struct SizePoint {
    variant: &'static str,
    train_trajectories: usize,
    methods: Summary,
}

/// The protocol as run.
#[derive(Debug, Serialize)]
struct ProtocolRun {
    datasets_per_point: u64,
    trajectories_per_dataset: usize,
    snr_db: Vec<f64>,
    train_trajectories: Vec<usize>,
    seed: u64,
    quick: bool,
}

/// `compare.json`.
#[derive(Debug, Serialize)]
pub(crate) struct CompareResults {
    snr_sweep: Vec<SnrSweep>,
    size_sweep: Vec<SizePoint>,
    protocol: ProtocolRun,
    pub(crate) total_s: f64,
}

fn summary(t: &Table) -> Summary {
    t.iter()
        .map(|(name, scores)| {
            let pick = |f: &dyn Fn(&MethodScore) -> Option<f64>| {
                let v: Vec<f64> = scores.iter().filter_map(f).collect();
                (!v.is_empty()).then(|| {
                    let [median, p10, p90] = quantiles(&v);
                    Quantiles { median, p10, p90 }
                })
            };
            let m = MethodSummary {
                nupe: pick(&|s| Some(s.nupe)),
                ncpe: pick(&|s| Some(s.ncpe)),
                b_error: pick(&|s| s.b_error),
                constraint_ms: pick(&|s| Some(s.constraint_s * 1e3)),
                policy_ms: pick(&|s| Some(s.policy_s * 1e3)),
                datasets: scores.len(),
            };
            ((*name).to_owned(), m)
        })
        .collect()
}

/// One dataset: generated, noised, split 80/20 by trajectory (the last fifth tests).
fn dataset(
    with_task: bool,
    seed: u64,
    snr: f64,
    train_count: Option<usize>,
    trajectories: usize,
) -> Res<(Vec<Trajectory2d>, Vec<Trajectory2d>, f64)> {
    let p = Protocol2d {
        with_task,
        trajectories,
        ..Protocol2d::default()
    };
    let clean = p.generate(seed).map_err(err("protocol data"))?;
    let (noisy, measured) = add_noise(&clean, snr, seed ^ 0x5eed).map_err(err("noise"))?;
    let split = noisy.len() * 4 / 5;
    let (train, test) = noisy.split_at(split);
    let train = &train[..train_count.unwrap_or(split).min(split)];
    Ok((train.to_vec(), test.to_vec(), measured))
}

fn variant_name(with_task: bool) -> &'static str {
    if with_task { "with task" } else { "no task" }
}

/// Runs both sweeps; writes `compare.json`, `compare.md` and the figures under `opts.out`.
pub(crate) fn run(opts: &Options) -> Res<CompareResults> {
    let figs = opts.out.join("figures");
    std::fs::create_dir_all(&figs).map_err(err("creating the output directory"))?;
    let cfg = CompareConfig::protocol().map_err(err("features"))?;
    let (datasets, snrs, counts, trajectories): (u64, Vec<f64>, Vec<usize>, usize) = if opts.quick {
        (1, vec![50.0, 10.0], vec![5, 20], 25)
    } else {
        (
            40,
            (0..=20).map(|k| 50.0 - 2.0 * k as f64).collect(),
            (1..=8).map(|k| 5 * k).collect(),
            Protocol2d::default().trajectories,
        )
    };
    let datasets = opts.datasets.unwrap_or(datasets).max(1);
    let clock = std::time::Instant::now();
    let mut report = String::new();
    let _ = writeln!(
        report,
        "# capl against the earlier methods (2-D protocol)\n\n\
         Null-space policy ṙ = r(-0.5 - r²), θ̇ = 1; one constant constraint A = [cos t₀, sin t₀] per \
         trajectory (t₀ ~ U(0, 2π)); with a task, b ~ U(-0.3, 0.3) per trajectory; 50 Hz, 2 s \
         trajectories (100 samples) from x₀ ~ U(-1, 1)², {trajectories} per dataset, the last fifth held out; \
         {datasets} datasets per point; white noise on u at the SNR (noise power relative to the \
         measured power of u). Policies: 16 normalised Gaussians on {{±0.25, ±0.75}}² (variance 1), \
         kron(φᵀ, I₂). Errors on the held-out trajectories (true π and N): NUPE and NCPE; b error \
         on the training trajectories (see `capl_baselines::compare`). Median [10th, 90th percentile].\n"
    );
    let mut all_snr_rows = Vec::new();
    for with_task in [false, true] {
        let variant = variant_name(with_task);
        let mut per_snr = Vec::new();
        let mut measured_snr = Vec::new();
        for &snr in &snrs {
            let runs: Vec<(Vec<MethodScore>, f64)> = (0..datasets)
                .into_par_iter()
                .map(|d| {
                    let seed = opts.seed ^ (d * 7919) ^ (u64::from(with_task) << 40);
                    let (train, test, measured) =
                        dataset(with_task, seed, snr, None, trajectories)?;
                    let s = compare_methods(&train, &test, with_task, &cfg)
                        .map_err(err("comparison"))?;
                    Ok((s, measured))
                })
                .collect::<Res<_>>()?;
            let measured: Vec<f64> = runs.iter().map(|r| r.1).collect();
            measured_snr.push(quantiles(&measured)[0]);
            let table = collect(runs.into_iter().map(|r| r.0).collect());
            per_snr.push((snr, summary(&table), table));
        }
        // Report table: NUPE / NCPE per method at each SNR.
        let _ = writeln!(
            report,
            "## Error against SNR, {variant}\n\n| SNR (dB) | {} |\n|---|{}",
            methods().join(" | "),
            "---|".repeat(methods().len())
        );
        for (snr, s, _) in &per_snr {
            let cells: Vec<String> = methods()
                .iter()
                .map(|m| {
                    let g = |k| median(s, m, k).unwrap_or(f64::NAN);
                    format!("{:.2e} / {:.2e}", g(|q| q.nupe), g(|q| q.ncpe))
                })
                .collect();
            let _ = writeln!(report, "| {snr:.0} | {} |", cells.join(" | "));
        }
        let _ = writeln!(
            report,
            "\nCells: median NUPE / median NCPE. Percentiles and times are in `compare.json`.\n"
        );
        if with_task {
            let _ = writeln!(
                report,
                "Task-part error (median) at 50, 30, 10 dB: {}\n",
                methods()
                    .iter()
                    .filter_map(|m| {
                        let at = |snr: f64| {
                            per_snr
                                .iter()
                                .find(|(s, _, _)| (*s - snr).abs() < 1e-9)
                                .and_then(|(_, v, _)| median(v, m, |q| q.b_error))
                        };
                        at(50.0).map(|a| {
                            format!(
                                "{m} {a:.2e} / {} / {}",
                                at(30.0).map_or("-".into(), |v| format!("{v:.2e}")),
                                at(10.0).map_or("-".into(), |v| format!("{v:.2e}"))
                            )
                        })
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            );
        }
        // Where is capl not the most accurate? Reported, not tuned away.
        // Within 1 % counts as a tie (Lin 2015 constant minimises the same Σ (aᵀu)² as the
        // closed form when b = 0, so the two agree to the search's tolerance).
        let (mut worse, mut ties) = (Vec::new(), 0usize);
        for (snr, s, _) in &per_snr {
            let capl = median(s, "capl", |q| q.ncpe).unwrap_or(f64::NAN);
            for m in methods().iter().skip(1) {
                let other = median(s, m, |q| q.ncpe).unwrap_or(f64::NAN);
                if other < capl * 0.99 {
                    worse.push(format!("{m} at {snr:.0} dB ({other:.2e} < {capl:.2e})"));
                } else if other < capl * 1.01 {
                    ties += 1;
                }
            }
        }
        let _ = writeln!(
            report,
            "capl's median NCPE is the lowest (or within 1 %) at every SNR: **{}**{}; {ties} \
             method-SNR pairs within 1 % of capl\n",
            if worse.is_empty() { "yes" } else { "no" },
            if worse.is_empty() {
                String::new()
            } else {
                format!(" — lower by more than 1 %: {}", worse.join(", "))
            }
        );
        // Figures: log10 of the median errors against SNR.
        let scores: [(&str, &str, Score); 2] =
            [("nupe", "NUPE", |q| q.nupe), ("ncpe", "NCPE", |q| q.ncpe)];
        for (key, label, score) in scores {
            let mut chart = Chart::new(
                format!("{label} against SNR, {variant} (median of {datasets} datasets)"),
                "SNR (dB)",
                format!("log10 {label}"),
            );
            for m in methods() {
                chart = chart.with(Series::line(
                    m,
                    per_snr
                        .iter()
                        .filter_map(|(snr, s, _)| {
                            median(s, m, score)
                                .filter(|v| *v > 0.0)
                                .map(|v| (*snr, v.log10()))
                        })
                        .collect(),
                ));
            }
            let stem = figs.join(format!(
                "compare_{key}_{}",
                if with_task { "task" } else { "no_task" }
            ));
            write_chart(&stem, &chart).map_err(err("figure"))?;
        }
        all_snr_rows.push(SnrSweep {
            variant,
            points: per_snr
                .into_iter()
                .zip(measured_snr)
                .map(|((snr_db, methods, _), measured_snr_db)| SnrPoint {
                    snr_db,
                    measured_snr_db,
                    methods,
                })
                .collect(),
        });
    }

    // Training-size sweep at 50 dB, sequential so the times are not shared with other runs.
    let mut size_rows = Vec::new();
    let mut time_chart = Chart::new(
        "Time against training trajectories (50 dB, no task; constraints + policy)",
        "training trajectories",
        "log10 time (ms)",
    );
    let mut size_points: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
    for with_task in [false, true] {
        for &count in &counts {
            let runs: Vec<Vec<MethodScore>> = (0..datasets)
                .map(|d| {
                    let seed = opts.seed ^ (d * 104_729) ^ (u64::from(with_task) << 41);
                    let (train, test, _) =
                        dataset(with_task, seed, 50.0, Some(count), trajectories)?;
                    compare_methods(&train, &test, with_task, &cfg).map_err(err("comparison"))
                })
                .collect::<Res<_>>()?;
            let table = collect(runs);
            let s = summary(&table);
            if !with_task {
                for m in methods() {
                    let t = median(&s, m, |q| q.constraint_ms).unwrap_or(0.0)
                        + median(&s, m, |q| q.policy_ms).unwrap_or(0.0);
                    if t > 0.0 {
                        size_points
                            .entry(m)
                            .or_default()
                            .push((count as f64, t.log10()));
                    }
                }
            }
            size_rows.push(SizePoint {
                variant: variant_name(with_task),
                train_trajectories: count,
                methods: s,
            });
        }
    }
    for m in methods() {
        if let Some(p) = size_points.remove(m) {
            time_chart = time_chart.with(Series::line(m, p));
        }
    }
    write_chart(&figs.join("compare_time"), &time_chart).map_err(err("figure"))?;
    let _ = writeln!(
        report,
        "## Time against training size (50 dB)\n\n| trajectories | {} |\n|---|{}",
        methods().join(" | "),
        "---|".repeat(methods().len())
    );
    for row in size_rows
        .iter()
        .filter(|r| r.variant == variant_name(false))
    {
        let cells: Vec<String> = methods()
            .iter()
            .map(|m| {
                let g = |k| median(&row.methods, m, k).unwrap_or(f64::NAN);
                format!("{:.3} + {:.3}", g(|q| q.constraint_ms), g(|q| q.policy_ms))
            })
            .collect();
        let _ = writeln!(
            report,
            "| {} | {} |",
            row.train_trajectories,
            cells.join(" | ")
        );
    }
    let _ = writeln!(
        report,
        "\nCells: median ms for constraints (or null-space components) + policy, no task, one core \
         per dataset (sequential), {} — see `figures/compare_time.png`. Benchmarks of every method on one \
         dataset: `cargo bench -p capl-baselines --bench compare`.\n",
        machine()
    );
    let doc = CompareResults {
        snr_sweep: all_snr_rows,
        size_sweep: size_rows,
        protocol: ProtocolRun {
            datasets_per_point: datasets,
            trajectories_per_dataset: trajectories,
            snr_db: snrs,
            train_trajectories: counts,
            seed: opts.seed,
            quick: opts.quick,
        },
        total_s: clock.elapsed().as_secs_f64(),
    };
    write(
        &opts.out.join("compare.json"),
        serde_json::to_string_pretty(&doc)
            .map_err(err("compare.json"))?
            .as_bytes(),
    )?;
    write(&opts.out.join("compare.md"), report.as_bytes())?;
    Ok(doc)
}

fn machine() -> String {
    crate::machine_description()
}

fn write(path: &Path, bytes: &[u8]) -> Res<()> {
    capl::io::write_file(path, bytes).map_err(|e| e.to_string())
}

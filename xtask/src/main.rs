//! Project automation for capl, run as `cargo xtask <task>` (alias in `.cargo/config.toml`).
//!
//! Tasks compose the workspace's crates and cargo itself; they never hold library logic.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use clap::{Parser, Subcommand};

mod bench_stream;
mod compare;
mod paper;
mod wiping;

/// capl's project automation.
#[derive(Parser)]
#[command(name = "cargo xtask", about = "capl project automation", version)]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Run every experiment of the paper end to end (generate, write MCAP, read back, learn,
    /// save and load the model, execute in closed loop, measure) and write report.md,
    /// results.json, figures, datasets and models.
    ReproducePaper {
        /// Output directory.
        #[arg(long, default_value = "target/reproduce-paper")]
        out: PathBuf,
        /// Seed of every generator.
        #[arg(long, default_value_t = 2018)]
        seed: u64,
        /// Small sizes (seconds instead of the full run; for tests).
        #[arg(long)]
        quick: bool,
    },
    /// capl's closed form against Lin 2015, Howard 2009, Towell 2010 and DPL on the 2-D
    /// comparison protocol, swept over SNR and training size: compare.json, compare.md, figures.
    Compare {
        /// Output directory.
        #[arg(long, default_value = "target/compare")]
        out: PathBuf,
        /// Base seed.
        #[arg(long, default_value_t = 2015)]
        seed: u64,
        /// One small dataset per point, two SNRs, two sizes (for tests; not the protocol).
        #[arg(long)]
        quick: bool,
        /// Datasets per point (the protocol: 40). The full run takes about 1 h 30 min on two
        /// cores (the run kept in docs/compare/compare.md), mostly Towell 2010 and Lin 2015's
        /// Levenberg-Marquardt fits.
        #[arg(long)]
        datasets: Option<u64>,
    },
    /// Write the small demonstration datasets kept in datasets/demos/ (deterministic).
    GenDatasets {
        /// Output directory (the committed ones: `datasets`).
        #[arg(long, default_value = "datasets")]
        out: PathBuf,
    },
    /// Run the benchmarks (all crates, or one) and write their output, prefixed with a
    /// description of this machine, to target/bench-report.txt; all crates also run
    /// bench-stream's hour at 1 kHz.
    Bench {
        /// Only this package (e.g. capl-linalg).
        #[arg(long, short)]
        package: Option<String>,
    },
    /// Learning straight from long recordings (7 joints, written at bench time into
    /// target/bench-stream/): one read pass, the constant and the generic task, and the
    /// planar-surface task on a wiping recording, each timed from the file to the written
    /// model with its peak memory, in its own process of the release build (built when this
    /// one is not).
    BenchStream {
        /// Length of the recording, in minutes.
        #[arg(long, default_value_t = 60.0)]
        minutes: f64,
        /// Sample rate, in Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Where the recording and the results go.
        #[arg(long, default_value = "target/bench-stream")]
        out: PathBuf,
    },
    /// One measurement of bench-stream in this process (printed as JSON).
    #[command(hide = true)]
    BenchStreamRun {
        /// `read`, `constant` or `generic`.
        what: String,
        /// The recording.
        file: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.task {
        Task::ReproducePaper { out, seed, quick } => {
            let out = if out.is_absolute() {
                out
            } else {
                workspace_root().join(out)
            };
            match paper::run(&paper::Options {
                out: out.clone(),
                seed,
                quick,
            }) {
                Ok(results) => {
                    println!("{}", paper::summary(&results));
                    println!("report: {}", out.join("report.md").display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("xtask reproduce-paper: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Task::Compare {
            out,
            seed,
            quick,
            datasets,
        } => {
            let out = if out.is_absolute() {
                out
            } else {
                workspace_root().join(out)
            };
            match compare::run(&compare::Options {
                out: out.clone(),
                seed,
                quick,
                datasets,
            }) {
                Ok(doc) => {
                    println!(
                        "comparison done in {:.1} s: {}",
                        doc.total_s,
                        out.join("compare.md").display()
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("xtask compare: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Task::GenDatasets { out } => match paper::gen_datasets(&workspace_root().join(out)) {
            Ok(files) => {
                for f in files {
                    println!("wrote {}", f.display());
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("xtask gen-datasets: {e}");
                ExitCode::FAILURE
            }
        },
        Task::BenchStream { minutes, rate, out } => {
            let out = if out.is_absolute() {
                out
            } else {
                workspace_root().join(out)
            };
            let o = bench_stream::Options {
                minutes,
                rate_hz: rate,
                out,
            };
            match bench_stream::run(&o) {
                Ok(_) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("xtask bench-stream: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Task::BenchStreamRun { what, file } => match bench_stream::measure(&what, &file) {
            Ok(m) => match serde_json::to_string(&m) {
                Ok(s) => {
                    println!("{s}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("{e}");
                    ExitCode::FAILURE
                }
            },
            Err(e) => {
                eprintln!("{e}");
                ExitCode::FAILURE
            }
        },
        Task::Bench { package } => match bench(package.as_deref()) {
            Ok(path) => {
                println!("benchmark report written to {}", path.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("xtask bench: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

pub(crate) fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// One line describing the machine: CPU model, core count, OS.
fn machine_description() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!(
        "machine: {cpu}, {cores} cores available, {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

fn bench(package: Option<&str>) -> Result<PathBuf, String> {
    let root = workspace_root();
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(&root).arg("bench");
    match package {
        Some(p) => cmd.args(["--package", p]),
        None => cmd.arg("--workspace"),
    };
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run cargo bench: {e}"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    print!("{stdout}");
    if !out.status.success() {
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        return Err(format!("cargo bench failed with {}", out.status));
    }
    let mut report = format!("{}\n\n{stdout}", machine_description());
    // The whole suite also times learning straight from an hour-long 1 kHz recording.
    if package.is_none() {
        let o = bench_stream::Options {
            minutes: 60.0,
            rate_hz: 1000.0,
            out: root.join("target/bench-stream"),
        };
        report.push_str("\nbench-stream (60 min at 1 kHz, 7 joints, file to model):\n");
        for m in bench_stream::run(&o)? {
            report.push_str(&format!(
                "{:<9} {} samples, {} pass(es), {:.2} s, {:.3} M samples/s/core, peak {} bytes\n",
                m.what,
                m.samples,
                m.passes,
                m.seconds,
                m.samples_per_s_per_core / 1e6,
                m.peak_bytes.map_or_else(|| "n/a".into(), |b| b.to_string())
            ));
        }
    }
    let dir = root.join("target");
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let path = dir.join("bench-report.txt");
    capl::io::write_file(&path, report.as_bytes()).map_err(|e| e.to_string())?;
    Ok(path)
}

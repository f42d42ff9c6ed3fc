//! `capl`: constraint-aware policy learning from the command line (Armesto et al., IJRR 2018).
//!
//! From a ROS 2 recording (`ros2 bag record -s mcap`) and a URDF to a learnt, simulated,
//! plotted wiping policy: `inspect`, `import`, `segment`, `learn`, `evaluate`, `simulate`,
//! `kinematics`. Every command takes `--json` and then prints one JSON document on stdout.
//! Exit codes: 0 success, 2 bad input (a file, topic, joint or option), 1 internal failure, 3 a
//! result that failed its checks, 4 statistics files that lack a round the task takes.
//! See `docs/tutorial.md`.

use std::process::ExitCode;

use clap::Parser;

mod args;
mod cmd;
mod error;
mod output;
mod paths;
mod robot;

use args::{Cli, Command};

/// On SIGINT, SIGTERM or SIGHUP: remove the temporary files of the writes in progress (their
/// targets keep their old content) and exit with `128 + signal`, as a shell reports it.
fn clean_up_on_signals() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    if let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) {
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                capl::io::exit_removing_temporary_files(128 + sig);
            }
        });
    }
}

fn main() -> ExitCode {
    clean_up_on_signals();
    let cli = Cli::parse();
    let out = output::Output::new(cli.json);
    let result = match cli.command {
        Command::Inspect(a) => cmd::inspect::run(&a, &out),
        Command::Import(a) => cmd::import::run(&a, &out),
        Command::Segment(a) => cmd::segment::run(&a, &out),
        Command::Learn(a) => cmd::learn::run(&a, &out),
        Command::Stats(a) => cmd::stats::run(&a, &out),
        Command::Evaluate(a) => cmd::evaluate::run(&a, &out),
        Command::Simulate(a) => cmd::simulate::run(&a, &out),
        Command::Kinematics(a) => cmd::kinematics::run(&a, &out),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            out.clear_progress();
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

//! The `pairlift` command line: parses and dispatches to the library's commands
//! (`pairlift::commands`, one module a command; `viewer` is `pairlift view`, the web viewer).

use clap::{Parser, Subcommand};
use pairlift::commands::{
    bench, complete, convert, demo, eval, lift, prepare, sample, score, seed, viewer,
};
use std::process::ExitCode;

/// Lifting by sampling: plausible closely interacting 3D pose-pairs from 2D annotations.
#[derive(Parser)]
#[command(name = "pairlift", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Demo(demo::Args),
    Eval(eval::Args),
    Bench(bench::Args),
    Score(score::Args),
    Seed(seed::Args),
    Prepare(prepare::Args),
    Sample(sample::Args),
    Convert(convert::Args),
    View(viewer::Args),
    Lift(lift::Args),
    Complete(complete::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Bench(a) => bench::run_cmd(a),
        Command::Score(a) => score::run(a),
        Command::Seed(a) => seed::run(a),
        Command::Prepare(a) => prepare::run(a),
        Command::Sample(a) => sample::run_cmd(a),
        Command::Convert(a) => convert::run(a),
        Command::View(a) => viewer::run(a),
        Command::Lift(a) => lift::run(a),
        Command::Complete(a) => complete::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.is::<sample::Interrupted>() => {
            eprintln!("{e}");
            ExitCode::from(sample::EXIT_INTERRUPTED)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

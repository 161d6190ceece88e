//! The `pairlift` command line: a thin layer over pairlift-core and pairlift-io.

//!
//! One module a command (`viewer` is `pairlift view`, the web viewer); `cli` holds what they share.

mod bench;
mod cli;
// TEMP: until complete/mod.rs declares it (the command is wired in there).
#[allow(dead_code)]
mod complete {
    pub mod pairs;
}
mod convert;
mod demo;
mod eval;
mod lift;
mod prepare;
mod sample;
mod score;
mod seed;
mod viewer;

use clap::{Parser, Subcommand};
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

//! The `pairlift` command line: a thin layer over pairlift-core and pairlift-io.

mod bench;
mod demo;
mod prepare;
mod sample;
mod score;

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
    Bench(bench::Args),
    Score(score::Args),
    Prepare(prepare::Args),
    Sample(sample::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Bench(a) => bench::run_cmd(a),
        Command::Score(a) => score::run(a),
        Command::Prepare(a) => prepare::run(a),
        Command::Sample(a) => sample::run_cmd(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

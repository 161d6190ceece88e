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

/// An argument that is not UTF-8 text, in words: pairlift records its command line and the
/// paths it reads in JSON (run.json, the outputs' provenance), which holds text only, so such
/// a name is refused before anything is read or written.
fn non_utf8_argument() -> Option<String> {
    std::env::args_os()
        .enumerate()
        .skip(1)
        .find(|(_, a)| a.to_str().is_none())
        .map(|(i, a)| {
            format!(
                "argument {i} ({:?}) is not UTF-8 text; pairlift records its command line and \
                 paths in JSON files, which hold text only: rename that file or folder",
                a.to_string_lossy()
            )
        })
}

fn main() -> ExitCode {
    if let Some(why) = non_utf8_argument() {
        eprintln!("error: {why}");
        return ExitCode::from(2);
    }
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

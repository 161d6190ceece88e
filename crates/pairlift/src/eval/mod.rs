//! `pairlift eval`: coverage or gap closed of one run, or the whole salsa evaluation of the
//! paper's sec. 6.

mod coverage;
mod gap;
pub(crate) mod report;
mod salsa;

use anyhow::Result;

/// Evaluate runs against ground truth.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    Coverage(coverage::CoverageArgs),
    Gap(gap::GapArgs),
    Salsa(salsa::SalsaArgs),
}

pub fn run(a: Args) -> Result<()> {
    match a.what {
        What::Coverage(c) => coverage::run(c),
        What::Gap(g) => gap::run(g),
        What::Salsa(s) => salsa::run(s),
    }
}

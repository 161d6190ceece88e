//! `pairlift eval`: coverage of one run, or the whole salsa evaluation of the paper's sec. 6.

mod coverage;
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
    Salsa(salsa::SalsaArgs),
}

pub fn run(a: Args) -> Result<()> {
    match a.what {
        What::Coverage(c) => coverage::run(c),
        What::Salsa(s) => salsa::run(s),
    }
}

//! `pairlift eval`: coverage or gap closed of one run, or the whole salsa evaluation of the
//! paper's sec. 6.

mod coverage;
mod gap;
mod latent;
pub(crate) mod report;
mod salsa;

use anyhow::Result;

/// Evaluate runs against ground truth.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift eval coverage --ground-truth gt.json --run run1 --at 1000,10000 --metrics C
  pairlift eval gap --run run1 --ground-truth gt.json --oracle oracle.json
  pairlift eval latent --run run1 --draws 1000             # SPEC 6b: the latent target's sum vs the max
  pairlift eval salsa --out eval-salsa --report salsa.md   # the paper's sec. 6, both protocols
  pairlift eval salsa --out eval-quick --quick             # the small version CI runs

Coverage is a mean distance to the nearest sample (D_C in metres, D_I3 and D_S unitless): lower
is better. The gap closed is 0 for the seed alone and 1 for perfect lifting: higher is better.
`pairlift eval COMMAND --help` gives each one's options.")]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    Coverage(coverage::CoverageArgs),
    Gap(gap::GapArgs),
    Latent(latent::LatentArgs),
    Salsa(salsa::SalsaArgs),
}

pub fn run(a: Args) -> Result<()> {
    match a.what {
        What::Coverage(c) => coverage::run(c),
        What::Gap(g) => gap::run(g),
        What::Latent(l) => latent::run(l),
        What::Salsa(s) => salsa::run(s),
    }
}

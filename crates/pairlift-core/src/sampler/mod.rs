//! Metropolis-Hastings (sec. 5, eq. 10) over a chain state of theta and its view samples:
//! kernels ([`kernel`]), the paper's proposals as widths ([`gaussian`], [`velocity`]), the pair
//! target as a [`kernel::Model`] ([`pair`]), K chains in blocks ([`run`]) and diagnostics.

pub mod clip;
pub mod diagnostics;
pub mod gaussian;
pub mod jump;
pub mod kernel;
pub mod latent;
pub mod pair;
pub mod run;
#[cfg(test)]
mod toy;
pub mod velocity;

pub use kernel::{Cycle, DiagonalMove, Kernel, Model, MoveCount, Phase, State, ViewMoves, Widths};

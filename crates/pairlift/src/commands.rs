//! The `pairlift` commands, one module a command, each with its clap arguments (`Args`) and its
//! `run`: the binary only parses and dispatches, and other front ends (the Python package)
//! call the same code, so they check and say exactly what the command line does.
//!
//! Items here are documented by their `--help` (the clap doc comments), not as library API.
#![allow(missing_docs)]

pub mod bench;
pub mod cli;
pub mod complete;
pub mod convert;
pub mod demo;
pub mod eval;
pub mod lift;
pub mod prepare;
pub mod sample;
pub mod score;
pub mod seed;
pub mod viewer;

//! One module per command group; each turns its clap structs into library calls.

pub mod robot;

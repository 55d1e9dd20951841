//! One module per command group; each turns its clap structs into library calls.

pub mod detect;
pub mod learn;
pub mod plan;
pub mod robot;
pub mod ros;
pub mod run;
pub mod servo;
pub mod sim;

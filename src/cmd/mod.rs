//! One module per subcommand, each with its clap `Args` and a `run`.

pub mod calibrate;
pub mod check;
pub mod daemon;
pub mod eval;
pub mod import;
pub mod monitor;
pub mod record;
pub mod replay;
pub mod run;
pub mod simulate;
pub mod stage;
pub mod status;
pub mod steps;
pub mod tap;

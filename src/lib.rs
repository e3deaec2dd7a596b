//! altifuse: the command-line front end. Each subcommand is a module of
//! [`cmd`] with a clap `Args` and a `run` function; `main` only parses the
//! arguments and calls it, so tests can call the same `run`.

pub mod cli;
pub mod cmd;
pub mod pipeline;
pub mod plot;

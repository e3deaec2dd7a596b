//! altifuse: the command-line front end. Each subcommand is a module with a
//! `run` function; `main` only parses arguments and calls it.

pub mod cli;

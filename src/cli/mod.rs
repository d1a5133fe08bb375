//! The `thumbgal` command line: one module per subcommand, each with its clap `Args` and a `run`.
//!
//! Commands return `anyhow::Result`; an error whose chain holds a [`BadInput`] is the user's
//! (exit code 2), anything else is internal or a device failure (exit code 1).

use std::fmt::Display;

/// Marks an error as caused by user input (rule files, glTF files, flags): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Wraps any displayable error as bad input.
pub fn bad_input(e: impl Display) -> anyhow::Error {
    anyhow::Error::new(BadInput(e.to_string()))
}

/// The exit code for an error returned by a command.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    if e.chain().any(|c| c.is::<BadInput>()) {
        2
    } else {
        1
    }
}

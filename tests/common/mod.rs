//! Helpers shared by the tests that run the `thumbgal` binary.

use std::process::{Command, Output};

/// Runs the binary with the validation layer on.
pub fn thumbgal<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_thumbgal"))
        .args(args)
        .env("THUMBGAL_VALIDATION", "1")
        .output()
        .expect("run thumbgal")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

//! Any text must parse to a rule set or to diagnostics, and any rule set that parses must derive
//! a model or report an error, never panic. Run: `cargo +nightly fuzz run parse corpus ../rules`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use thumbgal::grammar::{Limits, RuleSet};

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else { return };
    match RuleSet::parse(src, "fuzz.cga", Path::new(".")) {
        Ok(rules) => {
            // Small limits keep each input fast; the limits themselves are what is exercised.
            let limits = Limits { max_depth: 48, max_shapes: 20_000, max_faces: 50_000, max_work: 20_000_000, max_value_bytes: 256 << 20 };
            let _ = rules.derive(&rules.default_values(), rules.start_shapes()[0], 1, &limits);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});

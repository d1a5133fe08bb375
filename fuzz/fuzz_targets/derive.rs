//! The evaluator on any rule text and parameter values: a model or an error, never a panic,
//! an abort or a hang. Input: rule text, then after a NUL byte `NAME=VALUE` lines (set as
//! parameters, typed by each attribute's default), a start shape and a seed, as `thumbgal derive`
//! takes them. Run: `cargo +nightly fuzz run derive corpus/derive`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use thumbgal::grammar::{Limits, RuleSet, StartShape};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let (rules_text, settings) = text.split_once('\0').unwrap_or((text, ""));
    let Ok(rules) = RuleSet::parse(rules_text, "fuzz.cga", Path::new(".")) else { return };
    let mut values = rules.default_values();
    let mut start = rules.start_shapes()[0];
    let mut seed = 0u64;
    for line in settings.lines() {
        match line.split_once('=') {
            Some(("@start", name)) => start = name.parse::<StartShape>().unwrap_or(start),
            Some(("@seed", s)) => seed = s.parse().unwrap_or(seed),
            Some((name, value)) => {
                let _ = rules.set_param(&mut values, name, value);
            }
            None => {}
        }
    }
    // Small limits keep each input fast; the limits themselves are what is exercised.
    let limits = Limits { max_depth: 48, max_shapes: 20_000, max_faces: 50_000, max_work: 20_000_000, max_value_bytes: 256 << 20 };
    if let Ok(model) = rules.derive(&values, start, seed, &limits) {
        // What the renderer relies on must hold, or be reported by validate.
        if model.validate().is_ok() {
            let _ = model.triangulate();
            let _ = model.bounding_sphere();
        }
    }
});

//! The command line's own flag parsing: `thumbgal derive`'s flags through clap, then the value
//! parsers (`--param`, `--start`, `--views`, `--view`) against a shipped rule set. Input: the
//! arguments separated by NUL bytes. Never a panic; bad flags are errors. Run:
//! `cargo +nightly fuzz run flags corpus/flags`.
#![no_main]

use clap::{Args, Command, FromArgMatches};
use libfuzzer_sys::fuzz_target;
use std::path::Path;
use std::sync::OnceLock;
use thumbgal::cli::derive::DeriveArgs;
use thumbgal::cli::{parse_view, parse_views};
use thumbgal::grammar::RuleSet;

fn rules() -> &'static RuleSet {
    static RULES: OnceLock<RuleSet> = OnceLock::new();
    RULES.get_or_init(|| {
        let text = include_str!("../../rules/paris.cga");
        RuleSet::parse(text, "paris.cga", Path::new("../rules")).expect("the shipped rule set parses")
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let argv = std::iter::once("derive").chain(text.split('\0'));
    let command = DeriveArgs::augment_args(Command::new("derive"));
    let Ok(matches) = command.try_get_matches_from(argv) else { return };
    let Ok(args) = DeriveArgs::from_arg_matches(&matches) else { return };
    let _ = args.derivation.inputs(rules());
    for value in text.split('\0') {
        let _ = parse_views(value);
        let _ = parse_view(value);
    }
});

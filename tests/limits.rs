//! Hostile rule files: each limit of docs/limits.md holds with a located error (never a stack
//! overflow, a hang or memory out of proportion to the file), and non-finite geometry is an
//! error naming the rule that made it.

use std::path::Path;

use thumbgal::grammar::{GrammarError, Limits, RuleSet, MAX_RULE_FILE_BYTES};

fn parse(src: &str) -> Result<RuleSet, GrammarError> {
    RuleSet::parse(src, "hostile.cga", Path::new("."))
}

fn derive(rules: &RuleSet) -> Result<thumbgal::model::Model, GrammarError> {
    rules.derive(&rules.default_values(), rules.start_shapes()[0], 0, &Limits::default())
}

/// Runs `f` on a thread with the 2 MiB stack that gallery workers get.
fn on_worker_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new().stack_size(2 << 20).spawn(f).expect("spawn").join().expect("no overflow")
}

fn chain(terms: usize) -> String {
    vec!["1"; terms].join("+")
}

#[test]
fn a_long_operator_chain_is_a_located_error_not_a_stack_overflow() {
    // 50,000 terms in a rule that is never used, and 5,000 in the start rule on a worker stack.
    let unused = format!("A --> extrude(10) X\nB --> extrude({}) Y\n", chain(50_000));
    let e = parse(&unused).expect_err("too deep");
    let text = e.to_string();
    assert!(text.contains("nested too deeply") && text.contains("hostile.cga:2:"), "{}", &text[..300.min(text.len())]);

    let used = format!("A --> extrude({}) X\n", chain(5_000));
    let text = on_worker_stack(move || parse(&used).map(|_| ()).expect_err("too deep").to_string());
    assert!(text.contains("hostile.cga:1:"), "{}", &text[..300.min(text.len())]);
}

#[test]
fn an_error_on_a_very_long_line_shows_a_window_of_it() {
    // The 50,000-term chain is one 100 KB line; the message shows ~120 bytes of it around the
    // error, with the line's number, not the whole line.
    let src = format!("A --> extrude(10) X\nB --> extrude({}) Y\n", chain(50_000));
    let text = parse(&src).expect_err("too deep").to_string();
    assert!(text.len() < 1_000, "{} bytes: {}", text.len(), &text[..300.min(text.len())]);
    assert!(text.contains("hostile.cga:2:") && text.contains("2 | ...") && text.contains("1+1+1"), "{text}");
    // A short line is shown whole.
    let text = parse("A --> extrude(10 X\n").expect_err("unclosed").to_string();
    assert!(text.contains("1 | A --> extrude(10 X"), "{text}");
}

#[test]
fn chains_within_the_limit_evaluate_on_a_worker_stack() {
    // 400 operators, and 300 inside brackets nested 30 deep: both within 500 levels.
    let flat = format!("A --> extrude({}) X\n", chain(400));
    let nested = format!("A --> extrude({}{}{})  X\n", "(1+".repeat(30), chain(300), ")".repeat(30));
    for (src, height) in [(flat, 400.0), (nested, 330.0)] {
        let bbox = on_worker_stack(move || {
            let rules = parse(&src).expect("parses");
            derive(&rules).expect("derives").aabb()
        });
        assert!((bbox.max.y - bbox.min.y - height).abs() < 1e-3, "{bbox:?}");
    }
}

#[test]
fn non_finite_or_overflowing_geometry_names_the_rule() {
    for (src, rule) in [
        ("Lot --> extrude(1e30) Mass\n", "Lot"),
        ("Lot --> extrude(1e308) Mass\n", "Lot"),
        ("Lot --> Up\nUp --> t(0, 1e200, 0) s('1e200, '1, '1) Far\n", "Up"),
        ("Lot --> extrude(10) Big\nBig --> s('1e300, '1e300, '1e300) Huge\n", "Big"),
    ] {
        let rules = parse(src).expect("parses");
        let e = derive(&rules).expect_err(src);
        let text = e.to_string();
        assert!(text.contains(&format!("`{rule}`")) && text.contains("outside"), "{src}: {text}");
        assert!(matches!(e, GrammarError::Runtime { .. }));
    }
    // Large but representable models still derive.
    let rules = parse("Lot --> extrude(900000) Mass\n").expect("parses");
    assert!(derive(&rules).expect("within the limit").faces.len() == 6);
}

#[test]
fn rule_files_must_be_regular_and_within_the_size_limit() {
    let dir = tempfile::tempdir().expect("tempdir");
    let big = dir.path().join("big.cga");
    let file = std::fs::File::create(&big).expect("create");
    file.set_len(MAX_RULE_FILE_BYTES + 1).expect("sparse file");
    let e = RuleSet::load(&big).expect_err("too large");
    assert!(e.to_string().contains("limit") && e.to_string().contains("big.cga"), "{e}");

    let e = RuleSet::load(Path::new("/dev/zero")).expect_err("a device");
    assert!(e.to_string().contains("character device"), "{e}");

    let fifo = dir.path().join("fifo.cga");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo").success());
    let e = RuleSet::load(&fifo).expect_err("a FIFO");
    assert!(e.to_string().contains("FIFO"), "{e}");

    std::fs::write(dir.path().join("latin1.cga"), b"attr a = \"\xe9\"\n").expect("write");
    let e = RuleSet::load(&dir.path().join("latin1.cga")).expect_err("not UTF-8");
    assert!(e.to_string().contains("latin1.cga"), "{e}");
}

#[test]
fn many_errors_are_reported_in_full_and_capped() {
    // 200,000 definitions of one rule: each is an error, but checking and reporting stay linear
    // (this took minutes when every duplicate was compared with every other). No clock is
    // asserted on: a quadratic check shows as this test running for minutes, not as a flaky
    // failure on a slow machine.
    let src = "A --> X\n".repeat(200_000);
    let e = parse(&src).expect_err("duplicates");
    let GrammarError::Syntax { locations, .. } = e else { panic!("{e}") };
    assert_eq!(locations.len(), 30);
    assert_eq!(locations[0].line, 2);
}

#[test]
fn an_i_asset_cannot_read_buffers_outside_the_rule_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules = dir.path().join("rules");
    std::fs::create_dir_all(rules.join("assets")).expect("mkdir");
    let triangle: Vec<u8> =
        [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0].iter().flat_map(|c| c.to_le_bytes()).collect();
    std::fs::write(dir.path().join("secret.bin"), &triangle).expect("write");
    std::fs::write(rules.join("shared.bin"), &triangle).expect("write");
    let asset = |uri: &str| {
        format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}}],
            "bufferViews":[{{"buffer":0,"byteLength":36}}],"buffers":[{{"byteLength":36,"uri":"{uri}"}}]}}"#
        )
    };
    let rule_file = rules.join("r.cga");
    std::fs::write(&rule_file, "Lot --> s(1, 1, 1) i(\"assets/a.gltf\") X\n").expect("write");
    std::fs::write(rules.join("assets/a.gltf"), asset("../../secret.bin")).expect("write");
    // A missing or refused asset is a warning, as in CityEngine: nothing is inserted.
    let rule_set = RuleSet::load(&rule_file).expect("parses");
    let model = derive(&rule_set).expect("derives without the asset");
    assert!(model.faces.is_empty(), "the asset was read from outside the rule folder");
    let warnings = rule_set.warnings().join("\n");
    assert!(warnings.contains("outside") && warnings.contains("a.gltf"), "{warnings}");
    // Inside the rule folder, `../` out of the asset's own folder is fine.
    std::fs::write(rules.join("assets/a.gltf"), asset("../shared.bin")).expect("write");
    assert!(!derive(&RuleSet::load(&rule_file).expect("parses")).expect("inside").faces.is_empty());
}

#[test]
fn imports_are_regular_files_within_the_limit_together() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fifo = dir.path().join("lib.cga");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo").success());
    let main = dir.path().join("main.cga");
    std::fs::write(&main, "import \"lib.cga\"\nLot --> X\n").expect("write");
    let e = RuleSet::load(&main).expect_err("a FIFO import");
    assert!(e.to_string().contains("lib.cga") && e.to_string().contains("main.cga:1:"), "{e}");

    // Two imports of 5 MiB each: each is within the limit, together they are not.
    let half = format!("attr a = 1\n{}", "// padding\n".repeat((5 << 20) / 11));
    std::fs::write(dir.path().join("a.cga"), &half).expect("write");
    std::fs::write(dir.path().join("b.cga"), &half).expect("write");
    std::fs::write(&main, "import p : \"a.cga\"\nimport q : \"b.cga\"\nLot --> X\n").expect("write");
    let Err(e) = RuleSet::load(&main) else { panic!("10 MiB of rule files together loaded") };
    assert!(e.to_string().contains("together"), "{e}");
}

#[test]
fn a_string_that_keeps_doubling_stops_at_the_string_limit() {
    // Issue 23: `G(s) --> G(s + s)` aborted after gigabytes; now a located error at the `+`.
    let src = "Lot --> G(\"ab\")\nG(s) --> G(s + s)\n";
    let e = derive(&parse(src).expect("parses")).expect_err("too long").to_string();
    assert!(e.starts_with("hostile.cga:2:12: error: a string of 33554432 bytes, above the limit of 16777216"), "{e}");
    // Doubling declarations stop the same way, when the file loads.
    let decls: String = (1..30).map(|i| format!("const s{i} = s{} + s{}\n", i - 1, i - 1)).collect();
    let e = parse(&format!("const s0 = \"abcdefgh\"\n{decls}Lot --> X\n")).expect_err("too long").to_string();
    assert!(e.contains("above the limit of 16777216"), "{e}");
    // `replace` grows a string too.
    let src = "const big = replace(\"aaaa\", \"a\", \"bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb\")\nLot --> R(big, 8)\n\
               R(s, n) --> case n > 0 : R(replace(s, \"b\", \"bbbbbbbbbbbbbbbb\"), n - 1) else : X\n";
    let e = derive(&parse(src).expect("parses")).expect_err("too long").to_string();
    assert!(e.contains("above the limit of 16777216") && e.contains("replace(s"), "{e}");
}

/// The face count of the default model under `limits` (a count, so a failed `expect_err` does
/// not print a model).
fn derive_with(rules: &RuleSet, limits: &Limits) -> Result<usize, GrammarError> {
    rules.derive(&rules.default_values(), rules.start_shapes()[0], 0, limits).map(|m| m.faces.len())
}

#[test]
fn arrays_kept_by_pending_shapes_stop_at_the_value_budget() {
    // Issue 23: each pending sibling kept its own million-item array, and the derivation aborted
    // at 3.7 GB. The budget counts the bytes alive and stops it where they cross the limit, at
    // the default limit and at a small one alike.
    let src = "Lot --> A([0:999999])\nA(a) --> A(a + 1) A(a + 1)\n";
    let rules = parse(src).expect("parses");
    for limits in [Limits::default(), Limits { max_value_bytes: 64 << 20, ..Limits::default() }] {
        let e = derive_with(&rules, &limits).expect_err("over budget").to_string();
        let budget = format!("above its budget of {} bytes", limits.max_value_bytes);
        assert!(e.starts_with("hostile.cga:2:") && e.contains(&budget) && e.contains("max_value_bytes"), "{e}");
    }
    // The same array shared by every shape counts once: 2^12 leaves hold it and derive.
    let shared = "Lot --> A([0:999999], 12)\nA(a, n) --> case n > 0 : A(a, n - 1) A(a, n - 1) else : X\n";
    let model = derive(&parse(shared).expect("parses")).expect("one array alive");
    assert_eq!(model.faces.len(), 1 << 12);
}

#[test]
fn values_made_by_declarations_stop_at_the_value_budget_when_the_file_loads() {
    // 100 constants of 15 MiB each: every one within the string limit, 1.5 GB together.
    let decls: String = (0..100).map(|i| format!("const s{i} = big + \"{i}\"\n")).collect();
    let src =
        format!("const big = replace(\"{}\", \"x\", \"yyyyyyyyyyyyyyyy\")\n{decls}Lot --> X\n", "x".repeat(15 << 16));
    let e = parse(&src).expect_err("over budget").to_string();
    assert!(e.contains("above its budget of 1073741824 bytes"), "{}", &e[..e.len().min(600)]);
}

#[test]
fn repeated_costly_work_stops_at_the_work_budget() {
    // Issue 23: 100,000 shapes that each build a million-item array would run for 1.5 hours. The
    // work budget ends it with a located error; a small budget shows it without the wait.
    let src = "Lot --> split(x) { ~0.0001 : A }*\nA --> B(size([0:999999]))\nB(n) --> X\n";
    let rules = parse(src).expect("parses");
    let limits = Limits { max_work: 20_000_000, ..Limits::default() };
    let e = derive_with(&rules, &limits).expect_err("over budget").to_string();
    assert!(e.starts_with("hostile.cga:2:") && e.contains("work budget of 20000000 units"), "{e}");
    // Operations pay per vertex: splitting a big mass over and over runs out too.
    let src = "Lot --> extrude(10) split(y) { ~0.001 : A }*\nA --> comp(f) { all : B }\n";
    let limits = Limits { max_work: 50_000, ..Limits::default() };
    let e = derive_with(&parse(src).expect("parses"), &limits).expect_err("over budget").to_string();
    assert!(e.contains("work budget of 50000 units"), "{e}");
    // Laying an asset over an outline cuts each of its vertices at each edge: a sphere (thousands
    // of vertices) over a lot split into many small pieces pays for every cut.
    let src = "Lot --> split(x) { ~0.05 : insertAlongUV(0, \"builtin:sphere\", 1) S }*\n";
    let limits = Limits { max_work: 500_000, ..Limits::default() };
    let e = derive_with(&parse(src).expect("parses"), &limits).expect_err("over budget").to_string();
    assert!(e.starts_with("hostile.cga:1:") && e.contains("work budget of 500000 units"), "{e}");
    // The shipped rule sets' default models spend under 1 % of the default work budget.
    for entry in std::fs::read_dir("rules").expect("rules/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "cga") {
            continue;
        }
        let rules = RuleSet::load(&path).expect("loads");
        let limits = Limits::default();
        let (_, trace) = rules
            .derive_traced(&rules.default_values(), rules.start_shapes()[0], 0, &limits)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(trace.work < limits.max_work / 100, "{}: {} units", path.display(), trace.work);
    }
}

#[test]
fn a_range_wider_than_the_largest_float_samples_within_it() {
    // Issue 23: `@Range(-1e308, 1e308)` panicked in the sampler ("range overflow").
    let src = "@Range(-1e308, 1e308)\nattr w = 0\n@Range(-1e308, 1e308)\nattr n = 0\nLot --> X\n";
    let rules = parse(src).expect("parses");
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(7);
    for _ in 0..1000 {
        let values = rules.sample_values(&mut rng);
        let thumbgal::grammar::Value::Num(w) = values["w"] else { panic!("a number") };
        assert!(w.is_finite() && (-1e308..=1e308).contains(&w), "{w}");
    }
    for spread in [0.0, 0.5, 1.0] {
        let base = thumbgal::analysis::sampling::SampleSpec {
            values: rules.default_values(),
            start: rules.start_shapes()[0],
            seed: 1,
        };
        let source = thumbgal::analysis::sampling::SampleSource::around(
            std::sync::Arc::new(parse(src).expect("parses")),
            &base,
            spread,
            50,
            3,
            &[],
        )
        .expect("samples");
        let thumbgal::analysis::sampling::SampleSource::Rules { specs, .. } = source else { panic!("rules") };
        for s in &specs {
            let thumbgal::grammar::Value::Num(w) = s.values["w"] else { panic!("a number") };
            assert!(w.is_finite() && (-1e308..=1e308).contains(&w), "spread {spread}: {w}");
            if spread == 0.0 {
                assert_eq!(w, 0.0, "spread 0 keeps the base value");
            }
        }
    }
}

#[test]
fn fifty_thousand_attributes_load_and_derive() {
    // Issue 23: each parameter value was checked with a linear search of the declarations, so a
    // derivation was quadratic in them (4 s at 50,000). The lookup is by name now; BENCHMARKS.md
    // has the times. This checks the values are still matched to the right declarations.
    let decls: String = (0..50_000).map(|i| format!("attr a{i} = {i}\n")).collect();
    let rules = parse(&format!("{decls}Lot --> extrude(a49999 / 10000) X\n")).expect("parses");
    let mut values = rules.default_values();
    rules.set_param(&mut values, "a49999", "20000").expect("an attribute");
    let model = rules.derive(&values, rules.start_shapes()[0], 0, &Limits::default()).expect("derives");
    assert!((model.aabb().max.y - 2.0).abs() < 1e-5, "{:?}", model.aabb());
    values.insert("nope".into(), thumbgal::grammar::Value::Num(1.0));
    let e = rules.derive(&values, rules.start_shapes()[0], 0, &Limits::default()).expect_err("unknown");
    assert!(e.to_string().contains("unknown parameter `nope`"), "{e}");
}

#[test]
fn diagnostics_show_terminal_controls_instead_of_sending_them() {
    // Issue 23: a rule file's escape sequences (clear screen, set title) were echoed raw.
    let src = "Lot --> extrude(10) \u{1b}[2J\u{1b}]0;owned\u{7}X(\n";
    let e = parse(src).expect_err("syntax error").to_string();
    assert!(!e.chars().any(|c| c.is_control() && c != '\n'), "{e:?}");
    assert!(e.contains('\u{241b}'), "ESC shows as its control picture: {e}");
    // The caret still points under the same character of the excerpt.
    let src = "Lot --> \u{1b}\u{1b}\u{1b} extrude(1) X\n";
    let e = parse(src).expect_err("syntax error").to_string();
    let lines: Vec<&str> = e.lines().collect();
    let source = lines.iter().position(|l| l.contains("extrude")).expect("excerpt");
    let at = lines[source].chars().position(|c| c == '\u{241b}').expect("picture");
    let caret = lines[source + 1].chars().position(|c| c == '^').expect("caret");
    assert_eq!(at, caret, "{e}");
}

//! Derivation timings without the GPU feature, to build on two checkouts and run side by side.
//! `dbench hash` prints a hash of every model (rules/*.cga and the public corpus, defaults and
//! seeded samples at seeds 0..5) so two checkouts can be compared for bit-identical output.
use rand::SeedableRng;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thumbgal::grammar::{Limits, RuleSet};

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> f64 {
    let mut best = f64::MAX;
    for _ in 0..reps {
        let t = Instant::now();
        std::hint::black_box(f());
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    best
}

struct Fnv(u64);
impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf29ce484222325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x100000001b3);
        }
    }
    fn u32(&mut self, x: u32) {
        self.bytes(&x.to_le_bytes())
    }
    fn f32(&mut self, x: f32) {
        self.u32(x.to_bits())
    }
}

fn model_hash(r: &Result<thumbgal::model::Model, thumbgal::grammar::GrammarError>) -> (String, usize) {
    let mut h = Fnv::new();
    match r {
        Err(e) => {
            h.bytes(format!("{e}").as_bytes());
            (format!("err:{:016x}", h.0), 0)
        }
        Ok(m) => {
            for t in &m.terminals {
                h.bytes(t.as_bytes());
                h.bytes(&[0]);
            }
            for f in &m.faces {
                h.u32(f.polygon.len() as u32);
                for p in &f.polygon {
                    h.f32(p.x);
                    h.f32(p.y);
                    h.f32(p.z);
                }
                h.f32(f.normal.x);
                h.f32(f.normal.y);
                h.f32(f.normal.z);
                h.f32(f.area);
                for c in f.color {
                    h.f32(c);
                }
                h.u32(f.terminal);
            }
            (format!("{:016x}", h.0), m.faces.len())
        }
    }
}

fn cga_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            cga_files(&p, out)
        } else if p.extension().is_some_and(|e| e == "cga") {
            out.push(p)
        }
    }
}

fn hash_all() {
    let mut files: Vec<PathBuf> = Vec::new();
    let mut shipped: Vec<PathBuf> = std::fs::read_dir("rules")
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "cga"))
        .collect();
    shipped.sort();
    files.extend(shipped);
    cga_files(Path::new("tests/cga/public"), &mut files);
    let (mut models, mut faces, mut loaded) = (0usize, 0usize, 0usize);
    for p in &files {
        let Ok(rules) = RuleSet::load(p) else {
            println!("{}: does not load", p.display());
            continue;
        };
        loaded += 1;
        let start = rules.start_shapes()[0];
        let mut line = format!("{}:", p.display());
        let mut sets = vec![rules.default_values()];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(24);
        for _ in 0..20 {
            sets.push(rules.sample_values(&mut rng));
        }
        for (i, v) in sets.iter().enumerate() {
            for seed in 0..5u64 {
                let (h, n) = model_hash(&rules.derive(v, start, seed, &Limits::default()));
                models += 1;
                faces += n;
                line.push_str(&format!(" {i}/{seed}={h}"));
            }
        }
        println!("{line}");
    }
    println!("total: {} files, {loaded} loaded, {models} models, {faces} faces", files.len());
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map(String::as_str).unwrap_or("shipped");
    if what == "hash" {
        hash_all();
    } else if what == "shipped" {
        for name in ["petronas", "skyscraper", "house", "paris"] {
            let p = format!("rules/{name}.cga");
            let Ok(rules) = RuleSet::load(Path::new(&p)) else { continue };
            let v = rules.default_values();
            let s = rules.start_shapes()[0];
            let ms = time(50, || rules.derive(&v, s, 0, &Limits::default()).expect("derive").faces.len());
            println!("{name}: default derive best of 50 = {ms:.3} ms");
        }
    } else {
        for n in [6_250usize, 12_500, 25_000, 50_000] {
            let decls: String = (0..n).map(|i| format!("attr a{i} = {i}\n")).collect();
            let src = format!("{decls}Lot --> extrude(a0 + 1) X\n");
            let rules = RuleSet::parse(&src, "a.cga", Path::new(".")).expect("parse");
            let v = rules.default_values();
            let s = rules.start_shapes()[0];
            let ms = time(5, || rules.derive(&v, s, 0, &Limits::default()).expect("derive").faces.len());
            println!("{n} attributes: derive best of 5 = {ms:.2} ms");
        }
    }
}

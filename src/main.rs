//! The `thumbgal` binary: parses the command line and maps errors to exit codes
//! (2 for bad input, 1 for internal or device failures).

use clap::{Parser, Subcommand};
use thumbgal::cli;

/// Derivation makes and frees millions of small vectors (a piece's polygons, a face's vertices);
/// mimalloc serves them about 13 % faster than the system allocator on a Petronas model
/// (BENCHMARKS.md, "Derivation speed, second step").
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "thumbgal", version, about = "Thumbnail galleries for procedural models, on Vulkan")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Sample a rule set (or a folder of variants) and write its thumbnail gallery.
    Gallery(cli::gallery::GalleryArgs),
    /// Print the attribute vector of a model from one view.
    Attrs(cli::attrs::AttrsArgs),
    /// Find the best view of a model and print the per-view table.
    Bestview(cli::bestview::BestviewArgs),
    /// Time the analysis paths (GPU reductions against the CPU reference).
    Bench(cli::bench::BenchArgs),
    /// List the Vulkan devices thumbgal can use.
    Devices(cli::devices::DevicesArgs),
    /// Derive one model from a rule file: .glb output and statistics.
    Derive(cli::derive::DeriveArgs),
    /// Explore a rule set in the browser: galleries, "more like this", live renders.
    Explore(cli::explore::ExploreArgs),
    /// Measure how the clusters depend on the seed and N, against held-out samples.
    Study(cli::study::StudyArgs),
    /// Compare shape-descriptor sets: class ARI of k-means against an enum parameter, and cost.
    DescriptorStudy(cli::descriptor_study::DescriptorStudyArgs),
}

fn main() {
    let args = Cli::parse();
    if let Err(e) = thumbgal::files::remove_temporaries_on_interrupt() {
        eprintln!("error: cannot handle interrupts: {e}");
        std::process::exit(1);
    }
    let result = match &args.command {
        Command::Gallery(a) => cli::gallery::run(a),
        Command::Attrs(a) => cli::attrs::run(a),
        Command::Bestview(a) => cli::bestview::run(a),
        Command::Derive(a) => cli::derive::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Devices(a) => cli::devices::run(a),
        Command::Explore(a) => cli::explore::run(a),
        Command::Study(a) => cli::study::run(a),
        Command::DescriptorStudy(a) => cli::descriptor_study::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", cli::error_message(&e));
        std::process::exit(cli::exit_code(&e));
    }
    // With --validation (or THUMBGAL_VALIDATION=1) any message of the layer is a failure.
    let messages = thumbgal::gpu::validation_message_count();
    if messages > 0 {
        eprintln!("error: the Vulkan validation layer reported {messages} message(s) (above, prefixed `vulkan:`)");
        std::process::exit(1);
    }
}

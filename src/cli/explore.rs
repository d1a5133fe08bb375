//! `thumbgal explore [RULES.cga | VARIANTS_DIR]`: the explorer web app on one warm engine.
//! Once the engine is open and the default model derives, the first line on stdout is
//! `listening on http://HOST:PORT/`; the first gallery is computed after that, as `thumbgal
//! gallery` computes it, its progress on `/api/events`, and requests for it wait for it.

use std::path::PathBuf;
use std::time::Duration;

use super::gallery::AnalysisArgs;
use super::{bad_input, bad_input_error, DescriptorArgs, GpuArgs};
use crate::explore::routes::{allowed_hosts, router};
use crate::explore::server::{serve, ServerLimits};
use crate::explore::{ExploreError, Explorer};

#[derive(clap::Args, Debug)]
pub struct ExploreArgs {
    /// A rule file (.cga) or a folder of .glb/.gltf variants; fixed for the session.
    #[arg(default_value = "rules/petronas.cga")]
    pub source: PathBuf,
    #[command(flatten)]
    pub analysis: AnalysisArgs,
    #[command(flatten)]
    pub descriptors: DescriptorArgs,
    /// Address to listen on (only this address and `localhost` are accepted as Host).
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Port to listen on; 0 lets the system choose.
    #[arg(long, default_value_t = 8470)]
    pub port: u16,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

fn explore_error(e: ExploreError) -> anyhow::Error {
    if e.is_bad_input() {
        bad_input_error(e)
    } else {
        anyhow::Error::new(e)
    }
}

/// A whole number from the environment variable `name`, if set: the explorer's test knobs
/// (docs/limits.md, "Explorer"), which tests use to reach a timeout without waiting for it.
fn knob(name: &str) -> anyhow::Result<Option<u64>> {
    match std::env::var(name) {
        Err(_) => Ok(None),
        Ok(text) => text
            .trim()
            .parse::<u64>()
            .map(Some)
            .map_err(|_| bad_input(format!("{name}={text}: expected a whole number"))),
    }
}

/// The connection limits, with the header and body timeouts shortened where
/// `THUMBGAL_EXPLORE_HEADER_TIMEOUT_MS` / `THUMBGAL_EXPLORE_BODY_TIMEOUT_MS` say so.
fn server_limits() -> anyhow::Result<ServerLimits> {
    let mut limits = ServerLimits::default();
    if let Some(ms) = knob("THUMBGAL_EXPLORE_HEADER_TIMEOUT_MS")? {
        limits.header_timeout = Duration::from_millis(ms.max(1));
    }
    if let Some(ms) = knob("THUMBGAL_EXPLORE_BODY_TIMEOUT_MS")? {
        limits.body_timeout = Duration::from_millis(ms.max(1));
    }
    Ok(limits)
}

pub fn run(args: &ExploreArgs) -> anyhow::Result<()> {
    if args.analysis.sampling == crate::analysis::sampling::SamplingMode::Adaptive {
        return Err(bad_input(
            "the explorer samples uniformly (its galleries around a sample are drawn around it); --sampling adaptive is for `thumbgal gallery`",
        ));
    }
    let config = args.analysis.config()?;
    let limits = server_limits()?;
    let forced_timeouts = knob("THUMBGAL_EXPLORE_FORCED_TIMEOUTS")?.unwrap_or(0) as usize;
    let source = args.analysis.open_source(&args.source)?;
    let engine = args.gpu.open_with(args.descriptors.descriptors)?;
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind((args.host.as_str(), args.port))
            .await
            .map_err(|e| bad_input(format!("cannot listen on {}:{}: {e}", args.host, args.port)))?;
        let address = listener.local_addr()?;
        let explorer = Explorer::start(engine, source, config, args.analysis.samples as usize, forced_timeouts)
            .map_err(explore_error)?;
        let host = if address.is_ipv6() { format!("[{}]", address.ip()) } else { address.ip().to_string() };
        println!("listening on http://{host}:{}/", address.port());
        let app = router(explorer, allowed_hosts(&args.host, address.port()), limits.body_timeout);
        serve(listener, app, &limits).await;
        Ok(())
    })
}

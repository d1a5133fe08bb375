//! `thumbgal devices [--names]`: the Vulkan devices thumbgal can run on.

use crate::gpu::GpuContext;

#[derive(clap::Args, Debug)]
pub struct DevicesArgs {
    /// Print only the device names, one per line (for scripts/profile's --device).
    #[arg(long)]
    pub names: bool,
}

pub fn run(args: &DevicesArgs) -> anyhow::Result<()> {
    for (name, kind) in GpuContext::list_devices()? {
        if args.names {
            println!("{name}");
        } else {
            println!("{name} ({kind})");
        }
    }
    Ok(())
}

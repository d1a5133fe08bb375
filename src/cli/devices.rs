//! `thumbgal devices [--names]`: the Vulkan devices thumbgal can run on.

use crate::gpu::GpuContext;

#[derive(clap::Args, Debug)]
pub struct DevicesArgs {
    /// Print only the device names, one per line (for scripts/profile's --device).
    #[arg(long)]
    pub names: bool,
}

/// Lists every device the loader reports; a device thumbgal cannot use is marked with what it
/// lacks (and left out with `--names`, whose output feeds `--device`).
pub fn run(args: &DevicesArgs) -> anyhow::Result<()> {
    for d in GpuContext::list_devices()? {
        match (args.names, d.missing.is_empty()) {
            (true, true) => println!("{}", d.name),
            (true, false) => {}
            (false, true) => println!("{} ({})", d.name, d.kind),
            (false, false) => println!("{} ({}): passed over, lacks {}", d.name, d.kind, d.missing.join(", ")),
        }
    }
    Ok(())
}

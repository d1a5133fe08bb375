//! The `thumbgal` command line: one module per subcommand, each with its clap `Args` and a `run`.
//!
//! Commands return `anyhow::Result`; an error whose chain holds a [`BadInput`] is the user's
//! (exit code 2), anything else is internal or a device failure (exit code 1).

use std::fmt::Display;

/// Marks an error as caused by user input (rule files, glTF files, flags): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Wraps any displayable error as bad input.
pub fn bad_input(e: impl Display) -> anyhow::Error {
    anyhow::Error::new(BadInput(e.to_string()))
}

/// The exit code for an error returned by a command.
pub fn exit_code(e: &anyhow::Error) -> i32 {
    if e.chain().any(|c| c.is::<BadInput>()) {
        2
    } else {
        1
    }
}

pub mod attrs;
pub mod bench;
pub mod bestview;
pub mod derive;
pub mod gallery;

use std::path::Path;
use std::sync::Arc;

use crate::grammar::{Limits, RuleSet};
use crate::gpu::{AttributeEngine, DeviceSelector, EngineConfig, GpuContext, GpuError, GpuOptions};
use crate::model::Model;

/// Device flags shared by every command that uses the GPU.
#[derive(clap::Args, Debug, Clone)]
pub struct GpuArgs {
    /// Vulkan device: a name substring, `discrete`, `integrated`, `cpu` or `auto`
    /// (default: discrete, then integrated, then lavapipe).
    #[arg(long, default_value = "auto")]
    pub device: DeviceSelector,
    /// Turn on the Khronos validation layer (also with THUMBGAL_VALIDATION=1).
    #[arg(long)]
    pub validation: bool,
}

impl GpuArgs {
    pub fn open(&self) -> anyhow::Result<AttributeEngine> {
        let validation = self.validation || std::env::var_os("THUMBGAL_VALIDATION").is_some_and(|v| v != "0");
        let ctx = GpuContext::new(&GpuOptions { device: self.device.clone(), validation }).map_err(|e| match e {
            GpuError::DeviceNotFound { .. } => bad_input(e),
            other => anyhow::Error::new(other),
        })?;
        Ok(AttributeEngine::new(Arc::new(ctx), EngineConfig::default())?)
    }
}

/// Loads a model named on the command line: a .glb or .gltf file, or the default model of a
/// .cga rule file. Every failure is bad input.
pub fn load_model(path: &Path) -> anyhow::Result<Model> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let model = match ext.as_deref() {
        Some("glb" | "gltf") => crate::model::gltf::load(path).map_err(bad_input)?,
        Some("cga") => {
            let rules = RuleSet::load(path).map_err(bad_input)?;
            let start = *rules.start_shapes().first().ok_or_else(|| bad_input(format!("{}: no start shape", path.display())))?;
            rules.derive(&rules.default_values(), start, 0, &Limits::default()).map_err(bad_input)?
        }
        _ => return Err(bad_input(format!("{}: expected a .glb, .gltf or .cga file", path.display()))),
    };
    model.validate().map_err(|e| bad_input(format!("{}: {e}", path.display())))?;
    Ok(model)
}

//! `maple export runs/R --onnx policy.onnx`: the run's deterministic policy as an ONNX model
//! (`maple_train::export`; for MAPLE one stateful step: `observation`, `prev_action`, `hidden`
//! → `action`, `next_hidden`, `context`), written atomically; prints its inputs, outputs and
//! metadata.

use std::path::PathBuf;

use anyhow::{Context, Result};
use maple_train::export::policy_onnx;
use maple_train::run::RunInfo;

/// Arguments of `maple export`.
#[derive(clap::Args, Clone, Debug)]
pub struct ExportArgs {
    /// The run directory (written by `maple train`).
    pub run: PathBuf,
    /// Where to write the ONNX model.
    #[arg(long)]
    pub onnx: PathBuf,
}

/// Runs `maple export`.
pub fn run(a: &ExportArgs) -> Result<()> {
    let info = RunInfo::read(&a.run)?;
    let agent = info.load_agent()?;
    let export = policy_onnx(&info, &agent)?;
    maple_core::atomic_write(&a.onnx, &export.model)
        .with_context(|| format!("writing {}", a.onnx.display()))?;
    println!("wrote {} ({} bytes)", a.onnx.display(), export.model.len());
    for (k, v) in &export.metadata {
        println!("  {k}: {v}");
    }
    Ok(())
}

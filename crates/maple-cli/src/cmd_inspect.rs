//! `maple inspect PATH`: what a dataset holds — format, sizes, dims and dtypes, episodes,
//! returns and the D4RL-normalised score of the behaviour data, flag and NaN/inf counts,
//! per-dimension ranges. `--json` prints the same report as JSON for machines.

use std::io::Write;
use std::path::PathBuf;

/// Arguments of `maple inspect`.
#[derive(clap::Args, Debug)]
pub struct InspectArgs {
    /// A D4RL HDF5 file, a Minari dataset folder (or its `data/main_data.hdf5`), or an `.npz`
    /// archive with D4RL key names.
    pub path: PathBuf,
    /// Print the report as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `maple inspect`. The error (a `maple_data::DataError`) already names the file, the
/// key and what was expected versus found.
pub fn run(args: &InspectArgs) -> anyhow::Result<()> {
    let report = maple_data::inspect(&args.path)?;
    let text = if args.json { serde_json::to_string_pretty(&report)? } else { report.to_string() };
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        // `maple inspect X | head` closes the pipe early: not an error.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

//! `maple dynamics fit --dataset D --models 20 --elites 14 --out runs/R`: fits MAPLE's dynamics
//! ensemble (official constants, `maple_dynamics::DynamicsConfig`) on a dataset's
//! `qlearning_dataset` transitions after MAPLE's segmentation (terminal rows learn Δs = 0, as in
//! the official code), and writes `runs/R/dynamics/{ensemble.safetensors, fit_report.json,
//! config.json}`. Run again with the same dataset and settings, it loads the ensemble instead
//! of refitting. The fit is resumable: its state goes to `runs/R/dynamics/fit_state/` every
//! `--checkpoint-every` epochs, and a fit cut off (the process ended) continues from there when
//! run again with the same settings ("resuming from epoch E").

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use maple_data::{NextObsView, ReadOptions, SegmentOptions, read_dataset, segment};
use maple_dynamics::{
    DEFAULT_CHECKPOINT_EVERY, DynamicsConfig, EpochLog, FitObserver, FitStart, default_elites,
    fit_or_load_with,
};

/// Arguments of `maple dynamics`.
#[derive(clap::Args, Debug)]
pub struct DynamicsArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: DynamicsCommand,
}

/// `maple dynamics` subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum DynamicsCommand {
    /// Fit the probabilistic ensemble (or load it when already fitted for this data and config).
    Fit(FitArgs),
}

/// Arguments of `maple dynamics fit`.
#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// A D4RL HDF5 file, a Minari dataset folder or an `.npz` archive with D4RL key names.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Ensemble members K (official: 20; MAPLE-200: 200).
    #[arg(long, default_value_t = 20)]
    pub models: usize,
    /// Elites kept for rollouts (default: int(K/7·5), 14 for K = 20).
    #[arg(long)]
    pub elites: Option<usize>,
    /// The run directory; the ensemble goes to OUT/dynamics/.
    #[arg(long)]
    pub out: PathBuf,
    /// Cap on training epochs (default: until early stopping).
    #[arg(long)]
    pub max_epochs: Option<usize>,
    /// Cap on fitting wall time in seconds, checked after each epoch.
    #[arg(long)]
    pub max_wall_secs: Option<f64>,
    /// Exact holdout rows (default: min(0.2·N, 1000), the reference rule).
    #[arg(long)]
    pub holdout: Option<usize>,
    /// Seed of the fit (official runs: 88).
    #[arg(long, default_value_t = 88)]
    pub seed: u64,
    /// Drop transitions holding NaN/inf (counted in the report) instead of failing.
    #[arg(long)]
    pub drop_nonfinite: bool,
    /// MOPO's improvement test (best − current)/best > 0.01 instead of the official > 0.
    #[arg(long)]
    pub mopo_threshold: bool,
    /// Write the resumable fit state (OUT/dynamics/fit_state/) every N epochs; 0 = off (no
    /// state written or resumed from). The state is removed once the ensemble is written.
    #[arg(long, default_value_t = DEFAULT_CHECKPOINT_EVERY)]
    pub checkpoint_every: usize,
    /// No progress bar (e.g. in logs).
    #[arg(long)]
    pub quiet: bool,
}

/// A per-epoch progress bar: steps of the current epoch with ETA, and the previous epoch's
/// mean training loss, best / mean holdout MSE and epochs without improvement.
struct Bar {
    bar: ProgressBar,
    max_epochs: Option<usize>,
    quiet: bool,
}

impl Bar {
    /// A line above the bar; plain stderr when the bar is hidden (not a terminal), so logs
    /// still get the per-epoch lines.
    fn line(&self, text: String) {
        if self.quiet {
            return;
        }
        if self.bar.is_hidden() {
            eprintln!("{text}");
        } else {
            self.bar.println(text);
        }
    }
}

impl FitObserver for Bar {
    fn on_start(&mut self, info: &FitStart) {
        self.bar.set_length(info.steps_per_epoch as u64);
        self.max_epochs = info.max_epochs;
        self.line(format!(
            "fitting: {} training rows, {} holdout rows, {} steps per epoch",
            info.train_rows, info.holdout_rows, info.steps_per_epoch
        ));
    }
    fn on_resume(&mut self, epochs_done: usize) {
        // Said even when quiet: it explains why fewer epochs run.
        let text = format!("resuming from epoch {} ({epochs_done} epochs done)", epochs_done + 1);
        if self.bar.is_hidden() {
            println!("{text}");
        } else {
            self.bar.println(text);
        }
        self.bar.set_message(format!("epoch {}", epochs_done + 1));
    }
    fn on_step(&mut self, _epoch: usize, _step: usize) -> bool {
        self.bar.inc(1);
        true
    }
    fn on_epoch(&mut self, log: &EpochLog) {
        let k = log.holdout_mse.len().max(1) as f32;
        let best = log.holdout_mse.iter().copied().fold(f32::INFINITY, f32::min);
        let mean = log.holdout_mse.iter().sum::<f32>() / k;
        let train = log.train_loss.iter().sum::<f32>() / k;
        let cap = self.max_epochs.map_or(String::new(), |m| format!("/{m}"));
        self.line(format!(
            "epoch {}{cap}: train loss {train:.4}, holdout MSE best {best:.5} mean {mean:.5}, \
             {} improved, {} epochs without improvement, {:.1} s",
            log.epoch + 1,
            log.improved,
            log.epochs_since_update,
            log.secs
        ));
        self.bar.set_message(format!("epoch {} holdout MSE {best:.5}", log.epoch + 2));
        self.bar.reset();
    }
}

/// Runs `maple dynamics`.
pub fn run(args: &DynamicsArgs) -> Result<()> {
    match &args.command {
        DynamicsCommand::Fit(a) => fit(a),
    }
}

fn fit(a: &FitArgs) -> Result<()> {
    let cfg = DynamicsConfig {
        members: a.models,
        elites: a.elites.unwrap_or_else(|| default_elites(a.models)),
        max_epochs: a.max_epochs,
        max_wall_secs: a.max_wall_secs,
        holdout_rows: a.holdout,
        seed: a.seed,
        drop_nonfinite: a.drop_nonfinite,
        improvement_threshold: if a.mopo_threshold { 0.01 } else { 0.0 },
        ..DynamicsConfig::default()
    };
    cfg.validate()?;
    let opts = ReadOptions { allow_non_finite: a.drop_nonfinite, ..ReadOptions::default() };
    let data = read_dataset(&a.dataset, &opts)
        .with_context(|| format!("reading {}", a.dataset.display()))?;
    let t = data.transitions(NextObsView::QLearning)?;
    let t = segment(t, SegmentOptions::reference()).transitions;
    let label = std::fs::canonicalize(&a.dataset).unwrap_or_else(|_| a.dataset.clone());
    let dir = a.out.join("dynamics");
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(1) };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg} [{elapsed_precise}] {wide_bar} {pos}/{len} steps ({per_sec}, epoch ETA {eta})",
        )
        .context("progress template")?,
    );
    bar.set_message("epoch 1");
    bar.enable_steady_tick(Duration::from_millis(200));
    let mut obs = Bar { bar, max_epochs: None, quiet: a.quiet };
    let label = label.to_string_lossy();
    let out = fit_or_load_with(&dir, &t, &label, &cfg, &mut obs, a.checkpoint_every)
        .with_context(|| format!("fitting the dynamics ensemble into {}", dir.display()))?;
    obs.bar.finish_and_clear();
    if let Some(why) = &out.not_reused {
        println!("existing ensemble not reused: {why}");
    }
    let verb = if out.loaded { "loaded" } else { "fitted" };
    println!(
        "{verb} {} members ({} transitions, dataset fingerprint {}) -> {}",
        out.ensemble.members(),
        t.len(),
        out.fingerprint,
        out.path.display()
    );
    if let Some(r) = &out.report {
        let mse: Vec<String> =
            r.elites.iter().map(|&e| format!("{e}:{:.5}", r.final_holdout_mse[e])).collect();
        println!(
            "{} epochs, {} steps, {:.1} s, stop: {:?}; dropped {} non-finite rows",
            r.epochs, r.steps, r.wall_secs, r.stop, r.dropped_nonfinite
        );
        println!("elites (member:holdout MSE): {}", mse.join(" "));
    }
    Ok(())
}

#[cfg(test)]
mod tests;

//! `maple train --algo maple|mopo|mopo-loose|sac-offline --dataset D --env hopper --out runs/R`
//! and `maple train --resume runs/R`. Reads the dataset (`qlearning_dataset` view, MAPLE's
//! segmentation), fits the dynamics ensemble into `runs/R/dynamics/` (or reuses it when it was
//! fitted on the same data and settings; `sac-offline` needs none), then runs the shared run
//! driver `maple_train::run::train`, which writes `config.toml`, `meta.json`, `metrics.csv`
//! and `checkpoints/` into `runs/R`. With `--resume`, every setting comes from
//! `runs/R/config.toml` (other flags are refused) and training continues from the newest
//! checkpoint in `runs/R/checkpoints/`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use maple_dynamics::DynamicsConfig;
use maple_env::Task;
use maple_train::config::{self, Algo, LoopFlags};
use maple_train::config::{DatasetKind, Preset, Scale};
use maple_train::offline::spec::TrainSpec;
// The library's request builders, also used by `maple quickstart` through this module.
pub use maple_train::offline::spec::{dynamics_config, run_request as request};
use maple_train::offline::{OfflineObserver, Outcome, TrainOptions, train_into};
use maple_train::run::identity::{self as run_id, RunRequest};
use maple_train::run::{Control, EpochMetrics, Observer, ResolvedConfig, Status};
use maple_train::store::EnsembleStore;

/// `--algo`'s parser: the library's algorithm names ([`Algo::ALL`]), each with its summary
/// in `--help`.
fn algo_parser() -> impl clap::builder::TypedValueParser<Value = Algo> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    let values = Algo::ALL.map(|a| PossibleValue::new(a.name()).help(a.summary()));
    PossibleValuesParser::new(values).map(|name| Algo::from_name(&name).expect("a listed name"))
}

/// The constants' source.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PresetArg {
    /// The paper's appendix (penalty clip 40, one model per trajectory).
    Paper,
    /// The official code (clip 20, a fresh elite per step).
    Official,
}

/// Arguments of `maple train`.
#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// The algorithm.
    #[arg(long, value_parser = algo_parser(), default_value = "maple", conflicts_with = "resume")]
    pub algo: Algo,
    /// A D4RL HDF5 file, a Minari dataset folder or an `.npz` archive with D4RL key names.
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub dataset: Option<PathBuf>,
    /// The task: hopper, halfcheetah or walker2d.
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub env: Option<String>,
    /// The preset.
    #[arg(long, value_enum, default_value = "paper", conflicts_with = "resume")]
    pub preset: PresetArg,
    /// Start from the reduced budget: 2 epochs × 50 updates, 1000 rollouts, small networks, and
    /// an ensemble of 5 members fitted for at most 8 epochs (unless --models /
    /// --dynamics-max-epochs say otherwise).
    #[arg(long, conflicts_with = "resume")]
    pub reduced: bool,
    /// Epochs (preset: 1000).
    #[arg(long, conflicts_with = "resume")]
    pub epochs: Option<usize>,
    /// SAC updates per epoch (preset: 1000).
    #[arg(long, conflicts_with = "resume")]
    pub updates: Option<usize>,
    /// Model rollouts per epoch (preset: 50,000).
    #[arg(long, conflicts_with = "resume")]
    pub rollout_batch: Option<usize>,
    /// Evaluation episodes per epoch (preset: 10; 0 = none).
    #[arg(long, conflicts_with = "resume")]
    pub eval_episodes: Option<usize>,
    /// Evaluate after every N epochs and after the last (default 1).
    #[arg(long, conflicts_with = "resume")]
    pub eval_every: Option<usize>,
    /// Write a resume checkpoint every N epochs (default 10; 0 = only after the last).
    #[arg(long, conflicts_with = "resume")]
    pub checkpoint_every: Option<usize>,
    /// Ensemble members K (default: MAPLE's 20; MOPO's 7 with --algo mopo; 5 with --reduced).
    #[arg(long, conflicts_with = "resume")]
    pub models: Option<usize>,
    /// MAPLE-200: 200 members (142 elites) and the MAPLE-200 rows of the per-task table
    /// (H = 20, hopper λ = 1.0, ...).
    #[arg(long, conflicts_with = "resume")]
    pub maple_200: bool,
    /// The dataset kind picking the per-task row of MOPO's and MAPLE's tables (random,
    /// medium, medium-replay, medium-expert); default: read from the dataset's file name.
    #[arg(long, conflicts_with = "resume")]
    pub kind: Option<String>,
    /// Cap on the dynamics fit's epochs (default: until early stopping; 8 with --reduced).
    #[arg(long, conflicts_with = "resume")]
    pub dynamics_max_epochs: Option<usize>,
    /// Seed of the run (and of the dynamics fit unless `--dynamics-seed` is given).
    #[arg(long, default_value_t = 88, conflicts_with = "resume")]
    pub seed: u64,
    /// Seed of the dynamics fit (default: `--seed`). Giving several runs the same value lets
    /// them share one fitted ensemble (copy its `dynamics/` folder into each run directory).
    #[arg(long, conflicts_with = "resume")]
    pub dynamics_seed: Option<u64>,
    /// The run directory (default `runs/<algo>-<dataset>-s<seed>-<hash of the settings>`). A
    /// directory holding the same run is resumed (or reported finished); one holding a
    /// different run is refused, never overwritten.
    #[arg(long, conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// A TOML file of loop settings (any keys of the `[settings]` table that `config.toml`
    /// shows, e.g. `eval_max_steps = 1000`), applied after the preset and `--reduced` and
    /// before the flags above.
    #[arg(long, conflicts_with = "resume")]
    pub config: Option<PathBuf>,
    /// `key=value` for one loop setting (a key of the `[settings]` table, dotted for nested
    /// tables; the value in TOML syntax), applied last. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE", conflicts_with = "resume")]
    pub set: Vec<String>,
    /// Continue the run in this directory from its newest checkpoint; every setting comes
    /// from its `config.toml`.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Stop, with a checkpoint, once this many epochs are done. Not a setting of the run (its
    /// identity and `config.toml` do not change): the same command with a larger value, or
    /// without it, continues the run. For budget stages of long campaigns.
    #[arg(long)]
    pub until_epoch: Option<usize>,
    /// Share fitted ensembles through this folder: a run whose data and `[dynamics]` settings
    /// match an ensemble there uses it (linked into its `dynamics/`) instead of fitting its own;
    /// another process fitting the same one is waited for. Not a setting of the run. `maple
    /// sweep` gives every run of a sweep `<sweep dir>/.sweep/ensembles`.
    #[arg(long, value_name = "DIR")]
    pub ensemble_store: Option<PathBuf>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

#[cfg(test)]
impl TrainArgs {
    /// `--resume dir` with every other flag at its default.
    fn resume(dir: PathBuf, quiet: bool) -> Self {
        TrainArgs {
            algo: Algo::Maple,
            dataset: None,
            env: None,
            preset: PresetArg::Paper,
            reduced: false,
            epochs: None,
            updates: None,
            rollout_batch: None,
            eval_episodes: None,
            eval_every: None,
            checkpoint_every: None,
            models: None,
            maple_200: false,
            kind: None,
            dynamics_max_epochs: None,
            seed: 88,
            dynamics_seed: None,
            out: None,
            config: None,
            set: Vec::new(),
            resume: Some(dir),
            until_epoch: None,
            ensemble_store: None,
            quiet,
        }
    }
}

/// The per-epoch progress: a bar on a terminal, one line per epoch otherwise, nothing with
/// `--quiet`.
struct Progress {
    quiet: bool,
    /// The run directory (named when the run resumes).
    out: PathBuf,
    bar: Option<ProgressBar>,
    t0: Instant,
    start: usize,
    last_updates: Option<u64>,
    /// The behaviour data's normalised score, to say when the policy is below it.
    data_score: Option<f64>,
}

impl Progress {
    fn new(quiet: bool, out: &Path, data_score: Option<f64>) -> Self {
        Progress {
            quiet,
            out: out.to_path_buf(),
            bar: None,
            t0: Instant::now(),
            start: 0,
            last_updates: None,
            data_score,
        }
    }

    /// Clears the bar, if any (the run ended or stopped).
    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }

    /// The per-epoch line: epoch/total, updates/s, rollout seconds, score, ETA.
    fn line(&mut self, m: &EpochMetrics, epochs: usize) -> String {
        let done = m.epoch + 1;
        let elapsed = self.t0.elapsed().as_secs_f64();
        let per_epoch = elapsed / (done - self.start).max(1) as f64;
        let eta = per_epoch * (epochs - done) as f64;
        // This epoch's updates over its update phase (after a resume the first epoch's count
        // is the run's average, the driver runs the same number every epoch).
        let n = match self.last_updates.replace(m.updates) {
            Some(prev) => (m.updates - prev) as f64,
            None => m.updates as f64 / done as f64,
        };
        let ups = n / m.update_secs.max(1e-9);
        let versus_data = match self.data_score {
            Some(d) if m.eval_normalized_score <= d => {
                format!(" (below the data's {d:.1}: more epochs or updates, not --reduced)")
            }
            Some(d) if m.eval_normalized_score.is_finite() => format!(" (data {d:.1})"),
            _ => String::new(),
        };
        format!(
            "epoch {done}/{epochs}: {ups:.1} updates/s, rollouts {:.1} s (mean length {:.2}, \
             penalty {:.3}), q1 {:.2}, alpha {:.3}, eval return {:.1}, score {:.1}{versus_data}; \
             {:.1} s/epoch, ETA {}",
            m.rollout_secs,
            m.rollout.valid_steps as f64 / m.rollout.rows.max(1) as f64,
            m.rollout.penalty_mean,
            m.train.q1_mean,
            m.train.alpha,
            m.eval_return_mean,
            m.eval_normalized_score,
            m.epoch_secs,
            hms(eta)
        )
    }
}

/// One line per fit epoch: the epoch, the members' mean holdout MSE, how many improved, the
/// early-stopping count and the epoch's seconds.
pub fn fit_epoch_line(log: &maple_dynamics::EpochLog) -> String {
    let n = log.holdout_mse.len().max(1);
    let mse = log.holdout_mse.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
    format!(
        "dynamics: fit epoch {}: holdout MSE {mse:.4} (mean of {n}), {} improved, {} epochs \
         without improvement, {:.1} s",
        log.epoch + 1,
        log.improved,
        log.epochs_since_update,
        log.secs
    )
}

fn hms(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

impl Observer for Progress {
    fn on_start(&mut self, start_epoch: usize, epochs: usize) {
        // From the first epoch on, SIGTERM / SIGUSR1 / Ctrl-C stop after the epoch with a
        // checkpoint (before it, during the ensemble fit, they end the process as usual).
        crate::signals::install();
        self.t0 = Instant::now();
        self.start = start_epoch;
        if self.quiet || !std::io::stderr().is_terminal() {
            return;
        }
        let bar = ProgressBar::new(epochs as u64);
        if let Ok(style) = ProgressStyle::with_template("{wide_bar} {pos}/{len} epochs {msg}") {
            bar.set_style(style);
        }
        bar.set_position(start_epoch as u64);
        self.bar = Some(bar);
    }

    fn on_epoch(&mut self, m: &EpochMetrics, epochs: usize) -> Control {
        let control = match crate::signals::requested() {
            Some(_) => Control::Stop,
            None => Control::Continue,
        };
        if self.quiet {
            return control;
        }
        let line = self.line(m, epochs);
        match &self.bar {
            Some(bar) => {
                bar.set_position((m.epoch + 1) as u64);
                bar.set_message(line.split_once(": ").map(|x| x.1.to_string()).unwrap_or_default());
                if m.epoch + 1 == epochs {
                    bar.finish_and_clear();
                }
            }
            None => eprintln!("{line}"),
        }
        control
    }
}

impl OfflineObserver for Progress {
    fn on_resume(&mut self, epochs_done: usize, epochs: usize) {
        eprintln!(
            "{} holds this run ({epochs_done} of {epochs} epochs done): resuming it",
            self.out.display()
        );
    }

    fn on_dynamics_start(&mut self, cfg: &DynamicsConfig, dir: &Path) {
        if !self.quiet {
            eprintln!(
                "dynamics: fitting or loading {} members into {}",
                cfg.members,
                dir.display()
            );
        }
    }

    fn on_dynamics_epoch(&mut self, log: &maple_dynamics::EpochLog) {
        if !self.quiet {
            eprintln!("{}", fit_epoch_line(log));
        }
    }

    fn on_dynamics_done(&mut self, f: &maple_dynamics::FitOutcome) {
        if !self.quiet {
            let verb = if f.loaded { "loaded" } else { "fitted" };
            eprintln!("dynamics: {verb} {}", f.path.display());
        }
    }

    fn on_store_wait(&mut self, entry: &Path, holder: &str) {
        if !self.quiet {
            eprintln!("dynamics: {} is being fitted by {holder}; waiting for it", entry.display());
        }
    }
}

/// The dataset kind for MOPO's table: `--kind`, else the file name.
pub fn dataset_kind(a: &TrainArgs) -> Result<DatasetKind> {
    match &a.kind {
        Some(k) => DatasetKind::parse(k).with_context(|| {
            format!("unknown --kind {k:?}: expected random, medium, medium-replay or medium-expert")
        }),
        None => {
            let d = a.dataset.clone().unwrap_or_default();
            DatasetKind::from_file_name(&d).with_context(|| {
                format!(
                    "--algo {} needs its per-task row, but the kind of {} is not recognised \
                     from its name (random, medium, medium-replay/mixed, medium-expert): pass \
                     --kind",
                    a.algo.name(),
                    d.display()
                )
            })
        }
    }
}

/// MAPLE (20 members) or MAPLE-200.
fn scale(a: &TrainArgs) -> Scale {
    if a.maple_200 { Scale::Maple200 } else { Scale::Maple20 }
}

/// The flags of `a` for `task` as the library's [`TrainSpec`]: the kind, `--config`'s file and
/// the `--set` assignments read and checked here (with messages naming the flags).
pub fn spec(a: &TrainArgs, task: Task) -> Result<TrainSpec> {
    let preset = match a.preset {
        PresetArg::Paper => Preset::Paper,
        PresetArg::Official => Preset::Official,
    };
    // The kind picks the per-task rows: MAPLE's table needs it only for halfcheetah (a name
    // it does not recognise is then left to the table's error), MOPO's always.
    let kind = match a.algo {
        algo if algo.needs_kind() => Some(dataset_kind(a)?),
        _ => match &a.kind {
            Some(k) => Some(DatasetKind::parse(k).with_context(|| {
                format!(
                    "unknown --kind {k:?}: expected random, medium, medium-replay or medium-expert"
                )
            })?),
            None => None, // the spec reads it from the dataset's file name
        },
    };
    let file = match &a.config {
        None => Vec::new(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading --config {}", path.display()))?;
            config::settings_from_toml(&text)
                .with_context(|| format!("parsing --config {}", path.display()))?
        }
    };
    let overrides = a
        .set
        .iter()
        .map(|kv| config::setting_from_assignment(kv))
        .collect::<Result<Vec<_>, _>>()
        .context("--set")?;
    Ok(TrainSpec {
        algo: a.algo,
        task,
        dataset: a.dataset.clone().unwrap_or_default(),
        preset,
        scale: scale(a),
        kind,
        reduced: a.reduced,
        file,
        flags: LoopFlags {
            epochs: a.epochs,
            updates: a.updates,
            rollout_batch: a.rollout_batch,
            eval_episodes: a.eval_episodes,
            eval_every: a.eval_every,
            checkpoint_every: a.checkpoint_every,
        },
        models: a.models,
        dynamics_max_epochs: a.dynamics_max_epochs,
        seed: a.seed,
        dynamics_seed: a.dynamics_seed,
        overrides,
    })
}

/// The resolved loop config of `a`: the flags as a [`TrainSpec`] resolved by the library
/// ([`config::resolve_loop`]: preset → task row → `--reduced` → `--config` → flags →
/// `--seed` → `--set`).
#[cfg(test)]
fn config(a: &TrainArgs, task: Task) -> Result<maple_train::config::RunConfig> {
    Ok(spec(a, task)?.resolve()?)
}

/// What one invocation trains: the run's identity (from the flags, or from `--resume`'s
/// `config.toml`) and its directory.
pub struct Plan {
    request: RunRequest,
    out: PathBuf,
}

impl Plan {
    /// The plan of `request` into `out` (inspected when it trains: [`train_into`]).
    pub fn new(request: RunRequest, out: PathBuf) -> Plan {
        Plan { request, out }
    }

    /// The run's identity ([`RunRequest`]) this plan trains.
    #[cfg_attr(not(test), allow(dead_code))]
    pub fn request(&self) -> &RunRequest {
        &self.request
    }
}

/// The plan of `maple train`'s arguments.
pub fn plan_of(a: &TrainArgs) -> Result<Plan> {
    if let Some(dir) = &a.resume {
        let path = dir.join(maple_train::run::dir::CONFIG_FILE);
        let r = ResolvedConfig::read(dir).context("--resume")?;
        if r.algo.uses_model() && r.dynamics.is_none() {
            bail!("--resume: {} records no [dynamics] settings", path.display());
        }
        return Ok(Plan::new(r.request(), dir.clone()));
    }
    let r = request_of(a)?;
    let out = a.out.clone().unwrap_or_else(|| default_out(&r));
    Ok(Plan::new(r, out))
}

/// The run identity `maple train`'s flags (without `--resume`) ask for ([`TrainSpec::request`]).
pub fn request_of(a: &TrainArgs) -> Result<RunRequest> {
    let env = a.env.as_deref().context("--env is required")?;
    let Some(task) = Task::parse(env) else {
        bail!("unknown --env {env:?}: expected hopper, halfcheetah or walker2d");
    };
    a.dataset.as_ref().context("--dataset is required")?;
    Ok(spec(a, task)?.request()?)
}

/// `runs/<run id>` for a request ([`run_id::run_id`]).
pub fn default_out(request: &RunRequest) -> PathBuf {
    PathBuf::from("runs").join(run_id::run_id(request))
}

/// Runs `maple train`; a run stopped by a signal exits with status `128 + signal` after its
/// checkpoint ([`crate::signals`]).
pub fn run(a: &TrainArgs) -> Result<()> {
    let p = plan_of(a)?;
    let opts = TrainOptions {
        until_epoch: a.until_epoch,
        ensemble_store: a.ensemble_store.clone().map(EnsembleStore::new),
    };
    execute(&p, a.quiet, &opts)?;
    exit_if_signalled(&p.out);
    Ok(())
}

/// After a run stopped by a signal (with its checkpoint): says how to continue and exits with
/// status `128 + signal`; returns otherwise.
pub fn exit_if_signalled(out: &Path) {
    if let Some(sig) = crate::signals::requested() {
        eprintln!(
            "stopped by {} with a checkpoint; the same command (or `maple train --resume {}`) \
             continues the run",
            crate::signals::name(sig),
            out.display()
        );
        std::process::exit(128 + sig);
    }
}

/// Trains `p` through the library ([`train_into`]) with `opts`, with a progress bar unless
/// `quiet`.
pub fn execute(p: &Plan, quiet: bool, opts: &TrainOptions) -> Result<()> {
    let until_epoch = opts.until_epoch;
    let out = p.out.display();
    let epochs = p.request.settings.schedule.epochs;
    // The data's own level for the progress line (read only when it is shown).
    let data_score = (!quiet)
        .then(|| {
            let report = maple_data::inspect(&p.request.dataset).ok()?;
            report.normalized_score.map(|n| n.score.mean)
        })
        .flatten();
    let mut progress = Progress::new(quiet, &p.out, data_score);
    let outcome = train_into(&p.request, &p.out, opts, &mut progress);
    progress.finish();
    let o = match outcome? {
        Outcome::AlreadyFinished { epochs_done } => {
            println!(
                "{out} already holds this run, finished ({epochs_done} epochs); nothing to train \
                 (`maple eval {out}` evaluates it; another --out trains it again)"
            );
            return Ok(());
        }
        Outcome::AlreadyAt { epochs_done } => {
            let u = until_epoch.unwrap_or(epochs_done);
            println!(
                "{out} holds this run with {epochs_done} of {epochs} epochs done \
                 (--until-epoch {u}); nothing to train"
            );
            return Ok(());
        }
        Outcome::Trained(o) => o,
    };
    let verb = if o.status == Status::Finished { "trained" } else { "stopped after" };
    match o.epochs.last() {
        Some(m) => println!(
            "{verb} {} of {epochs} epochs ({} updates): last eval return {:.1}, normalised \
             score {:.1} -> {out}",
            o.epochs_done, m.updates, m.eval_return_mean, m.eval_normalized_score,
        ),
        None => println!("{verb} {} of {epochs} epochs -> {out}", o.epochs_done),
    }
    Ok(())
}

/// `maple train`'s arguments parsed from `argv` (what follows `maple train`), exactly as the
/// command line would give them (for tests that build a run as a user would).
#[cfg(test)]
pub(crate) fn parse_train_args(argv: &[String]) -> Result<TrainArgs> {
    use clap::Parser;
    #[derive(Parser)]
    #[command(name = "maple")]
    struct TrainCli {
        #[command(flatten)]
        args: TrainArgs,
    }
    let all = std::iter::once("maple".to_string()).chain(argv.iter().cloned());
    let cli = TrainCli::try_parse_from(all)
        .with_context(|| format!("parsing `maple {}`", argv.join(" ")))?;
    Ok(cli.args)
}

#[cfg(test)]
mod tests;

//! `maple collect`: behaviour datasets for the MuJoCo tasks in D4RL's layout and by D4RL's
//! protocol (`docs/DATASETS.md`, "Collected datasets"):
//!
//! | `--kind` | behaviour |
//! |---|---|
//! | `random` | a randomly initialised SAC actor (sampled actions) |
//! | `medium` | a SAC policy trained online until its deterministic evaluation first reaches `--medium-return` (default: one third of D4RL's expert reference score) |
//! | `expert` | the best-evaluated snapshot of a SAC run of `--train-steps` (not its last iterate) |
//! | `medium-replay` | every transition SAC collected while training up to the medium policy |
//! | `medium-expert` | `--steps` of medium followed by `--steps` of expert |
//!
//! `--policy CKPT` (and `--expert-policy CKPT` for medium-expert) skip training and roll out the
//! given checkpoints. Trained behaviour policies and the learning curve are saved beside the
//! data, in `<out stem>.policies/` (`medium`, `best` and `final.safetensors`, `curve.csv`).
//! Training checkpoints its whole state into `<out stem>.policies/train/` every
//! `--checkpoint-every` steps: the same command after a kill continues from there to the same
//! bits as an uninterrupted run. Everything is deterministic for `--seed` and `--threads`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use maple_agents::sac::Sac;
use maple_core::Rng;
use maple_data::{Column, Columns, Dataset, InfoArray, MetaEntry, MetaValue, Provenance};
use maple_env::mujoco::{MujocoConfig, Task, Version};
use maple_train::online_sac::{
    self, Checkpointing, Control, EvalRecord, Event, OnlineSacConfig, RolloutPolicy, Snapshot,
    TransitionLog,
};

/// Which D4RL dataset kind to make.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// An untrained (randomly initialised) policy.
    Random,
    /// A policy at about one third of expert return.
    Medium,
    /// The best-evaluated policy of a `--train-steps` SAC run.
    Expert,
    /// The training stream up to the medium policy.
    MediumReplay,
    /// Medium followed by expert.
    MediumExpert,
    /// The whole training stream of `--train-steps` (D4RL v2's `full-replay`).
    FullReplay,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Random => "random",
            Kind::Medium => "medium",
            Kind::Expert => "expert",
            Kind::MediumReplay => "medium-replay",
            Kind::MediumExpert => "medium-expert",
            Kind::FullReplay => "full-replay",
        }
    }
}

/// Arguments of `maple collect`.
#[derive(clap::Args, Debug)]
pub struct CollectArgs {
    /// Task: hopper, halfcheetah or walker2d.
    #[arg(long)]
    pub env: String,
    /// Dataset kind (D4RL's protocol). Without it, `--policy` must be given and is rolled out.
    #[arg(long, value_enum)]
    pub kind: Option<Kind>,
    /// `random` (an untrained actor) or a SAC checkpoint (`.safetensors`) to roll out; for
    /// `--kind medium-expert`, the medium policy.
    #[arg(long)]
    pub policy: Option<String>,
    /// The expert checkpoint for `--kind medium-expert` (otherwise trained).
    #[arg(long)]
    pub expert_policy: Option<PathBuf>,
    /// Transitions to collect per behaviour policy (medium-expert writes twice this many;
    /// medium-replay writes the whole training stream and ignores it).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: usize,
    /// Output HDF5 file (D4RL layout).
    #[arg(long)]
    pub out: PathBuf,
    /// Run seed (training, rollouts, resets).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Online SAC steps when a policy has to be trained.
    #[arg(long, default_value_t = 1_000_000)]
    pub train_steps: usize,
    /// Evaluation return that makes a policy "medium" (default: D4RL expert reference / 3).
    #[arg(long)]
    pub medium_return: Option<f64>,
    /// Evaluate every this many training steps.
    #[arg(long, default_value_t = 5_000)]
    pub eval_every: usize,
    /// Random-action steps before SAC updates start.
    #[arg(long, default_value_t = 10_000)]
    pub start_steps: usize,
    /// Gymnasium semantics: v4 (D4RL-era, default) or v5.
    #[arg(long, default_value = "v4")]
    pub gym_version: String,
    /// gzip level for the HDF5 arrays (none = contiguous, fastest to read).
    #[arg(long)]
    pub gzip: Option<u32>,
    /// SAC hidden layer widths, comma-separated (reference 256,256).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub hidden: Vec<usize>,
    /// SAC minibatch size (reference 256).
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Environment steps between SAC updates (reference 1).
    #[arg(long, default_value_t = 1)]
    pub update_every: usize,
    /// Save the whole training state (agent, replay buffer, generators, evaluations) into
    /// `<out stem>.policies/train/` at the first episode end after every this many steps; the
    /// same command again continues from it to the same result (0 = no checkpoints).
    #[arg(long, default_value_t = 25_000)]
    pub checkpoint_every: usize,
}

/// The built-in quickstart dataset: Hopper-v4, the whole stream (150,000 transitions) of a small,
/// fast SAC run ([64, 64] networks, batch 128, one update every 2 steps, 5,000 random warm-up
/// steps), seed 0 — a medium-replay-like mix from random to ~800 return, generated in about two
/// minutes on 2 cores (`docs/DATASETS.md`).
#[allow(dead_code)] // for `maple quickstart`
pub fn quickstart_args(out: PathBuf) -> CollectArgs {
    CollectArgs {
        env: "hopper".into(),
        kind: Some(Kind::FullReplay),
        policy: None,
        expert_policy: None,
        steps: 0,
        out,
        seed: 0,
        train_steps: 150_000,
        medium_return: None,
        eval_every: 5_000,
        start_steps: 5_000,
        gym_version: "v4".into(),
        gzip: None,
        hidden: vec![64, 64],
        batch_size: 128,
        update_every: 2,
        checkpoint_every: 25_000,
    }
}

/// D4RL's expert reference score (docs/REFERENCES.md R4.2).
fn ref_max(task: Task) -> f64 {
    match task {
        Task::Hopper => 3234.3,
        Task::HalfCheetah => 12135.0,
        Task::Walker2d => 4592.3,
    }
}

fn policy_dir(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    out.with_file_name(format!("{stem}.policies"))
}

/// Results of one online training run.
struct Training {
    /// The medium policy, the step it was taken at and its evaluation.
    medium: Option<(Sac, usize, f64)>,
    /// The best evaluated policy (the expert), its step and evaluation.
    best: Option<(Sac, usize, f64)>,
    /// The whole recorded stream, when recorded.
    replay: Option<TransitionLog>,
    task: Task,
}

impl Training {
    /// The stream up to and including the step the medium policy was saved at.
    fn medium_replay(&self) -> Option<TransitionLog> {
        let (_, step, _) = self.medium.as_ref()?;
        let mut log = self.replay.clone()?;
        truncate(&mut log, *step, self.task);
        Some(log)
    }
}

/// Writes the learning curve (rewritten whole, so a resumed run's file has no repeated rows).
fn write_curve(path: &Path, curve: &[EvalRecord]) -> std::io::Result<()> {
    let mut out =
        String::from("step,wall_s,eval_mean,eval_std,alpha,qf1_loss,actor_loss,train_return\n");
    for e in curve {
        out.push_str(&format!(
            "{},{:.1},{:.2},{:.2},{:.4},{:.4},{:.4},{:.2}\n",
            e.step, e.wall_s, e.mean, e.std, e.alpha, e.qf1_loss, e.actor_loss, e.train_return
        ));
    }
    maple_core::atomic_write(path, out.as_bytes()).map_err(std::io::Error::other)
}

/// The medium policy and, when the stream is recorded, the medium-replay data up to `step`,
/// into `dir` (the same files the end of training writes).
fn write_medium_now(
    args: &CollectArgs,
    env_cfg: &MujocoConfig,
    dir: &Path,
    agent: &Sac,
    step: usize,
    log: Option<&TransitionLog>,
) -> anyhow::Result<()> {
    agent.save(&dir.join("medium.safetensors"))?;
    if let Some(l) = log {
        // At an evaluation the stream holds exactly `step` rows; only its end needs closing.
        debug_assert_eq!(l.len(), step);
        let mut l = l.clone();
        l.close();
        write(args, &dir.join("medium-replay.hdf5"), env_cfg, &l, "medium-replay", None)?;
    }
    Ok(())
}

/// Trains SAC (resumably, checkpointing into `dir/train/`), saving the medium, best and final
/// policies into `dir` and the learning curve into `dir/curve.csv`. Stops at the medium policy
/// when `stop_at_medium`.
fn train(
    args: &CollectArgs,
    env_cfg: &MujocoConfig,
    stop_at_medium: bool,
    record: bool,
    dir: &Path,
) -> anyhow::Result<Training> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let task = env_cfg.task;
    let cfg = online_sac_config(args, task);
    std::fs::write(dir.join("config.json"), serde_json::to_string_pretty(&cfg)?)?;
    let checkpointing = (args.checkpoint_every > 0)
        .then(|| Checkpointing { dir: dir.join("train"), every: args.checkpoint_every });
    let curve_path = dir.join("curve.csv");
    let bar = training_bar(args.train_steps);
    let start = Instant::now();
    let mut observer = TrainingObserver {
        args,
        env_cfg,
        dir,
        bar: &bar,
        curve_path: &curve_path,
        medium_return: cfg.medium_return.unwrap_or_default(),
        stop_at_medium,
        io_err: None,
    };
    let trained = online_sac::train(env_cfg, &cfg, record, checkpointing.as_ref(), &mut observer)?;
    bar.finish_and_clear();
    if let Some(e) = observer.io_err {
        return Err(e).context("writing the training outputs");
    }
    write_curve(&curve_path, &trained.curve).context("writing curve.csv")?;
    trained.agent.save(&dir.join("final.safetensors"))?;
    let medium = keep_snapshot(dir, &trained.medium, "medium")?;
    let best = keep_snapshot(dir, &trained.best, "best")?;
    if let Some((_, step, mean)) = &best {
        eprintln!("best policy at step {step}: eval {mean:.1}");
    }
    eprintln!(
        "trained {} steps ({}{:.0} s in this process); policies and curve.csv in {}",
        trained.steps,
        trained.resumed_at.map_or(String::new(), |s| format!("from the checkpoint at {s}, ")),
        start.elapsed().as_secs_f64(),
        dir.display()
    );
    Ok(Training { medium, best, replay: trained.log, task })
}

/// The online SAC run's configuration from the command line (medium level: the given return,
/// else a third of D4RL's expert reference).
fn online_sac_config(args: &CollectArgs, task: Task) -> OnlineSacConfig {
    let mut cfg = OnlineSacConfig::new(args.train_steps, args.seed);
    cfg.eval_every = args.eval_every;
    cfg.start_steps = args.start_steps;
    cfg.update_every = args.update_every;
    cfg.sac.hidden = args.hidden.clone();
    cfg.sac.batch_size = args.batch_size;
    cfg.medium_return = Some(args.medium_return.unwrap_or(ref_max(task) / 3.0));
    cfg
}

/// The training's progress bar over its environment steps.
fn training_bar(steps: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(steps as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} SAC {pos}/{len} [{elapsed_precise} < {eta_precise}] {per_sec} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Follows the training: moves the bar, rewrites the curve at every evaluation and writes the
/// medium outputs the moment the medium policy appears (stopping there when asked to).
struct TrainingObserver<'a> {
    args: &'a CollectArgs,
    env_cfg: &'a MujocoConfig,
    /// The policies' folder.
    dir: &'a Path,
    bar: &'a indicatif::ProgressBar,
    curve_path: &'a Path,
    /// The evaluation return that makes the medium policy.
    medium_return: f64,
    stop_at_medium: bool,
    /// The first failure to write an output; training stops at it.
    io_err: Option<std::io::Error>,
}

impl TrainingObserver<'_> {
    /// Prints a line above the bar. `ProgressBar::println` prints nothing when the bar is
    /// hidden (stderr not a terminal, as in a background job's log); `suspend` + `eprintln!`
    /// prints in both cases.
    fn say(&self, line: String) {
        self.bar.suspend(|| eprintln!("{line}"));
    }
}

impl online_sac::Observer for TrainingObserver<'_> {
    fn on_event(&mut self, ev: Event<'_>) -> Control {
        match ev {
            Event::Resumed { step } => {
                self.bar.set_position(step as u64);
                self.bar.reset_eta();
                self.say(format!("continuing the training checkpoint at step {step}"));
            }
            Event::Step { step, .. } => {
                if step % 100 == 0 {
                    self.bar.set_position(step as u64);
                }
            }
            Event::Eval { step, report, curve, new_medium, agent, log, .. } => {
                if let Err(e) = write_curve(self.curve_path, curve) {
                    self.io_err = Some(e);
                    return Control::Stop;
                }
                self.bar.set_message(format!("eval {:.0} ± {:.0}", report.mean(), report.std()));
                if new_medium {
                    self.say(format!(
                        "medium policy at step {step}: eval {:.1} >= {:.1}",
                        report.mean(),
                        self.medium_return
                    ));
                    // Written at once, so the medium data can be used while training goes on.
                    if let Err(e) =
                        write_medium_now(self.args, self.env_cfg, self.dir, agent, step, log)
                    {
                        self.say(format!("could not write the medium outputs: {e:#}"));
                        self.io_err = Some(std::io::Error::other(format!("{e:#}")));
                        return Control::Stop;
                    }
                    if self.stop_at_medium {
                        return Control::Stop;
                    }
                }
            }
            Event::Checkpoint { .. } => {}
        }
        Control::Continue
    }
}

/// Saves a training snapshot as `dir/<name>.safetensors`; the policy, its step and evaluation.
fn keep_snapshot(
    dir: &Path,
    snap: &Option<Snapshot>,
    name: &str,
) -> anyhow::Result<Option<(Sac, usize, f64)>> {
    let Some(sn) = snap else { return Ok(None) };
    let path = dir.join(format!("{name}.safetensors"));
    sn.checkpoint.save(&path).with_context(|| format!("writing {}", path.display()))?;
    Ok(Some((sn.agent()?, sn.step, sn.mean)))
}

/// Keeps the first `n` rows of a log (closing the last episode).
fn truncate(log: &mut TransitionLog, n: usize, task: Task) {
    let (s, a, q) = (task.obs_dim(), task.act_dim(), task.nq());
    if log.len() <= n {
        return;
    }
    log.observations.truncate(n * s);
    log.actions.truncate(n * a);
    log.rewards.truncate(n);
    log.next_observations.truncate(n * s);
    log.terminals.truncate(n);
    log.timeouts.truncate(n);
    log.qpos.truncate(n * q);
    log.qvel.truncate(n * q);
    log.action_log_probs.truncate(n);
    log.close();
}

/// The actor's layers as D4RL's `metadata/policy/*` (fc0, fc1, …, last_fc, last_fc_log_std).
fn policy_metadata(agent: &Sac) -> Vec<MetaEntry> {
    let arena = agent.actor_params();
    let a = agent.config().act_dim;
    let layers = agent.config().hidden.len();
    let mut out = Vec::new();
    let num = |key: String, shape: Vec<usize>, v: &[f32]| MetaEntry {
        key,
        value: MetaValue::Numeric { shape, data: Column::F32(v.to_vec()) },
    };
    for i in 0..=layers {
        let (Some(w), Some(b)) = (
            arena.entry(&format!("actor.fc{i}.weight")),
            arena.entry(&format!("actor.fc{i}.bias")),
        ) else {
            continue;
        };
        let (wv, bv) = (arena.view(w.slot), arena.view(b.slot));
        if i < layers {
            out.push(num(format!("policy/fc{i}/weight"), w.shape.clone(), wv));
            out.push(num(format!("policy/fc{i}/bias"), b.shape.clone(), bv));
        } else {
            // The last layer emits [mean; log_std]: rows 0..A and A..2A.
            let cols = w.shape[1];
            out.push(num("policy/last_fc/weight".into(), vec![a, cols], &wv[..a * cols]));
            out.push(num("policy/last_fc/bias".into(), vec![a], &bv[..a]));
            out.push(num("policy/last_fc_log_std/weight".into(), vec![a, cols], &wv[a * cols..]));
            out.push(num("policy/last_fc_log_std/bias".into(), vec![a], &bv[a..]));
        }
    }
    out.push(MetaEntry {
        key: "policy/nonlinearity".into(),
        value: MetaValue::Text("relu".into()),
    });
    out.push(MetaEntry {
        key: "policy/output_distribution".into(),
        value: MetaValue::Text("tanh_gaussian".into()),
    });
    out
}

fn text(key: &str, v: impl Into<String>) -> MetaEntry {
    MetaEntry { key: key.into(), value: MetaValue::Text(v.into()) }
}

/// Writes `log` as a D4RL-layout HDF5 file at `out`: the arrays, the `infos/` (qpos, qvel,
/// action log-probabilities) and the `metadata/` (with the policy's layers when given).
fn write(
    args: &CollectArgs,
    out: &Path,
    env_cfg: &MujocoConfig,
    log: &TransitionLog,
    kind: &str,
    policy: Option<&Sac>,
) -> anyhow::Result<()> {
    let task = env_cfg.task;
    let n = log.len();
    let cols = Columns {
        obs_dim: task.obs_dim(),
        act_dim: task.act_dim(),
        observations: log.observations.clone(),
        actions: log.actions.clone(),
        rewards: log.rewards.clone(),
        terminals: log.terminals.clone(),
        timeouts: log.timeouts.clone(),
        next_observations: Some(log.next_observations.clone()),
        infos: info_arrays(log, task.nq()),
        metadata: dataset_metadata(args, env_cfg, kind, policy),
    };
    let name = format!("{}-{kind}", task.name());
    let ds = Dataset::from_columns(cols, Provenance::in_memory(Some(name)))?;
    let opts = maple_data::WriteOptions { gzip: args.gzip };
    maple_data::write_d4rl(out, &ds, &opts)?;
    let rets = log.episode_returns();
    let mean = rets.iter().sum::<f64>() / rets.len().max(1) as f64;
    eprintln!(
        "wrote {} ({n} transitions, {} episodes, mean return {mean:.1})",
        out.display(),
        rets.len()
    );
    Ok(())
}

/// The Gymnasium name of the task, e.g. `Hopper-v4`.
fn gym_env_name(env_cfg: &MujocoConfig) -> String {
    let version = match env_cfg.version {
        Version::V4 => "v4",
        Version::V5 => "v5",
    };
    let gym_name = match env_cfg.task {
        Task::Hopper => "Hopper",
        Task::HalfCheetah => "HalfCheetah",
        Task::Walker2d => "Walker2d",
    };
    format!("{gym_name}-{version}")
}

/// The dataset's `metadata/`: algorithm, iteration, env, engine, kind, generator and seed, then
/// the policy's layers when given.
fn dataset_metadata(
    args: &CollectArgs,
    env_cfg: &MujocoConfig,
    kind: &str,
    policy: Option<&Sac>,
) -> Vec<MetaEntry> {
    let mut metadata = vec![
        text("algorithm", "SAC"),
        MetaEntry {
            key: "iteration".into(),
            value: MetaValue::Numeric {
                shape: vec![],
                data: Column::I32(vec![policy.map_or(0, |p| p.updates() as i32)]),
            },
        },
        text("env", gym_env_name(env_cfg)),
        text("engine", "MuJoCo 3.17.0 via mujoco-rs 7.0.0; models from Gymnasium 1.4.0"),
        text("kind", kind),
        text("generator", format!("maple collect {}", env!("CARGO_PKG_VERSION"))),
        MetaEntry {
            key: "seed".into(),
            value: MetaValue::Numeric { shape: vec![], data: Column::U64(vec![args.seed]) },
        },
    ];
    if let Some(p) = policy {
        metadata.extend(policy_metadata(p));
    }
    metadata
}

/// The dataset's `infos/`: qpos and qvel (`nq` wide) and the actions' log-probabilities.
fn info_arrays(log: &TransitionLog, nq: usize) -> Vec<InfoArray> {
    let n = log.len();
    vec![
        InfoArray { key: "qpos".into(), shape: vec![n, nq], data: Column::F64(log.qpos.clone()) },
        InfoArray { key: "qvel".into(), shape: vec![n, nq], data: Column::F64(log.qvel.clone()) },
        InfoArray {
            key: "action_log_probs".into(),
            shape: vec![n],
            data: Column::F64(log.action_log_probs.iter().map(|&x| f64::from(x)).collect()),
        },
    ]
}

/// A training run that passed the medium level also yields the medium-replay data for free:
/// written to `<stem>.policies/medium-replay.hdf5`.
fn write_replay_beside(
    args: &CollectArgs,
    env_cfg: &MujocoConfig,
    t: &Training,
    dir: &Path,
) -> anyhow::Result<()> {
    if let Some(log) = t.medium_replay() {
        write(args, &dir.join("medium-replay.hdf5"), env_cfg, &log, "medium-replay", None)?;
    }
    Ok(())
}

fn load_policy(path: &Path, task: Task) -> anyhow::Result<Sac> {
    let p = Sac::load(path).with_context(|| format!("loading policy {}", path.display()))?;
    if p.config().obs_dim != task.obs_dim() || p.config().act_dim != task.act_dim() {
        bail!(
            "{} is a policy for obs {} / act {}, but {task} needs {} / {}",
            path.display(),
            p.config().obs_dim,
            p.config().act_dim,
            task.obs_dim(),
            task.act_dim()
        );
    }
    Ok(p)
}

/// Runs `maple collect`.
pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    let env_cfg = env_config(args)?;
    let root = Rng::new(args.seed);
    // Rollouts draw from their own stream, so training does not shift them.
    let roll_rng = root.fork(0xC011EC7);
    let mut c = Collector { args, env_cfg, dir: policy_dir(&args.out), root, roll_rng };
    let kind = args.kind;
    match (kind, args.policy.as_deref()) {
        (None, None) => bail!("give --kind or --policy"),
        (None | Some(Kind::Random), Some("random")) | (Some(Kind::Random), None) => c.random(),
        (None | Some(Kind::Medium) | Some(Kind::Expert) | Some(Kind::Random), Some(ckpt)) => {
            c.given(Path::new(ckpt), kind.map_or("policy", Kind::name))
        }
        (Some(Kind::Medium), None) => c.medium(),
        (Some(Kind::Expert), None) => c.expert(),
        (Some(Kind::MediumReplay), _) => c.medium_replay(),
        (Some(Kind::FullReplay), _) => c.full_replay(),
        (Some(Kind::MediumExpert), m) => c.medium_expert(m),
    }
}

/// The environment of `--env` and `--gym-version`.
fn env_config(args: &CollectArgs) -> anyhow::Result<MujocoConfig> {
    let task = Task::parse(&args.env).with_context(|| {
        format!("unknown --env {:?}: use hopper, halfcheetah or walker2d", args.env)
    })?;
    let version = match args.gym_version.as_str() {
        "v4" => Version::V4,
        "v5" => Version::V5,
        v => bail!("unknown --gym-version {v:?}: use v4 or v5"),
    };
    Ok(MujocoConfig { version, ..MujocoConfig::new(task) })
}

/// The error when training ended before any evaluation reached the medium return.
fn no_medium_policy(args: &CollectArgs) -> anyhow::Error {
    anyhow::anyhow!("SAC did not reach the medium return within --train-steps {}", args.train_steps)
}

/// One `maple collect` run: the environment, the policies' folder and the generators; one
/// method per dataset kind.
struct Collector<'a> {
    args: &'a CollectArgs,
    env_cfg: MujocoConfig,
    /// `<out stem>.policies/`.
    dir: PathBuf,
    /// The run's root generator (the untrained actor's initialisation forks it).
    root: Rng,
    /// The rollouts' own stream.
    roll_rng: Rng,
}

impl Collector<'_> {
    /// `--steps` transitions of `policy` (sampled actions), from the rollouts' stream.
    fn roll_out(&mut self, policy: &Sac) -> anyhow::Result<TransitionLog> {
        let steps = self.args.steps;
        Ok(online_sac::rollout(
            &self.env_cfg,
            RolloutPolicy::Sample(policy),
            steps,
            &mut self.roll_rng,
        )?)
    }

    /// Writes `log` to `--out` as a dataset of `kind`.
    fn write_out(
        &self,
        log: &TransitionLog,
        kind: &str,
        policy: Option<&Sac>,
    ) -> anyhow::Result<()> {
        write(self.args, &self.args.out, &self.env_cfg, log, kind, policy)
    }

    /// Trains SAC into the policies' folder (the module's `train`).
    fn train(&self, stop_at_medium: bool, record: bool) -> anyhow::Result<Training> {
        train(self.args, &self.env_cfg, stop_at_medium, record, &self.dir)
    }

    /// `random`: a freshly initialised actor (saved as `random.safetensors`), rolled out.
    fn random(&mut self) -> anyhow::Result<()> {
        let task = self.env_cfg.task;
        let mut cfg = maple_agents::sac::SacConfig::new(task.obs_dim(), task.act_dim());
        cfg.batch_size = 1;
        let p = Sac::new(cfg, &mut self.root.fork(0))?;
        std::fs::create_dir_all(&self.dir)?;
        p.save(&self.dir.join("random.safetensors"))?;
        let log = self.roll_out(&p)?;
        self.write_out(&log, "random", Some(&p))
    }

    /// `--policy CKPT`: the given checkpoint, rolled out.
    fn given(&mut self, ckpt: &Path, kind: &str) -> anyhow::Result<()> {
        let p = load_policy(ckpt, self.env_cfg.task)?;
        let log = self.roll_out(&p)?;
        self.write_out(&log, kind, Some(&p))
    }

    /// `medium`: SAC trained up to the medium return, that policy rolled out.
    fn medium(&mut self) -> anyhow::Result<()> {
        let t = self.train(true, false)?;
        let Some((p, _, _)) = t.medium else { return Err(no_medium_policy(self.args)) };
        let log = self.roll_out(&p)?;
        self.write_out(&log, "medium", Some(&p))
    }

    /// `expert`: SAC trained for `--train-steps`, its best-evaluated policy rolled out (the
    /// medium-replay data written beside it).
    fn expert(&mut self) -> anyhow::Result<()> {
        let t = self.train(false, true)?;
        write_replay_beside(self.args, &self.env_cfg, &t, &self.dir)?;
        let (p, _, _) = t.best.context("no evaluation ran: give --eval-every > 0")?;
        let log = self.roll_out(&p)?;
        self.write_out(&log, "expert", Some(&p))
    }

    /// `medium-replay`: the training stream up to the medium policy.
    fn medium_replay(&mut self) -> anyhow::Result<()> {
        let t = self.train(true, true)?;
        let Some(log) = t.medium_replay() else { return Err(no_medium_policy(self.args)) };
        self.write_out(&log, "medium-replay", None)
    }

    /// `full-replay`: the whole training stream.
    fn full_replay(&mut self) -> anyhow::Result<()> {
        let t = self.train(false, true)?;
        let log = t.replay.context("the training stream was not recorded")?;
        self.write_out(&log, "full-replay", None)
    }

    /// `medium-expert`: `--steps` of the medium policy, then `--steps` of the expert (both
    /// given, or both from one training run).
    fn medium_expert(&mut self, given_medium: Option<&str>) -> anyhow::Result<()> {
        let task = self.env_cfg.task;
        let (medium, expert) = match (given_medium, &self.args.expert_policy) {
            (Some(m), Some(e)) => (load_policy(Path::new(m), task)?, load_policy(e, task)?),
            _ => {
                let t = self.train(false, true)?;
                write_replay_beside(self.args, &self.env_cfg, &t, &self.dir)?;
                let (Some((med, _, _)), Some((best, _, _))) = (t.medium, t.best) else {
                    return Err(no_medium_policy(self.args));
                };
                (med, best)
            }
        };
        let mut log = self.roll_out(&medium)?;
        let ex = self.roll_out(&expert)?;
        log.extend(&ex);
        self.write_out(&log, "medium-expert", None)
    }
}

#[cfg(test)]
mod tests;

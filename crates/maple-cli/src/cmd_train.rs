//! `maple train --algo maple --dataset D --env hopper --out runs/R`: MAPLE end to end. Reads
//! the dataset (`qlearning_dataset` view, MAPLE's segmentation), fits the dynamics ensemble
//! into `runs/R/dynamics/` (or reuses it when it was fitted on the same data and settings),
//! then runs `maple_train::maple::train` with the chosen preset and budget overrides, writing
//! `config.toml`, `metrics.csv` and `checkpoints/` into `runs/R`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use maple_data::{NextObsView, ReadOptions, SegmentOptions, read_dataset, segment};
use maple_dynamics::{DynamicsConfig, Silent, default_elites, fit_or_load};
use maple_env::Task;
use maple_env::mujoco::MujocoConfig;
use maple_train::maple::{EpochMetrics, MapleConfig, MapleObserver, Preset};
use maple_train::mopo::{DatasetKind, MOPO_MEMBERS, mopo_config};

/// The training algorithm.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algo {
    /// MAPLE: context-aware SAC on penalised model rollouts.
    Maple,
    /// MOPO: plain SAC on penalised rollouts with MOPO's own per-task H and λ, no clips, 7
    /// members.
    Mopo,
    /// MOPO with MAPLE's constraints (H = 10, λ = 0.25, the penalty clip, 20 members).
    MopoLoose,
    /// Plain SAC on the real data only (no model, no rollouts).
    SacOffline,
}

impl Algo {
    /// The name in `config.toml`.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maple => "maple",
            Algo::Mopo => "mopo",
            Algo::MopoLoose => "mopo-loose",
            Algo::SacOffline => "sac-offline",
        }
    }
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
    #[arg(long, value_enum, default_value = "maple")]
    pub algo: Algo,
    /// A D4RL HDF5 file, a Minari dataset folder or an `.npz` archive with D4RL key names.
    #[arg(long)]
    pub dataset: PathBuf,
    /// The task: hopper, halfcheetah or walker2d.
    #[arg(long)]
    pub env: String,
    /// The preset.
    #[arg(long, value_enum, default_value = "paper")]
    pub preset: PresetArg,
    /// Start from the reduced budget (2 epochs × 50 updates, 1000 rollouts, small networks).
    #[arg(long)]
    pub reduced: bool,
    /// Epochs (preset: 1000).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// SAC updates per epoch (preset: 1000).
    #[arg(long)]
    pub updates: Option<usize>,
    /// Model rollouts per epoch (preset: 50,000).
    #[arg(long)]
    pub rollout_batch: Option<usize>,
    /// Evaluation episodes per epoch (preset: 10; 0 = none).
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Ensemble members K (default: MAPLE's 20; MOPO's 7 with --algo mopo).
    #[arg(long)]
    pub models: Option<usize>,
    /// The dataset kind picking MOPO's per-task row (random, medium, medium-replay,
    /// medium-expert); default: read from the dataset's file name.
    #[arg(long)]
    pub kind: Option<String>,
    /// Cap on the dynamics fit's epochs (default: until early stopping).
    #[arg(long)]
    pub dynamics_max_epochs: Option<usize>,
    /// Seed of the run (and of the dynamics fit unless `--dynamics-seed` is given).
    #[arg(long, default_value_t = 88)]
    pub seed: u64,
    /// Seed of the dynamics fit (default: `--seed`). Giving several runs the same value lets
    /// them share one fitted ensemble (copy its `dynamics/` folder into each run directory).
    #[arg(long)]
    pub dynamics_seed: Option<u64>,
    /// The run directory.
    #[arg(long)]
    pub out: PathBuf,
    /// No per-epoch lines.
    #[arg(long)]
    pub quiet: bool,
}

struct Lines {
    quiet: bool,
}

impl MapleObserver for Lines {
    fn on_epoch(&mut self, m: &EpochMetrics, cfg: &MapleConfig) {
        if self.quiet {
            return;
        }
        eprintln!(
            "epoch {}/{}: {} updates, rollouts: mean length {:.2}, penalty mean {:.3} max {:.3}; \
             q1 {:.3}, alpha {:.4}; eval return {:.1}, score {:.1}; {:.1} s",
            m.epoch + 1,
            cfg.epochs,
            m.updates,
            m.rollout.valid_steps as f64 / m.rollout.rows.max(1) as f64,
            m.rollout.penalty_mean,
            m.rollout.penalty_max,
            m.train[2],
            m.train[5],
            m.eval_return_mean,
            m.eval_normalized_score,
            m.epoch_secs
        );
    }
}

/// The dataset kind for MOPO's table: `--kind`, else the file name.
pub fn dataset_kind(a: &TrainArgs) -> Result<DatasetKind> {
    match &a.kind {
        Some(k) => DatasetKind::parse(k).with_context(|| {
            format!("unknown --kind {k:?}: expected random, medium, medium-replay or medium-expert")
        }),
        None => DatasetKind::from_file_name(&a.dataset).with_context(|| {
            format!(
                "--algo mopo needs MOPO's per-task row, but the kind of {} is not recognised \
                 from its name (random, medium, medium-replay/mixed, medium-expert): pass --kind",
                a.dataset.display()
            )
        }),
    }
}

/// Ensemble members K: `--models`, else MOPO's 7 for `mopo` and MAPLE's 20 otherwise.
pub fn members(a: &TrainArgs) -> usize {
    a.models.unwrap_or(if a.algo == Algo::Mopo { MOPO_MEMBERS } else { 20 })
}

/// The resolved loop config of `a` (preset, then MOPO's table for `--algo mopo`, then
/// `--reduced`, then the overrides).
pub fn config(a: &TrainArgs, task: Task) -> Result<MapleConfig> {
    let preset = match a.preset {
        PresetArg::Paper => Preset::Paper,
        PresetArg::Official => Preset::Official,
    };
    let mut cfg = MapleConfig::from_preset(preset);
    if a.algo == Algo::Mopo {
        cfg = mopo_config(&cfg, task, dataset_kind(a)?);
    }
    if a.reduced {
        cfg = cfg.reduced();
    }
    if let Some(v) = a.epochs {
        cfg.epochs = v;
    }
    if let Some(v) = a.updates {
        cfg.updates_per_epoch = v;
    }
    if let Some(v) = a.rollout_batch {
        cfg.rollout_batch = v;
        cfg.model_pool_rows = cfg.model_pool_rows.max(v);
    }
    if let Some(v) = a.eval_episodes {
        cfg.eval_episodes = v;
    }
    cfg.seed = a.seed;
    Ok(cfg)
}

/// Runs `maple train`.
pub fn run(a: &TrainArgs) -> Result<()> {
    let Some(task) = Task::parse(&a.env) else {
        bail!("unknown --env {:?}: expected hopper, halfcheetah or walker2d", a.env);
    };
    let cfg = config(a, task)?;
    cfg.validate()?;
    let data = read_dataset(&a.dataset, &ReadOptions::default())
        .with_context(|| format!("reading {}", a.dataset.display()))?;
    let t = data.transitions(NextObsView::QLearning)?;
    if (t.obs_dim, t.act_dim) != (task.obs_dim(), task.act_dim()) {
        bail!(
            "{} has observations of {} and actions of {} dims; {} needs {} and {}",
            a.dataset.display(),
            t.obs_dim,
            t.act_dim,
            task.name(),
            task.obs_dim(),
            task.act_dim()
        );
    }
    let traj = segment(t, SegmentOptions::reference());
    let k = members(a);
    let dcfg = DynamicsConfig {
        members: k,
        elites: default_elites(k),
        max_epochs: a.dynamics_max_epochs,
        seed: a.dynamics_seed.unwrap_or(a.seed),
        ..DynamicsConfig::default()
    };
    let label = std::fs::canonicalize(&a.dataset).unwrap_or_else(|_| a.dataset.clone());
    let label = label.to_string_lossy().to_string();
    let dir = a.out.join("dynamics");
    let fitted = if a.algo == Algo::SacOffline {
        None
    } else {
        if !a.quiet {
            eprintln!("dynamics: fitting or loading {k} members into {}", dir.display());
        }
        let f = fit_or_load(&dir, &traj.transitions, &label, &dcfg, &mut Silent)
            .with_context(|| format!("fitting the dynamics ensemble into {}", dir.display()))?;
        if !a.quiet {
            let verb = if f.loaded { "loaded" } else { "fitted" };
            eprintln!("dynamics: {verb} {}", f.path.display());
        }
        Some(f)
    };
    let env = MujocoConfig::new(task);
    let mut lines = Lines { quiet: a.quiet };
    let ensemble = fitted.as_ref().map(|f| &f.ensemble);
    let epochs = match (a.algo, ensemble) {
        (Algo::Maple, Some(ensemble)) => {
            maple_train::maple::train(&cfg, &traj, ensemble, &env, &label, &a.out, &mut lines)
                .with_context(|| format!("training MAPLE into {}", a.out.display()))?
                .epochs
        }
        (algo, ensemble) => {
            maple_train::mopo::train(
                algo.name(),
                &cfg,
                &traj,
                ensemble,
                &env,
                &label,
                &a.out,
                &mut lines,
            )
            .with_context(|| format!("training {} into {}", algo.name(), a.out.display()))?
            .1
        }
    };
    if let Some(m) = epochs.last() {
        println!(
            "trained {} epochs ({} updates): last eval return {:.1}, normalised score {:.1} -> {}",
            cfg.epochs,
            m.updates,
            m.eval_return_mean,
            m.eval_normalized_score,
            a.out.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd_collect;

    #[test]
    fn train_maple_and_mopo_smoke_on_collected_hopper_data() {
        let dir = std::env::temp_dir().join(format!("maple-cli-train-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("hopper-random-v2.hdf5");
        let mut c = cmd_collect::quickstart_args(data.clone());
        c.kind = Some(cmd_collect::Kind::Random);
        c.steps = 1200;
        c.policy = None;
        c.expert_policy = None;
        c.seed = 5;
        c.train_steps = 400;
        cmd_collect::run(&c).unwrap();
        let out = dir.join("run");
        let args = TrainArgs {
            algo: Algo::Maple,
            dataset: data,
            env: "hopper".into(),
            preset: PresetArg::Paper,
            reduced: true,
            epochs: Some(2),
            updates: Some(20),
            rollout_batch: Some(200),
            eval_episodes: Some(2),
            models: Some(3),
            kind: None,
            dynamics_max_epochs: Some(2),
            seed: 1,
            dynamics_seed: None,
            out: out.clone(),
            quiet: true,
        };
        run(&args).unwrap();
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        println!("{csv}");
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3, "{csv}");
        assert!(
            lines[0].starts_with("epoch,updates,") && lines[0].contains("eval/normalized_score")
        );
        assert!(lines[0].contains("rollout/penalty_mean") && lines[0].contains("train/qf1_loss"));
        assert!(lines[2].starts_with("1,40,"), "{}", lines[2]);
        let cfg = std::fs::read_to_string(out.join("config.toml")).unwrap();
        assert!(cfg.contains("algo = \"maple\"") && cfg.contains("seed = 1"), "{cfg}");
        assert!(cfg.contains("penalty_clip = 40"), "{cfg}");
        let agent = out.join("checkpoints/agent.safetensors");
        let loaded = maple_agents::context_sac::ContextSac::load(&agent).unwrap();
        assert_eq!(loaded.updates(), 40);
        assert!(out.join("checkpoints/agent.json").exists());
        assert!(out.join("dynamics/ensemble.safetensors").exists());
        // The same run again (the ensemble copied in, so it is loaded) gives the same metrics
        // except the wall times.
        let reuse = |to: &std::path::Path| {
            std::fs::create_dir_all(to.join("dynamics")).unwrap();
            for f in ["ensemble.safetensors", "fit_report.json", "config.json"] {
                let _ = std::fs::copy(out.join("dynamics").join(f), to.join("dynamics").join(f));
            }
        };
        let no_time = |csv: &str| -> Vec<String> {
            csv.lines()
                .map(|l| {
                    let mut v: Vec<&str> = l.split(',').collect();
                    v.remove(2);
                    v.join(",")
                })
                .collect()
        };
        let again_out = dir.join("again");
        reuse(&again_out);
        run(&TrainArgs { out: again_out.clone(), ..args.clone() }).unwrap();
        let again = std::fs::read_to_string(again_out.join("metrics.csv")).unwrap();
        assert_eq!(no_time(&again), no_time(&csv));
        // MOPO on the same data and ensemble.
        let mopo_out = dir.join("mopo");
        reuse(&mopo_out);
        let mopo = TrainArgs { algo: Algo::Mopo, out: mopo_out.clone(), ..args.clone() };
        run(&mopo).unwrap();
        let csv = std::fs::read_to_string(mopo_out.join("metrics.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        let cfg = std::fs::read_to_string(mopo_out.join("config.toml")).unwrap();
        assert!(cfg.contains("algo = \"mopo\""), "{cfg}");
        assert!(cfg.contains("horizon = 5") && cfg.contains("termination = \"mopo\""), "{cfg}");
        let sac = maple_agents::sac::Sac::load(&mopo_out.join("checkpoints/agent.safetensors"));
        assert_eq!(sac.unwrap().updates(), 40);
        // MOPO-loose (MAPLE's constants) and offline SAC (no ensemble is fitted).
        for algo in [Algo::MopoLoose, Algo::SacOffline] {
            let o = dir.join(algo.name());
            if algo == Algo::MopoLoose {
                reuse(&o);
            }
            run(&TrainArgs { algo, out: o.clone(), ..args.clone() }).unwrap();
            let cfg = std::fs::read_to_string(o.join("config.toml")).unwrap();
            assert!(cfg.contains(&format!("algo = \"{}\"", algo.name())), "{cfg}");
            let csv = std::fs::read_to_string(o.join("metrics.csv")).unwrap();
            assert_eq!(csv.lines().count(), 3, "{csv}");
            let sac = maple_agents::sac::Sac::load(&o.join("checkpoints/agent.safetensors"));
            assert_eq!(sac.unwrap().updates(), 40);
            assert_eq!(o.join("dynamics").exists(), algo == Algo::MopoLoose);
        }
        // MOPO needs a dataset kind it has a row for.
        let e = run(&TrainArgs { kind: Some("expert".into()), ..mopo.clone() }).unwrap_err();
        assert!(e.to_string().contains("unknown --kind"), "{e}");
        // Bad inputs are refused with a clear message.
        let bad = TrainArgs { env: "ant".into(), ..args };
        let e = run(&bad).unwrap_err().to_string();
        assert!(e.contains("unknown --env"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[cfg(test)]
mod sanity {
    use super::*;
    use crate::cmd_collect;

    /// With a fitted ensemble (60 epochs on 3000 random hopper steps, ~90 s, hence ignored),
    /// imagined hopper trajectories mostly survive the 10 steps (measured: mean length 9.0,
    /// 24 % terminated, raw model reward ≈ 1 like the data's).
    #[test]
    #[ignore = "about 90 s: run with --ignored"]
    fn fitted_model_rollouts_do_not_all_terminate() {
        let dir = std::env::temp_dir().join(format!("maple-cli-train-s-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("hopper-random-v2.hdf5");
        let mut c = cmd_collect::quickstart_args(data.clone());
        c.kind = Some(cmd_collect::Kind::Random);
        c.steps = 3000;
        c.seed = 5;
        c.train_steps = 400;
        cmd_collect::run(&c).unwrap();
        let out = dir.join("run");
        let args = TrainArgs {
            algo: Algo::Maple,
            dataset: data,
            env: "hopper".into(),
            preset: PresetArg::Paper,
            reduced: true,
            epochs: Some(1),
            updates: Some(5),
            rollout_batch: Some(500),
            eval_episodes: Some(0),
            models: Some(5),
            kind: None,
            dynamics_max_epochs: Some(60),
            seed: 1,
            dynamics_seed: None,
            out: out.clone(),
            quiet: false,
        };
        let t0 = std::time::Instant::now();
        run(&args).unwrap();
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        println!("{csv}\n{:.1} s", t0.elapsed().as_secs_f64());
        let row: Vec<f64> =
            csv.lines().nth(1).unwrap().split(',').map(|x| x.parse().unwrap()).collect();
        assert!(row[5] < 0.6 && row[6] > 5.0, "terminated_frac {}, mean length {}", row[5], row[6]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! MOPO on the same machinery (a first version): the rollouts of [`crate::rollout`] with a
//! memoryless SAC policy (no context extractor), flattened into a FIFO transition buffer, and
//! plain SAC ([`maple_agents::sac`]) on mixed real/model minibatches.
//!
//! It reuses [`MapleConfig`] for its settings: `epochs`, `updates_per_epoch`, `rollout_batch`,
//! `horizon`, `lambda`, `penalty_clip`, `penalty`, `model_choice`, `reward_clip`,
//! `termination`, `real_ratio`, `batch_rows`, `eval_episodes`, `eval_max_steps`, `mlp_hidden`,
//! `seed`; the model buffer holds `model_pool_rows · horizon` transitions (the same number of
//! imagined steps as MAPLE's window pool); `rnn_hidden`, `refresh_every`, `target_entropy` and
//! `freeze_policy_extractor` are not used (SAC's target entropy is `−A`, MOPO's). MOPO's own
//! per-task constants (H = 5, λ = 1 on hopper, …) are not tabulated yet: pass them explicitly.
//!
//! Run directory: as [`crate::maple::train`] (`config.toml` with `algo = "mopo"`,
//! `metrics.csv` with the same columns — `train/target_q_mean` and `train/alpha_loss` are NaN —,
//! `checkpoints/agent.safetensors` + `agent.json`). Seed split: `fork(1)` agent init, `fork(2)`
//! rollout starts, `fork(3)` rollout noise, `fork(4)` batch rows, `fork(5)` update noise,
//! `fork(6)` evaluation resets (`fork(6).fork(epoch)`).

use std::path::Path;
use std::time::Instant;

use maple_agents::sac::{Batch, ReplayBuffer, Sac, SacConfig};
use maple_core::Rng;
use maple_data::pools::{EnvPool, PoolDims, RolloutStarts, SequenceBatch, real_rows};
use maple_data::{Trajectories, normalized_score};
use maple_dynamics::Ensemble;
use maple_env::mujoco::{MujocoConfig, VecEnv};
use serde::{Deserialize, Serialize};

use crate::maple::{
    EpochMetrics, METRIC_COLUMNS, MapleConfig, MapleError, MapleObserver, write_atomic,
};
use crate::rollout::{EnsembleModel, RolloutBounds, RolloutConfig, RolloutPolicy, rollout};

/// [`RolloutPolicy`] for plain SAC: sampled actions from [`Sac::act`]; the recurrent state is
/// passed through unchanged (it is unused).
pub struct SacPolicy<'a>(pub &'a Sac);

impl RolloutPolicy for SacPolicy<'_> {
    fn act_batch(
        &mut self,
        obs: &[f32],
        _last_action: &[f32],
        hidden: &[f32],
        n: usize,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let (a, _) = self.0.act(obs, n, false, rng);
        action.copy_from_slice(&a);
        new_hidden.copy_from_slice(hidden);
    }
}

/// What `config.toml` holds for a MOPO run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MopoResolvedConfig {
    /// `mopo`, `mopo-loose` or `sac-offline`.
    pub algo: String,
    /// The task.
    pub task: maple_env::Task,
    /// Where the data came from.
    pub dataset: String,
    /// The loop's settings.
    pub maple: MapleConfig,
    /// The rollout settings.
    pub rollout: RolloutConfig,
    /// The agent's settings.
    pub agent: SacConfig,
    /// The data-derived clip ranges.
    pub bounds: RolloutBounds,
    /// The evaluation environment.
    pub env: MujocoConfig,
}

/// Runs MOPO (see the module docs); returns the trained agent and every epoch's metrics.
///
/// `algo` labels `config.toml` (`mopo`, `mopo-loose`, `sac-offline`); without an `ensemble`
/// no rollouts run and every batch is real (offline SAC).
#[allow(clippy::too_many_arguments)]
pub fn train(
    algo: &str,
    cfg: &MapleConfig,
    traj: &Trajectories,
    ensemble: Option<&Ensemble>,
    env: &MujocoConfig,
    dataset: &str,
    run_dir: &Path,
    observer: &mut dyn MapleObserver,
) -> Result<(Sac, Vec<EpochMetrics>), MapleError> {
    cfg.validate()?;
    let task = env.task;
    let (s, a) = match ensemble {
        Some(e) => crate::maple::check_dims(task, traj, e)?,
        None => crate::maple::check_data_dims(task, traj)?,
    };
    let t = &traj.transitions;
    std::fs::create_dir_all(run_dir.join("checkpoints"))
        .map_err(|e| crate::maple::io_err(run_dir, e))?;
    let root = Rng::new(cfg.seed);
    let mut rng_init = root.fork(1);
    let mut rng_starts = root.fork(2);
    let mut rng_roll = root.fork(3);
    let mut rng_batch = root.fork(4);
    let mut rng_update = root.fork(5);
    let rng_eval = root.fork(6);

    let mut bounds = RolloutBounds::from_transitions(t);
    if !cfg.state_clip {
        bounds = RolloutBounds::unbounded(s, bounds.reward_min, bounds.reward_max);
    }
    let rcfg = cfg.rollout_config(task);
    let mut scfg = SacConfig::new(s, a);
    scfg.hidden = cfg.mlp_hidden.clone();
    scfg.batch_size = cfg.batch_rows;
    scfg.target_entropy = Some(cfg.target_entropy);
    let resolved = MopoResolvedConfig {
        algo: algo.into(),
        task,
        dataset: dataset.into(),
        maple: cfg.clone(),
        rollout: rcfg,
        agent: scfg.clone(),
        bounds: bounds.clone(),
        env: env.clone(),
    };
    let cfg_path = run_dir.join("config.toml");
    let text = toml::to_string(&resolved).map_err(|e| crate::maple::io_err(&cfg_path, e))?;
    write_atomic(&cfg_path, text.as_bytes())?;

    let mut agent = Sac::new(scfg, &mut rng_init)?;
    let dims = PoolDims { hidden: 1, ..PoolDims::new(s, a, cfg.horizon) };
    let env_pool = EnvPool::new(traj, dims)?;
    let mut real = ReplayBuffer::new(t.len(), s, a);
    for i in 0..t.len() {
        real.push(
            &t.observations[i * s..(i + 1) * s],
            &t.actions[i * a..(i + 1) * a],
            t.rewards[i],
            &t.next_observations[i * s..(i + 1) * s],
            t.terminals[i],
        );
    }
    let mut model = ReplayBuffer::new(cfg.model_pool_rows * cfg.horizon, s, a);
    let mut starts = RolloutStarts::new(dims, cfg.rollout_batch);
    let mut windows = SequenceBatch::new(dims, cfg.rollout_batch);
    let n_real = real_rows(cfg.batch_rows, cfg.real_ratio);
    let mut part_real = Batch::new(cfg.batch_rows, s, a);
    let mut part_model = Batch::new(cfg.batch_rows, s, a);
    let mut batch = Batch::new(cfg.batch_rows, s, a);
    let mut venv = if cfg.eval_episodes > 0 {
        let mut e = env.clone();
        e.max_episode_steps = e.max_episode_steps.min(cfg.eval_max_steps);
        Some(VecEnv::new(&e, cfg.eval_episodes.min(10))?)
    } else {
        None
    };
    let (ref_min, ref_max) =
        maple_data::Task::from_name(task.name()).map(|t| t.d4rl_ref_scores()).unwrap_or((0.0, 1.0));

    let metrics_path = run_dir.join("metrics.csv");
    let mut csv = METRIC_COLUMNS.join(",");
    csv.push('\n');
    let mut epochs = Vec::with_capacity(cfg.epochs);
    for epoch in 0..cfg.epochs {
        let t0 = Instant::now();
        let mut stats = crate::rollout::RolloutStats::default();
        if let Some(ensemble) = ensemble {
            env_pool.sample_starts(&mut rng_starts, &mut starts)?;
            let mut m = EnsembleModel::new(ensemble, cfg.penalty);
            stats = rollout(
                &mut SacPolicy(&agent),
                &mut m,
                &starts,
                &rcfg,
                &bounds,
                &mut rng_roll,
                &mut windows,
            )?;
        }
        for k in 0..stats.rows * cfg.horizon {
            if windows.valid[k] > 0.0 {
                model.push(
                    &windows.observations[k * s..(k + 1) * s],
                    &windows.actions[k * a..(k + 1) * a],
                    windows.rewards[k],
                    &windows.next_observations[k * s..(k + 1) * s],
                    windows.terminals[k] > 0.0,
                );
            }
        }
        let mut train = [0.0f64; 8];
        for _ in 0..cfg.updates_per_epoch {
            let nr = if model.is_empty() { cfg.batch_rows } else { n_real };
            real.sample(nr, &mut rng_batch, &mut part_real);
            if nr < cfg.batch_rows {
                model.sample(cfg.batch_rows - nr, &mut rng_batch, &mut part_model);
            }
            for r in 0..cfg.batch_rows {
                let (src, j) = if r < nr { (&part_real, r) } else { (&part_model, r - nr) };
                batch.obs[r * s..(r + 1) * s].copy_from_slice(&src.obs[j * s..(j + 1) * s]);
                batch.act[r * a..(r + 1) * a].copy_from_slice(&src.act[j * a..(j + 1) * a]);
                batch.rew[r] = src.rew[j];
                batch.next_obs[r * s..(r + 1) * s]
                    .copy_from_slice(&src.next_obs[j * s..(j + 1) * s]);
                batch.done[r] = src.done[j];
            }
            batch.len = cfg.batch_rows;
            let m = agent.update(&batch, &mut rng_update);
            for (acc, v) in train.iter_mut().zip([
                m.qf1_loss,
                m.qf2_loss,
                m.q1_mean,
                f32::NAN,
                m.actor_loss,
                m.alpha,
                m.alpha_loss,
                m.entropy,
            ]) {
                *acc += v as f64;
            }
        }
        train.iter_mut().for_each(|x| *x /= cfg.updates_per_epoch as f64);
        if [0, 1, 4].iter().any(|&i| !train[i].is_finite()) {
            return Err(MapleError::Diverged { epoch, what: "a training loss" });
        }
        let (mut ret_mean, mut ret_std, mut len_mean, mut score) =
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
        if let Some(v) = venv.as_mut() {
            let rep = crate::online_sac::evaluate(
                &agent,
                v,
                cfg.eval_episodes,
                &rng_eval.fork(epoch as u64),
            );
            ret_mean = rep.mean();
            ret_std = rep.std();
            len_mean = rep.lengths.iter().sum::<usize>() as f64 / rep.lengths.len() as f64;
            score = normalized_score(ret_mean, ref_min, ref_max);
        }
        let m = EpochMetrics {
            epoch,
            updates: agent.updates(),
            epoch_secs: t0.elapsed().as_secs_f64(),
            rollout: stats,
            model_pool_rows: model.len(),
            train,
            eval_return_mean: ret_mean,
            eval_return_std: ret_std,
            eval_length_mean: len_mean,
            eval_normalized_score: score,
            refreshed: false,
        };
        csv.push_str(&m.csv_row());
        csv.push('\n');
        write_atomic(&metrics_path, csv.as_bytes())?;
        observer.on_epoch(&m, cfg);
        epochs.push(m);
    }
    agent.save(&run_dir.join("checkpoints/agent.safetensors"))?;
    let last = epochs.last();
    let sidecar = serde_json::json!({
        "algo": algo,
        "epochs": cfg.epochs,
        "updates": agent.updates(),
        "seed": cfg.seed,
        "eval/normalized_score": last.map(|m| m.eval_normalized_score).filter(|x| x.is_finite()),
    });
    let side = run_dir.join("checkpoints/agent.json");
    write_atomic(&side, serde_json::to_string_pretty(&sidecar).unwrap_or_default().as_bytes())?;
    Ok((agent, epochs))
}

/// A D4RL dataset kind that MOPO's per-task table has a row for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// `*-random`.
    Random,
    /// `*-medium`.
    Medium,
    /// `*-medium-replay` (v0 file names: `*_mixed`).
    MediumReplay,
    /// `*-medium-expert`.
    MediumExpert,
}

impl DatasetKind {
    /// All kinds.
    pub const ALL: [DatasetKind; 4] = [
        DatasetKind::Random,
        DatasetKind::Medium,
        DatasetKind::MediumReplay,
        DatasetKind::MediumExpert,
    ];

    /// The D4RL spelling (`medium-replay`).
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Random => "random",
            DatasetKind::Medium => "medium",
            DatasetKind::MediumReplay => "medium-replay",
            DatasetKind::MediumExpert => "medium-expert",
        }
    }

    /// Parses a kind name (`medium-replay`, `medium_replay`, `mixed`, …).
    pub fn parse(s: &str) -> Option<DatasetKind> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "random" => Some(DatasetKind::Random),
            "medium" => Some(DatasetKind::Medium),
            "medium-replay" | "mixed" => Some(DatasetKind::MediumReplay),
            "medium-expert" => Some(DatasetKind::MediumExpert),
            _ => None,
        }
    }

    /// The kind in a dataset file or folder name: `hopper-medium-v2.hdf5` → `Medium`,
    /// `walker_mixed.hdf5` → `MediumReplay`, `mujoco/hopper/medium-expert-v0` →
    /// `MediumExpert`. The task prefix and a `-vN` suffix are dropped; anything else
    /// (`full-replay`, `expert`, a custom name) is `None`.
    pub fn from_file_name(path: &Path) -> Option<DatasetKind> {
        let stem = path.file_stem()?.to_str()?.to_ascii_lowercase().replace('_', "-");
        let mut rest = stem.as_str();
        for prefix in
            ["halfcheetah-", "half-cheetah-", "cheetah-", "hopper-", "walker2d-", "walker-"]
        {
            if let Some(r) = rest.strip_prefix(prefix) {
                rest = r;
                break;
            }
        }
        if let Some((head, v)) = rest.rsplit_once("-v")
            && !v.is_empty()
            && v.bytes().all(|b| b.is_ascii_digit())
        {
            rest = head;
        }
        DatasetKind::parse(rest)
    }
}

/// MOPO's per-task rollout horizon `H` and penalty coefficient λ, from the official configs
/// `tianheyu927/mopo` `examples/config/d4rl/<task>_<kind>.py` (commit `3d632fc`; the table
/// is in `docs/ALGORITHM.md`).
pub fn mopo_row(task: maple_env::Task, kind: DatasetKind) -> (usize, f32) {
    use DatasetKind::*;
    use maple_env::Task::*;
    match (task, kind) {
        (Hopper, Random) => (5, 1.0),
        (Hopper, Medium) => (5, 5.0),
        (Hopper, MediumReplay) => (5, 1.0),
        (Hopper, MediumExpert) => (5, 1.0),
        (Walker2d, Random) => (1, 1.0),
        (Walker2d, Medium) => (5, 5.0),
        (Walker2d, MediumReplay) => (1, 1.0),
        (Walker2d, MediumExpert) => (1, 2.0),
        (HalfCheetah, Random) => (5, 0.5),
        (HalfCheetah, Medium) => (1, 1.0),
        (HalfCheetah, MediumReplay) => (5, 1.0),
        (HalfCheetah, MediumExpert) => (5, 5.0),
    }
}

/// MOPO's own settings on `base` (budget, batch, evaluation and networks are kept):
/// `H` and λ from [`mopo_row`], MOPO's penalty (`max_k ‖σ_k‖₂` over all members, reward
/// included, **no clip**: `penalty_clip = f32::MAX`), no reward clip, no state clip, MOPO's
/// termination functions, a fresh elite per sample per step, target entropy −3
/// (`examples/config/d4rl/base.py`). The ensemble (7 members, 5 elites) is the caller's.
pub fn mopo_config(base: &MapleConfig, task: maple_env::Task, kind: DatasetKind) -> MapleConfig {
    let (horizon, lambda) = mopo_row(task, kind);
    MapleConfig {
        horizon,
        lambda,
        penalty_clip: f32::MAX,
        penalty: maple_dynamics::Penalty::MaxStdNorm { members: maple_dynamics::MemberSet::All },
        reward_clip: crate::rollout::RewardClip::None,
        state_clip: false,
        termination: maple_env::termination::Variant::Mopo,
        model_choice: crate::rollout::ModelChoice::PerStep,
        target_entropy: -3.0,
        ..base.clone()
    }
}

/// MOPO's ensemble size (`num_networks = 7`, `num_elites = 5`).
pub const MOPO_MEMBERS: usize = 7;

#[cfg(test)]
mod tests {
    use super::*;
    use maple_env::Task;

    #[test]
    fn dataset_kinds_from_file_names() {
        let k = |p: &str| DatasetKind::from_file_name(Path::new(p));
        assert_eq!(k("data/hopper-medium-v2.hdf5"), Some(DatasetKind::Medium));
        assert_eq!(k("hopper-medium-replay-v2.hdf5"), Some(DatasetKind::MediumReplay));
        assert_eq!(k("walker_mixed.hdf5"), Some(DatasetKind::MediumReplay));
        assert_eq!(k("halfcheetah_medium_expert.hdf5"), Some(DatasetKind::MediumExpert));
        assert_eq!(k("/x/mujoco/hopper/random-v0"), Some(DatasetKind::Random));
        assert_eq!(k("hopper-full-replay-v2.hdf5"), None);
        assert_eq!(k("hopper-expert-v2.hdf5"), None);
        assert_eq!(k("mine.npz"), None);
    }

    #[test]
    fn mopo_rows_and_config() {
        assert_eq!(mopo_row(Task::Hopper, DatasetKind::Medium), (5, 5.0));
        assert_eq!(mopo_row(Task::Walker2d, DatasetKind::MediumExpert), (1, 2.0));
        let c = mopo_config(&MapleConfig::paper(), Task::HalfCheetah, DatasetKind::Random);
        assert_eq!((c.horizon, c.lambda), (5, 0.5));
        assert!(c.validate().is_ok());
        assert!(!c.state_clip);
        assert_eq!(c.reward_clip, crate::rollout::RewardClip::None);
    }
}

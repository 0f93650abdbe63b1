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
    /// `mopo`.
    pub algo: String,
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
pub fn train(
    cfg: &MapleConfig,
    traj: &Trajectories,
    ensemble: &Ensemble,
    env: &MujocoConfig,
    dataset: &str,
    run_dir: &Path,
    observer: &mut dyn MapleObserver,
) -> Result<(Sac, Vec<EpochMetrics>), MapleError> {
    cfg.validate()?;
    let task = env.task;
    let (s, a) = crate::maple::check_dims(task, traj, ensemble)?;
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

    let bounds = RolloutBounds::from_transitions(t);
    let rcfg = cfg.rollout_config(task);
    let mut scfg = SacConfig::new(s, a);
    scfg.hidden = cfg.mlp_hidden.clone();
    scfg.batch_size = cfg.batch_rows;
    let resolved = MopoResolvedConfig {
        algo: "mopo".into(),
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
        env_pool.sample_starts(&mut rng_starts, &mut starts)?;
        let stats = {
            let mut m = EnsembleModel::new(ensemble, cfg.penalty);
            rollout(
                &mut SacPolicy(&agent),
                &mut m,
                &starts,
                &rcfg,
                &bounds,
                &mut rng_roll,
                &mut windows,
            )?
        };
        for k in 0..windows.rows * cfg.horizon {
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
        "algo": "mopo",
        "epochs": cfg.epochs,
        "updates": agent.updates(),
        "seed": cfg.seed,
        "eval/normalized_score": last.map(|m| m.eval_normalized_score).filter(|x| x.is_finite()),
    });
    let side = run_dir.join("checkpoints/agent.json");
    write_atomic(&side, serde_json::to_string_pretty(&sidecar).unwrap_or_default().as_bytes())?;
    Ok((agent, epochs))
}

//! The `maple_epoch` benchmark: one MAPLE epoch at the paper's defaults, phase by phase, on
//! synthetic Hopper-shaped data (obs 11, act 3) and an essentially untrained ensemble.
//!
//! Setup (not timed): 200,000 transitions in trajectories of 100–1000 steps; a 20-member
//! 4 × 200 swish ensemble fitted for one epoch on the first 2,000 transitions (seven steps:
//! near-random weights; fitting is measured by the dynamics benchmark); the context SAC of
//! `RunConfig::paper()` (GRU 128, embedding 16, [256, 256]); the env pool of the data and a
//! 250,000-row model pool.
//!
//! Phases, in the order of `maple_train::maple::train`:
//! * `refresh` — both extractors' hidden states recomputed over every whole trajectory (the
//!   loop does it before epoch 0 and every 4 epochs; the epoch total counts a quarter of it);
//! * `rollout` — 50,000 starts drawn from the env pool, rolled `H = 10` steps (policy GRU
//!   step + embedding + actor, then the 14 elites on every row, the max-std-norm penalty over
//!   the elites, clips, termination: the `paper` preset), pushed into the model pool; then the
//!   same rollout with every member predicted and the penalty over all 20 (`official`). Also
//!   timed alone: one policy step and one ensemble prediction on all rows, all members and
//!   elites only (the products of a step);
//! * `updates` — `mixed batch (5 % real) + ContextSac::update`, batch 256 windows × 10. A few
//!   warm-up updates, then `N` timed ones; the epoch's 1,000 are **extrapolated** as
//!   `1000 × mean`.
//!
//! Peak RSS is the process's `VmHWM` after all phases, with the model pool filled to its
//! 250,000 rows (as from the fifth epoch on).

use std::time::Instant;

use anyhow::{Context, Result};
use maple_agents::context_sac::ContextSac;
use maple_core::Rng;
use maple_data::pools::REFRESH_BATCH_TRAJECTORIES;
use maple_data::{
    EnvPool, Extractor, PoolDims, RolloutStarts, SegmentOptions, SequenceBatch, SequencePool,
    Trajectories, Transitions, sample_mixed, segment,
};
use maple_dynamics::{
    DynamicsConfig, Ensemble, MemberSet, Penalty, Prediction, Silent, TrainingData, fit,
};
use maple_env::Task;
use maple_train::config::RunConfig;
use maple_train::rollout::{
    ContextSacPolicy, EnsembleModel, RolloutBounds, RolloutPolicy, StepInput, rollout,
};

/// Transitions the ensemble is fitted on (one epoch), enough for its rollouts to survive
/// about as long as a fitted model's do.
const FIT_ROWS: usize = 10_000;
/// Epochs of that fit.
const FIT_EPOCHS: usize = 4;

/// Sizes of the benchmark (the paper's unless overridden for a quick run).
#[derive(Clone, Copy, Debug)]
pub struct EpochSizes {
    /// Transitions of the synthetic dataset (200,000).
    pub transitions: usize,
    /// Rollout starts (50,000).
    pub rollout_rows: usize,
    /// Timed updates (the epoch's 1,000 are extrapolated from them).
    pub timed_updates: usize,
    /// Untimed updates before them.
    pub warmup_updates: usize,
    /// Updates per epoch (1,000).
    pub updates_per_epoch: usize,
}

/// What each phase took, in seconds unless the name says otherwise.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EpochTimes {
    /// Data generation, ensemble fit, agent and pools (not part of an epoch).
    pub setup_s: f64,
    /// Both extractors' hidden refresh over the whole env pool.
    pub refresh_s: f64,
    /// Drawing the rollout starts.
    pub starts_s: f64,
    /// The `H`-step rollout of every start.
    pub rollout_s: f64,
    /// Pushing the windows into the model pool.
    pub push_s: f64,
    /// One policy step on all rollout rows, alone.
    pub policy_step_s: f64,
    /// One all-member ensemble prediction on all rollout rows, alone.
    pub ensemble_step_s: f64,
    /// The same prediction for the elites only (what the `paper` preset's rollout computes).
    pub ensemble_elites_step_s: f64,
    /// The rollout again with the penalty over all members (the `official` preset's
    /// `MemberSet::All`, every member predicted), in the same process.
    pub rollout_all_members_s: f64,
    /// Median ms of one `sample_mixed` + update.
    pub update_median_ms: f64,
    /// Mean ms of the same.
    pub update_mean_ms: f64,
    /// Mean ms of `sample_mixed` alone.
    pub sample_mean_ms: f64,
    /// Timed updates.
    pub timed_updates: usize,
    /// `updates_per_epoch × update_mean_ms` (extrapolated).
    pub updates_s: f64,
    /// `starts + rollout + push + updates + refresh / 4`.
    pub epoch_s: f64,
    /// `VmHWM` at the end, MB.
    pub peak_rss_mb: f64,
    /// Valid fraction of the rollout entries (sanity).
    pub rollout_valid_frac: f64,
    /// Mean critic loss of the timed updates (sanity: finite).
    pub qf1_loss_mean: f64,
    /// Mean valid window entries per timed update (of `batch_rows × horizon`).
    pub update_valid_mean: f64,
    /// Ensemble members the rollout predicts per step (the elites under the `paper` preset).
    pub members_predicted: usize,
    /// The timed updates' parts ([`ContextSac::set_profiling`]), seconds summed over them.
    pub update_profile: maple_agents::context_sac::UpdateProfile,
}

fn vm_hwm_mb() -> f64 {
    let read = || -> Option<f64> {
        let s = std::fs::read_to_string("/proc/self/status").ok()?;
        let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    };
    read().unwrap_or(f64::NAN)
}

/// `n` Hopper-shaped transitions in trajectories of 100–1000 steps (consecutive within a
/// trajectory, a jump between trajectories), seeded.
pub fn hopper_like(n: usize, seed: u64) -> Trajectories {
    let (s, a) = (11usize, 3usize);
    let mut rng = Rng::new(seed);
    let fresh = |rng: &mut Rng, o: &mut [f32]| {
        o[0] = 1.25 + 0.05 * rng.normal();
        o[1] = 0.05 * rng.normal();
        for v in &mut o[2..] {
            *v = 0.5 * rng.normal();
        }
    };
    let mut observations = vec![0.0f32; n * s];
    let mut next_observations = vec![0.0f32; n * s];
    let mut left = 0usize;
    let mut cur = vec![0.0f32; s];
    for i in 0..n {
        if left == 0 {
            left = 100 + rng.below(901);
            fresh(&mut rng, &mut cur);
        }
        observations[i * s..(i + 1) * s].copy_from_slice(&cur);
        left -= 1;
        if left == 0 {
            // The next trajectory starts elsewhere: this row's next observation is its own
            // continuation, which the next row will not equal.
            for v in cur.iter_mut() {
                *v += 0.01 * rng.normal();
            }
        } else {
            for (j, v) in cur.iter_mut().enumerate() {
                *v += if j < 2 { 0.002 } else { 0.05 } * rng.normal();
            }
        }
        next_observations[i * s..(i + 1) * s].copy_from_slice(&cur);
    }
    let t = Transitions {
        obs_dim: s,
        act_dim: a,
        actions: (0..n * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect(),
        rewards: (0..n).map(|_| 3.0 + 0.5 * rng.normal()).collect(),
        observations,
        next_observations,
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    };
    segment(t, SegmentOptions::reference())
}

/// Everything one epoch needs, built once.
struct Bench {
    /// The dataset stays alive as in a training run (its memory counts in the peak).
    _traj: Trajectories,
    ensemble: Ensemble,
    agent: ContextSac,
    cfg: RunConfig,
    bounds: RolloutBounds,
    env_pool: EnvPool,
    model_pool: SequencePool,
    starts: RolloutStarts,
    windows: SequenceBatch,
    batch: SequenceBatch,
    root: Rng,
}

impl Bench {
    fn new(sizes: &EpochSizes) -> Result<Self> {
        let task = Task::Hopper;
        let traj = hopper_like(sizes.transitions, 0);
        let t = &traj.transitions;
        let fit_rows = FIT_ROWS.min(t.len());
        let small = Transitions {
            obs_dim: t.obs_dim,
            act_dim: t.act_dim,
            observations: t.observations[..fit_rows * t.obs_dim].to_vec(),
            actions: t.actions[..fit_rows * t.act_dim].to_vec(),
            next_observations: t.next_observations[..fit_rows * t.obs_dim].to_vec(),
            rewards: t.rewards[..fit_rows].to_vec(),
            terminals: t.terminals[..fit_rows].to_vec(),
            timeouts: t.timeouts[..fit_rows].to_vec(),
            source_rows: (0..fit_rows).collect(),
        };
        let dcfg = DynamicsConfig { max_epochs: Some(FIT_EPOCHS), ..DynamicsConfig::default() };
        let data = TrainingData::from_transitions(&small, false).context("ensemble data")?;
        let (ensemble, _) = fit(&data, &dcfg, &mut Silent).context("one-epoch ensemble fit")?;
        let mut cfg = RunConfig::paper();
        cfg.model.rollout_batch = sizes.rollout_rows;
        cfg.schedule.updates_per_epoch = sizes.updates_per_epoch;
        let bounds = RolloutBounds::from_transitions(t);
        let acfg = maple_train::algos::maple::agent_config(&cfg, task, &bounds);
        let root = Rng::new(cfg.schedule.seed);
        let agent = ContextSac::new(acfg, &mut root.fork(1)).context("context SAC")?;
        let dims =
            PoolDims { hidden: cfg.context.rnn_hidden, ..PoolDims::new(11, 3, cfg.model.horizon) };
        let env_pool = EnvPool::new(&traj, dims).context("env pool")?;
        let model_pool =
            SequencePool::new(dims, cfg.model.model_pool_rows).context("model pool")?;
        Ok(Bench {
            starts: RolloutStarts::new(dims, cfg.model.rollout_batch),
            windows: SequenceBatch::new(dims, cfg.model.rollout_batch),
            batch: SequenceBatch::new(dims, cfg.sac.batch_rows),
            _traj: traj,
            ensemble,
            agent,
            cfg,
            bounds,
            env_pool,
            model_pool,
            root,
        })
    }

    fn refresh(&mut self) -> Result<f64> {
        let t0 = Instant::now();
        for which in [Extractor::Policy, Extractor::Value] {
            let mut enc = self.agent.encoder(which);
            self.env_pool.refresh_hidden(which, REFRESH_BATCH_TRAJECTORIES, &mut enc)?;
        }
        Ok(t0.elapsed().as_secs_f64())
    }

    /// Starts, rollout, push into the model pool, with `self`'s buffers or, for `small`, a
    /// 2,000-row rollout in fresh ones; returns (starts, rollout, push) seconds and the valid
    /// fraction.
    fn rollout(&mut self, small: bool, penalty: Penalty) -> Result<(f64, f64, f64, f64)> {
        let rcfg = self.cfg.rollout_config(Task::Hopper);
        let dims = self.windows.dims;
        let (mut own_starts, mut own_windows);
        let (starts, windows) = if small {
            own_starts = RolloutStarts::new(dims, 2000.min(self.starts.n));
            own_windows = SequenceBatch::new(dims, own_starts.n);
            (&mut own_starts, &mut own_windows)
        } else {
            (&mut self.starts, &mut self.windows)
        };
        let t0 = Instant::now();
        self.env_pool.sample_starts(&mut self.root.fork(2), starts)?;
        let t1 = Instant::now();
        let stats = {
            let mut policy = ContextSacPolicy::new(&self.agent);
            let mut model = EnsembleModel::new(&self.ensemble, penalty);
            rollout(
                &mut policy,
                &mut model,
                starts,
                &rcfg,
                &self.bounds,
                &mut self.root.fork(3),
                windows,
            )?
        };
        let t2 = Instant::now();
        self.model_pool.push(windows)?;
        let t3 = Instant::now();
        let frac = stats.valid_steps as f64 / (stats.rows * rcfg.horizon).max(1) as f64;
        Ok(((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), (t3 - t2).as_secs_f64(), frac))
    }

    /// One policy step, one all-member and one elites-only ensemble prediction on all starts,
    /// alone.
    fn step_parts(&mut self) -> Result<(f64, f64, f64)> {
        let n = self.starts.n;
        let (a, d) = (3, self.cfg.context.rnn_hidden);
        let mut act = vec![0.0f32; n * a];
        let mut hid = vec![0.0f32; n * d];
        let mut policy = ContextSacPolicy::new(&self.agent);
        let mut rng = self.root.fork(7);
        let t0 = Instant::now();
        let input = StepInput {
            obs: &self.starts.observations,
            last_action: &self.starts.last_actions,
            last_reward: &self.starts.last_rewards,
            hidden: &self.starts.policy_hidden,
            n,
        };
        policy.act_batch(input, &mut rng, &mut act, &mut hid);
        let t1 = Instant::now();
        let mut pred = Prediction::with_capacity(self.ensemble.members(), n, 14, 12);
        self.ensemble.predict_into(&self.starts.observations, &act, n, &mut pred)?;
        let t2 = Instant::now();
        let elites = self.ensemble.elites().to_vec();
        self.ensemble.predict_members_into(
            &self.starts.observations,
            &act,
            n,
            &elites,
            &mut pred,
        )?;
        Ok(((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), t2.elapsed().as_secs_f64()))
    }

    /// `warmup` then `timed` updates, the agent timing its parts from the first timed one on
    /// (`ContextSac::profile`); returns (median ms, mean ms, mean sampling ms, mean qf1 loss,
    /// mean valid entries).
    fn updates(&mut self, warmup: usize, timed: usize) -> Result<(f64, f64, f64, f64, f64)> {
        let mut rng_batch = self.root.fork(4);
        let mut rng_update = self.root.fork(5);
        let mut times = Vec::with_capacity(timed);
        let (mut sample_s, mut qf1, mut valid) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..warmup + timed {
            if k == warmup {
                self.agent.set_profiling(true);
            }
            let t0 = Instant::now();
            sample_mixed(
                &self.env_pool,
                &self.model_pool,
                self.cfg.sac.batch_rows,
                self.cfg.sac.real_ratio,
                &mut rng_batch,
                &mut self.batch,
            )?;
            let t1 = Instant::now();
            let m = self.agent.update(&self.batch, &mut rng_update)?;
            if k >= warmup {
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                sample_s += (t1 - t0).as_secs_f64();
                qf1 += m.qf1_loss as f64;
                valid += m.valid as f64;
            }
        }
        let n = times.len().max(1) as f64;
        let mean = times.iter().sum::<f64>() / n;
        times.sort_by(f64::total_cmp);
        let median = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
        Ok((median, mean, sample_s * 1e3 / n, qf1 / n, valid / n))
    }
}

/// Which phases to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The hidden refresh.
    Refresh,
    /// Starts + rollout + push (+ the step parts).
    Rollout,
    /// The updates.
    Updates,
}

impl Phase {
    /// All phases, in the order the epoch runs them (refresh first, as before epoch 0).
    pub const ALL: [Phase; 3] = [Phase::Refresh, Phase::Rollout, Phase::Updates];

    /// The workload name (shared with the PyTorch script).
    pub fn name(self) -> &'static str {
        match self {
            Phase::Refresh => "maple_refresh",
            Phase::Rollout => "maple_rollout",
            Phase::Updates => "maple_updates",
        }
    }
}

/// Runs the selected phases in order, calling `after(phase, &times)` after each (the caller
/// runs the PyTorch phase there, so both sides interleave).
pub fn run(
    sizes: &EpochSizes,
    phases: &[Phase],
    mut after: impl FnMut(Phase, &EpochTimes) -> Result<()>,
) -> Result<EpochTimes> {
    let t0 = Instant::now();
    let mut b = Bench::new(sizes)?;
    let mut out = EpochTimes { setup_s: t0.elapsed().as_secs_f64(), ..EpochTimes::default() };
    if phases.first() != Some(&Phase::Refresh) {
        // The loop refreshes once before epoch 0: the rollout needs stored hidden states.
        b.refresh()?;
    }
    for &ph in phases {
        match ph {
            Phase::Refresh => out.refresh_s = b.refresh()?,
            Phase::Rollout => {
                let (st, ro, pu, frac) = b.rollout(false, b.cfg.model.penalty)?;
                (out.starts_s, out.rollout_s, out.push_s, out.rollout_valid_frac) =
                    (st, ro, pu, frac);
                let elites_only =
                    b.cfg.model.penalty == Penalty::MaxStdNorm { members: MemberSet::Elites };
                out.members_predicted =
                    if elites_only { b.ensemble.elites().len() } else { b.ensemble.members() };
                let all = Penalty::MaxStdNorm { members: MemberSet::All };
                out.rollout_all_members_s = b.rollout(false, all)?.1;
                (out.policy_step_s, out.ensemble_step_s, out.ensemble_elites_step_s) =
                    b.step_parts()?;
                // Fill the model pool as after five epochs (250,000 rows), so that the peak
                // RSS is the steady state's (untouched pool pages are not resident).
                while b.model_pool.len() < b.model_pool.capacity() {
                    b.model_pool.push(&b.windows)?;
                }
            }
            Phase::Updates => {
                if b.model_pool.is_empty() {
                    // Updates alone: fill the model pool from a small rollout (not timed).
                    b.rollout(true, b.cfg.model.penalty)?;
                }
                let (med, mean, samp, q, valid) =
                    b.updates(sizes.warmup_updates, sizes.timed_updates)?;
                (out.update_median_ms, out.update_mean_ms, out.sample_mean_ms, out.qf1_loss_mean) =
                    (med, mean, samp, q);
                out.update_valid_mean = valid;
                // The timed updates' parts (the clock was switched on after the warm-up).
                out.update_profile = b.agent.profile();
                out.timed_updates = sizes.timed_updates;
                out.updates_s = mean * sizes.updates_per_epoch as f64 / 1e3;
            }
        }
        after(ph, &out)?;
    }
    out.epoch_s = out.starts_s + out.rollout_s + out.push_s + out.updates_s + out.refresh_s / 4.0;
    out.peak_rss_mb = vm_hwm_mb();
    Ok(out)
}

//! One training process of [`train`](super::train): the environment step, the updates, the
//! evaluations and the checkpoints, in the loop's order.

use std::time::Instant;

use maple_agents::sac::{Batch, ReplayBuffer, Sac};
use maple_core::Rng;
use maple_env::Env;
use maple_env::mujoco::{MujocoConfig, MujocoEnv, VecEnv};

use super::state::{self, Identity, Parts, Resumed};
use super::{
    Checkpointing, Control, Event, Observer, OnlineSacConfig, OnlineSacError, Progress, Trained,
    TransitionLog, evaluate, finish, uniform_log_prob,
};

/// Where and as what a session saves its checkpoints.
pub(super) struct Saving<'a> {
    pub(super) checkpointing: &'a Checkpointing,
    pub(super) identity: &'a Identity,
}

impl Saving<'_> {
    /// The first step at or after which the next checkpoint is due, seen from `step`.
    fn next_due(&self, step: usize) -> usize {
        let every = self.checkpointing.every.max(1);
        (step / every + 1) * every
    }
}

/// The state of one training process between environment steps.
pub(super) struct Session<'a> {
    cfg: &'a OnlineSacConfig,
    task: maple_env::Task,
    agent: Sac,
    buf: ReplayBuffer,
    log: Option<TransitionLog>,
    /// Exploration and update noise.
    rng: Rng,
    /// The training environment's resets.
    env_rng: Rng,
    /// The reset generator as it was before the last reset: a checkpoint is taken at an episode
    /// end and holds this, so the resumed process starts the same episode from a fresh
    /// environment.
    env_rng_at_reset: Rng,
    progress: Progress,
    env: MujocoEnv,
    venv: VecEnv,
    batch: Batch,
    obs: Vec<f32>,
    /// The return of the episode so far.
    episode_return: f64,
    started: Instant,
}

impl<'a> Session<'a> {
    /// Builds the environments around a fresh or resumed state and resets the training one.
    pub(super) fn open(
        run: Resumed,
        env_cfg: &MujocoConfig,
        cfg: &'a OnlineSacConfig,
    ) -> Result<Self, OnlineSacError> {
        let started = Instant::now();
        let mut env = MujocoEnv::new(env_cfg.clone())?;
        let venv = VecEnv::new(env_cfg, cfg.eval_envs.max(1))?;
        let (s, a) = (env_cfg.task.obs_dim(), env_cfg.task.act_dim());
        let Resumed { agent, buf, log, rng, mut env_rng, progress, complete: _ } = run;
        let env_rng_at_reset = env_rng.clone();
        let obs = env.reset(&mut env_rng);
        Ok(Session {
            cfg,
            task: env_cfg.task,
            agent,
            buf,
            log,
            rng,
            env_rng,
            env_rng_at_reset,
            progress,
            env,
            venv,
            batch: Batch::new(cfg.sac.batch_size, s, a),
            obs,
            episode_return: 0.0,
            started,
        })
    }

    /// Steps until `total_steps` or until the observer stops the run (then `true`).
    pub(super) fn run(
        &mut self,
        eval_root: &Rng,
        saving: Option<&Saving>,
        observer: &mut dyn Observer,
    ) -> Result<bool, OnlineSacError> {
        let mut next_checkpoint = saving.map(|s| s.next_due(self.progress.step));
        while self.progress.step < self.cfg.total_steps {
            let finished = self.explore();
            self.learn();
            let step = self.progress.step;
            let mut stop = observer.on_event(Event::Step {
                step,
                episode_return: finished,
                metrics: self.progress.metrics.as_ref(),
            }) == Control::Stop;
            let total = self.cfg.total_steps;
            if self.cfg.eval_every > 0
                && (step.is_multiple_of(self.cfg.eval_every) || step == total)
            {
                stop |= self.evaluate(eval_root, observer) == Control::Stop;
            }
            if stop {
                return Ok(true);
            }
            if let (Some(s), Some(due)) = (saving, next_checkpoint)
                && finished.is_some()
                && step >= due
                && step < total
            {
                let mut p = self.progress.clone();
                p.wall_s += self.started.elapsed().as_secs_f64();
                self.save(s, &p, false)?;
                next_checkpoint = Some(s.next_due(step));
                observer.on_event(Event::Checkpoint { step });
            }
        }
        Ok(false)
    }

    /// One environment step: a uniform action before `start_steps`, then a sampled one; the
    /// transition into the log and the replay buffer; a reset at an episode end, whose return
    /// it gives.
    fn explore(&mut self) -> Option<f64> {
        let a = self.task.act_dim();
        let (act, logp) = if self.progress.step < self.cfg.start_steps {
            ((0..a).map(|_| self.rng.uniform_range(-1.0, 1.0)).collect(), uniform_log_prob(a))
        } else {
            let (act, lp) = self.agent.act(&self.obs, 1, false, &mut self.rng);
            (act, lp[0])
        };
        if let Some(l) = self.log.as_mut() {
            l.push_state(&self.env);
        }
        let r = self.env.step_raw(&act);
        if let Some(l) = self.log.as_mut() {
            l.push(&self.obs, &act, logp, &r);
        }
        self.buf.push(&self.obs, &act, r.reward as f32, &r.obs, r.terminated);
        self.episode_return += r.reward;
        let done = r.done();
        self.obs = if done {
            self.env_rng_at_reset = self.env_rng.clone();
            self.env.reset(&mut self.env_rng)
        } else {
            r.obs
        };
        self.progress.step += 1;
        done.then(|| {
            let finished = self.episode_return;
            self.progress.train_return = finished;
            self.episode_return = 0.0;
            finished
        })
    }

    /// `updates_per_step` SAC updates every `update_every` steps after `start_steps`.
    fn learn(&mut self) {
        let (step, cfg) = (self.progress.step, self.cfg);
        if step > cfg.start_steps && step % cfg.update_every.max(1) == 0 {
            for _ in 0..cfg.updates_per_step {
                self.buf.sample(self.cfg.sac.batch_size, &mut self.rng, &mut self.batch);
                self.progress.metrics = Some(self.agent.update(&self.batch, &mut self.rng));
            }
        }
    }

    /// Evaluates the deterministic policy on fresh episodes (`eval_root.fork(index)`), records
    /// it and tells the observer.
    fn evaluate(&mut self, eval_root: &Rng, observer: &mut dyn Observer) -> Control {
        let episodes = self.cfg.eval_episodes;
        let report =
            evaluate(&self.agent, &mut self.venv, episodes, &eval_root.fork(self.progress.evals));
        self.progress.evals += 1;
        let wall_s = self.progress.wall_s + self.started.elapsed().as_secs_f64();
        let new_medium =
            self.progress.record_eval(&self.agent, &report, wall_s, self.cfg.medium_return);
        observer.on_event(Event::Eval {
            step: self.progress.step,
            report: &report,
            curve: &self.progress.curve,
            new_medium,
            agent: &self.agent,
            log: self.log.as_ref(),
        })
    }

    /// Writes the whole state with `progress` as its totals.
    fn save(&self, s: &Saving, progress: &Progress, complete: bool) -> Result<(), OnlineSacError> {
        let parts = Parts {
            agent: &self.agent,
            buf: &self.buf,
            log: self.log.as_ref(),
            rng: &self.rng,
            env_rng: &self.env_rng_at_reset,
            progress,
            complete,
        };
        state::save(&s.checkpointing.dir, s.identity, self.task, &parts)
    }

    /// Adds this process's time, saves the completed run (unless it was stopped) and returns
    /// the outcome.
    pub(super) fn close(
        mut self,
        saving: Option<&Saving>,
        stopped: bool,
        observer: &mut dyn Observer,
        resumed_at: Option<usize>,
    ) -> Result<Trained, OnlineSacError> {
        self.progress.wall_s += self.started.elapsed().as_secs_f64();
        if let (Some(s), false) = (saving, stopped) {
            self.save(s, &self.progress, true)?;
            observer.on_event(Event::Checkpoint { step: self.progress.step });
        }
        Ok(finish(self.agent, self.log, self.progress, resumed_at))
    }
}

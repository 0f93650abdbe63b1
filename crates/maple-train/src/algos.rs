//! The offline algorithms on the run driver: [`maple`] (the context-aware SAC of Algorithm 1),
//! [`sac`] (plain SAC: `mopo`, `mopo-loose`, `sac-offline`; with CQL's term `cql` and `combo`;
//! with [`mobile`]'s penalty `mobile`) and [`model_free`] ([`td3bc`], [`iql`]). This module is the only place
//! that turns an [`Algo`] into code: [`resolve`] picks each algorithm's agent settings,
//! [`build`] its [`Algorithm`], and [`train`] runs resolve → build → [`run::drive`]. (The
//! per-task table an algorithm starts from is configuration: [`crate::config::resolve_loop`].)

use std::path::Path;

use maple_core::Rng;
use maple_data::Trajectories;
use maple_dynamics::{DynamicsConfig, Ensemble};
use maple_env::Task;

use crate::config::{AgentKind, Algo, DatasetKind, RunConfig, check_data_dims, check_dims};
use crate::env::EnvConfig;
use crate::error::RunError;
use crate::rollout::RolloutBounds;
use crate::run::{self, AgentConfig, Algorithm, Observer, ResolvedConfig, RunOptions, RunOutcome};

pub mod iql;
pub mod maple;
pub mod mobile;
pub mod model_free;
pub mod sac;
pub mod td3bc;

/// What an algorithm is built from besides its settings.
pub struct RunInputs<'a> {
    /// The segmented real trajectories.
    pub traj: &'a Trajectories,
    /// The fitted ensemble on the same data (required unless the algorithm is model-free:
    /// `sac-offline`, `td3bc`, `iql`, `cql`).
    pub ensemble: Option<&'a Ensemble>,
    /// The task (its widths, the per-task constants already in the settings, the D4RL scores).
    pub task: Task,
    /// The evaluation environment: the task's MuJoCo simulation, or a probe of its shape.
    pub env: &'a EnvConfig,
    /// Labels `config.toml`'s `dataset`.
    pub dataset: &'a str,
    /// Recorded as `config.toml`'s `[dynamics]`.
    pub dynamics: Option<DynamicsConfig>,
    /// Recorded as `config.toml`'s `mopo_kind`.
    pub mopo_kind: Option<DatasetKind>,
}

/// The config `algo` runs with on `inputs`, validated (data and ensemble dims included): the
/// settings, the rollout settings, the data's clip ranges and the agent's settings.
pub fn resolve(
    algo: Algo,
    cfg: &RunConfig,
    inputs: &RunInputs,
) -> Result<ResolvedConfig, RunError> {
    cfg.validate()?;
    match (algo.varibad(), cfg.context.vae.is_some()) {
        (true, false) => {
            return Err(RunError::Config {
                field: "vae",
                value: "absent".into(),
                why: "varibad-maple and varibad train VariBAD's auxiliary task: the settings need \
                      its [settings.vae] table (config::resolve_loop adds the defaults)",
            });
        }
        (false, true) => {
            return Err(RunError::Config {
                field: "vae",
                value: algo.name().into(),
                why: "only varibad-maple and varibad train the auxiliary task: drop [settings.vae]",
            });
        }
        _ => {}
    }
    let task = inputs.task;
    check_env(task, inputs.env)?;
    match (algo.uses_model(), inputs.ensemble) {
        (true, Some(e)) => {
            check_dims(task, inputs.traj, e)?;
        }
        (true, None) => return Err(RunError::NoEnsemble { algo: algo.name() }),
        (false, _) => {
            check_data_dims(task, inputs.traj)?;
        }
    }
    let mut bounds = RolloutBounds::from_transitions(&inputs.traj.transitions);
    if !cfg.model.state_clip {
        bounds = RolloutBounds::unbounded(task.obs_dim(), bounds.reward_min, bounds.reward_max);
    }
    let agent = match algo.agent() {
        AgentKind::Context => AgentConfig::Context(maple::agent_config(cfg, task, &bounds)),
        AgentKind::Sac => AgentConfig::Plain(sac::agent_config(cfg, task)),
        AgentKind::Td3Bc => AgentConfig::Td3Bc(td3bc::agent_config(cfg, task)?),
        AgentKind::Iql => AgentConfig::Iql(iql::agent_config(cfg, task)?),
    };
    Ok(ResolvedConfig {
        algo,
        task,
        dataset: inputs.dataset.into(),
        mopo_kind: inputs.mopo_kind,
        settings: cfg.clone(),
        rollout: algo.uses_model().then(|| cfg.rollout_config(task)),
        agent,
        bounds,
        env: inputs.env.clone(),
        dynamics: inputs.dynamics.clone(),
    })
}

/// The evaluation environment must be `task`'s simulation or of its widths.
fn check_env(task: Task, env: &EnvConfig) -> Result<(), RunError> {
    let simulates_other = env.task().is_some_and(|t| t != task);
    if simulates_other || env.dims() != (task.obs_dim(), task.act_dim()) {
        return Err(RunError::EnvMismatch { task, env: env.label(), dims: env.dims() });
    }
    Ok(())
}

/// The algorithm `resolved` names, its agent initialised from `Rng::new(seed).fork(1)`.
pub fn build<'a>(
    resolved: &ResolvedConfig,
    inputs: &RunInputs<'a>,
) -> Result<Box<dyn Algorithm + 'a>, RunError> {
    let cfg = &resolved.settings;
    let mut rng_init = Rng::new(cfg.schedule.seed).fork(1);
    let no_ensemble = || RunError::NoEnsemble { algo: resolved.algo.name() };
    let rollout = || resolved.rollout.unwrap_or_else(|| cfg.rollout_config(resolved.task));
    Ok(match (resolved.algo, &resolved.agent) {
        (Algo::Maple | Algo::VaribadMaple | Algo::Varibad, AgentConfig::Context(a)) => {
            Box::new(maple::MapleAlgorithm::new(
                cfg,
                a.clone(),
                rollout(),
                resolved.bounds.clone(),
                inputs.traj,
                inputs.ensemble.ok_or_else(no_ensemble)?,
                &mut rng_init,
            )?)
        }
        (Algo::Mopo | Algo::MopoLoose | Algo::Combo | Algo::Mobile, AgentConfig::Plain(a)) => {
            let ensemble = inputs.ensemble.ok_or_else(no_ensemble)?;
            Box::new(sac::SacAlgorithm::new(
                cfg,
                a.clone(),
                Some((ensemble, rollout())),
                resolved.bounds.clone(),
                inputs.traj,
                &mut rng_init,
            )?)
        }
        (Algo::SacOffline | Algo::Cql, AgentConfig::Plain(a)) => Box::new(sac::SacAlgorithm::new(
            cfg,
            a.clone(),
            None,
            resolved.bounds.clone(),
            inputs.traj,
            &mut rng_init,
        )?),
        (Algo::Td3Bc, AgentConfig::Td3Bc(a)) => {
            Box::new(td3bc::build(cfg, a.clone(), inputs.traj, &mut rng_init)?)
        }
        (Algo::Iql, AgentConfig::Iql(a)) => {
            Box::new(iql::build(cfg, a.clone(), inputs.traj, &mut rng_init)?)
        }
        (algo, _) => {
            return Err(RunError::Config {
                field: "agent",
                value: algo.name().into(),
                why: "the agent settings in config.toml are not this algorithm's",
            });
        }
    })
}

/// Runs `algo` with `cfg` on `inputs` into `run_dir`: [`resolve`] → [`build`] →
/// [`run::drive`] (fresh, or with `opts.resume` from the newest checkpoint there).
pub fn train(
    algo: Algo,
    cfg: &RunConfig,
    inputs: &RunInputs,
    run_dir: &Path,
    observer: &mut dyn Observer,
    opts: &RunOptions,
) -> Result<RunOutcome, RunError> {
    let resolved = resolve(algo, cfg, inputs)?;
    let algorithm = build(&resolved, inputs)?;
    run::drive(&resolved, algorithm, run_dir, observer, opts)
}

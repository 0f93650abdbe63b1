//! `maple_rs.evaluate`: a run's agent evaluated by the Rust evaluation itself
//! (`maple_train::eval::evaluate`, what `maple eval` and the training's per-epoch evaluation
//! run), optionally recording every episode ([`TracedEnvs`]) so that Python can replay it.

use std::path::PathBuf;

use maple_core::Rng;
use maple_env::Perturbation;
use maple_train::eval::{EvalError, EvalSettings, EvalSummary, evaluate as rust_evaluate};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::{array1, array2};
use crate::errors::{maple_error, value_error};
use crate::run::load_run;
use crate::trace::{EpisodeTrace, TracedEnvs};

/// What one evaluation gives back.
struct Outcome {
    summary: EvalSummary,
    obs_dim: usize,
    act_dim: usize,
    traces: Vec<EpisodeTrace>,
}

/// A bad setting is the caller's `ValueError`; anything else is a `MapleError`.
fn eval_error(e: EvalError) -> PyErr {
    match e {
        EvalError::Setting { .. } => value_error(e.to_string()),
        other => maple_error(&other),
    }
}

/// Loads the run and evaluates it with `settings` in its own evaluation environment
/// (unperturbed), through recording environments.
fn run_evaluation(
    dir: &std::path::Path,
    checkpoint: Option<&std::path::Path>,
    settings: &EvalSettings,
) -> Result<Outcome, EvalError> {
    let run = load_run(dir, checkpoint)?;
    let policy = run.agent.policy();
    let env = run.info.env.perturbed(Perturbation::default())?;
    if settings.envs == 0 {
        return Err(EvalError::Setting {
            field: "envs",
            value: "0".into(),
            why: "need at least one environment",
        });
    }
    // As `evaluate_task`: min(envs, episodes) environments, resets from Rng::new(seed).
    let mut venv = TracedEnvs::build(&env, settings.envs.min(settings.episodes.max(1)))?;
    let eps = rust_evaluate(
        policy,
        &mut venv,
        settings.episodes,
        settings.max_steps,
        &Rng::new(settings.seed),
    )?;
    let (obs_dim, act_dim) = policy.dims();
    Ok(Outcome {
        summary: EvalSummary::new(run.info.task, settings.clone(), eps),
        obs_dim,
        act_dim,
        traces: venv.episodes,
    })
}

/// Evaluates the agent of the finished run in `run_dir` exactly as `maple eval` does:
/// deterministic actions, a zero recurrent state and a zero previous action at every episode
/// start, episode `e` reset from `Rng::new(seed).fork(e)`, up to `envs` episodes at once, at
/// most `max_steps` steps each, in the run's evaluation environment (MuJoCo's task). Nothing
/// is written.
///
/// Returns a dict: `task`, `returns` and `lengths` (per episode), `return_mean`,
/// `return_std`, `length_mean`, `normalized_score`, `normalized_score_std`; with
/// `trace=True` also `episodes`, one dict per episode with `qpos0` and `qvel0` (MuJoCo's
/// state after the reset, float64), `observations` `[T+1, S]` float32 (the reset's, then each
/// step's), `actions` `[T, A]` float32, `rewards` `[T]` float64, `terminated`, `truncated`.
/// Errors: `ValueError` (a zero count), `MapleError` (the run, the checkpoint, MuJoCo).
#[pyfunction]
#[pyo3(signature = (run_dir, episodes=10, seed=0, max_steps=1000, envs=10, checkpoint=None, trace=false))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    run_dir: PathBuf,
    episodes: usize,
    seed: u64,
    max_steps: usize,
    envs: usize,
    checkpoint: Option<PathBuf>,
    trace: bool,
) -> PyResult<Bound<'_, PyDict>> {
    let settings =
        EvalSettings { episodes, max_steps, envs, seed, perturbation: Perturbation::default() };
    let out = py
        .detach(|| run_evaluation(&run_dir, checkpoint.as_deref(), &settings))
        .map_err(eval_error)?;
    let s = &out.summary;
    let d = PyDict::new(py);
    d.set_item("task", s.task.name())?;
    d.set_item("returns", array1(py, &s.returns))?;
    let lengths: Vec<u64> = s.lengths.iter().map(|&l| l as u64).collect();
    d.set_item("lengths", array1(py, &lengths))?;
    d.set_item("return_mean", s.return_mean)?;
    d.set_item("return_std", s.return_std)?;
    d.set_item("length_mean", s.length_mean)?;
    d.set_item("normalized_score", s.normalized_score)?;
    d.set_item("normalized_score_std", s.normalized_score_std)?;
    if trace {
        let list = PyList::empty(py);
        for ep in out.traces {
            list.append(trace_dict(py, ep, out.obs_dim, out.act_dim)?)?;
        }
        d.set_item("episodes", list)?;
    }
    Ok(d)
}

/// One [`EpisodeTrace`] as a dict of arrays.
fn trace_dict(py: Python<'_>, ep: EpisodeTrace, s: usize, a: usize) -> PyResult<Bound<'_, PyDict>> {
    let t = ep.rewards.len();
    let d = PyDict::new(py);
    d.set_item("qpos0", array1(py, &ep.qpos0))?;
    d.set_item("qvel0", array1(py, &ep.qvel0))?;
    d.set_item("observations", array2(py, ep.observations, t + 1, s)?)?;
    d.set_item("actions", array2(py, ep.actions, t, a)?)?;
    d.set_item("rewards", array1(py, &ep.rewards))?;
    d.set_item("terminated", ep.terminated)?;
    d.set_item("truncated", ep.truncated)?;
    Ok(d)
}

//! `maple eval` of a run directory: its agent, evaluated in its task ([`crate::eval`]'s
//! protocol), the result written beside the run ([`eval_file_name`]).

use std::path::{Path, PathBuf};

use crate::eval::{EvalError, EvalSettings, evaluate_task};
use crate::run::dir::eval_file_name;
use crate::run::record::{RunEvaluation, RunInfo};

/// Loads the agent of the run in `dir`, evaluates it with `settings` and writes the result
/// atomically to `dir/`[`eval_file_name`]; returns it with the path written.
pub fn evaluate_run(
    dir: &Path,
    settings: &EvalSettings,
) -> Result<(RunEvaluation, PathBuf), EvalError> {
    let info = RunInfo::read(dir)?;
    let agent = info.load_agent()?;
    let t0 = std::time::Instant::now();
    let summary = evaluate_task(agent.policy(), info.task, &info.env, settings)?;
    let ev = RunEvaluation {
        run: dir.to_path_buf(),
        algo: info.algo,
        dataset: info.dataset,
        updates: agent.updates(),
        secs: t0.elapsed().as_secs_f64(),
        summary,
    };
    let path = dir.join(eval_file_name(&settings.perturbation));
    let io = |e: String| EvalError::Io { path: path.clone(), reason: e };
    let text = serde_json::to_string_pretty(&ev).map_err(|e| io(e.to_string()))?;
    maple_core::atomic_write(&path, text.as_bytes()).map_err(|e| io(e.to_string()))?;
    Ok((ev, path))
}

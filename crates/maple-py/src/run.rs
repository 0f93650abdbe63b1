//! A finished run directory's agent, loaded as `maple eval` loads it: the run's `config.toml`
//! read by [`RunInfo::read`], its inference checkpoint by [`RunInfo::load_agent`] (or another
//! checkpoint file of the same kind).

use std::path::{Path, PathBuf};

use maple_train::eval::{Agent, EvalError};
use maple_train::run::RunInfo;
use maple_train::run::dir::AGENT_CHECKPOINT;

/// A run's description and its loaded agent.
pub struct LoadedRun {
    /// What `config.toml` says (algorithm, task, evaluation environment, seed).
    pub info: RunInfo,
    /// The agent.
    pub agent: Agent,
    /// The checkpoint file it was loaded from.
    pub checkpoint: PathBuf,
}

/// Loads the run in `dir` with its agent from `checkpoint`: `None` is the run's final
/// [`AGENT_CHECKPOINT`]; a path is used as given when it names a file, else relative to `dir`.
pub fn load_run(dir: &Path, checkpoint: Option<&Path>) -> Result<LoadedRun, EvalError> {
    let info = RunInfo::read(dir)?;
    let Some(given) = checkpoint else {
        let agent = info.load_agent()?;
        return Ok(LoadedRun { info, agent, checkpoint: dir.join(AGENT_CHECKPOINT) });
    };
    let path = if given.is_file() { given.to_path_buf() } else { dir.join(given) };
    let agent = Agent::load(info.algo, &path)?;
    let (s, a) = agent.policy().dims();
    let task = info.task;
    if (s, a) != (task.obs_dim(), task.act_dim()) {
        return Err(EvalError::Checkpoint {
            path,
            why: format!(
                "the agent has S = {s}, A = {a}; {} needs {} and {}",
                task.name(),
                task.obs_dim(),
                task.act_dim()
            ),
        });
    }
    Ok(LoadedRun { info, agent, checkpoint: path })
}

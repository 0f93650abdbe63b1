//! `maple_rs.Policy` and `maple_rs.load_policy`: a finished run's agent acting on NumPy
//! observations, with the recurrent state of MAPLE's policy kept per environment inside
//! ([`Actor`]).

use std::path::PathBuf;

use numpy::PyArray2;
use pyo3::prelude::*;

use crate::actor::{ActError, Actor};
use crate::arrays::{array2, rows_f32};
use crate::errors::{maple_error, value_error};
use crate::run::load_run;

/// A trained policy loaded from a run directory, acting like `maple eval` does.
///
/// For MAPLE and the VariBAD pair (`algo` = `maple`, `varibad-maple`, `varibad`) the policy is
/// recurrent: a GRU state and the previous action per environment, both zero after `reset`,
/// carried from one `act` to the next. For the SAC baselines (`mopo`, `mopo-loose`,
/// `sac-offline`) and the comparison suite (`td3bc`, `iql`, `cql`, `combo`, `mobile`) acting
/// is stateless. Observations are the environment's raw observations (TD3+BC normalises them
/// inside its policy, with the data's statistics). Sampled actions
/// (`deterministic=False`) draw from one random stream, seeded by the constructor's or
/// `reset`'s `seed` (or `act`'s), so they repeat for the same seeds.
#[pyclass(module = "maple_rs", name = "Policy")]
pub struct Policy {
    actor: Actor,
    algo: &'static str,
    task: &'static str,
    run_dir: PathBuf,
    checkpoint: PathBuf,
}

/// An [`ActError`] as a `ValueError`.
fn act_error(e: ActError) -> PyErr {
    value_error(e.to_string())
}

/// A count or index from Python, refused with a `ValueError` when negative.
fn non_negative(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| value_error(format!("{name} must be non-negative, got {v}")))
}

#[pymethods]
impl Policy {
    /// Loads the agent of the finished run in `run_dir` (see `maple_rs.load_policy`).
    #[new]
    #[pyo3(signature = (run_dir, checkpoint=None, n=1, seed=0))]
    fn new(
        py: Python<'_>,
        run_dir: PathBuf,
        checkpoint: Option<PathBuf>,
        n: i64,
        seed: u64,
    ) -> PyResult<Self> {
        let n = non_negative("n", n)?;
        let run =
            py.detach(|| load_run(&run_dir, checkpoint.as_deref())).map_err(|e| maple_error(&e))?;
        let actor = Actor::new(run.agent, n, seed).map_err(act_error)?;
        Ok(Policy {
            actor,
            algo: run.info.algo.name(),
            task: run.info.task.name(),
            run_dir,
            checkpoint: run.checkpoint,
        })
    }

    /// Starts `n` fresh environments (default: as many as now): zero recurrent state and zero
    /// previous action for all. With `seed`, the sampling stream restarts from it; without,
    /// it goes on.
    #[pyo3(signature = (n=None, seed=None))]
    fn reset(&mut self, n: Option<i64>, seed: Option<u64>) -> PyResult<()> {
        let n = match n {
            Some(v) => non_negative("n", v)?,
            None => self.actor.envs(),
        };
        self.actor.reset(n, seed).map_err(act_error)
    }

    /// Fresh state (zero recurrent state, zero previous action) for the environments at
    /// `indices` only, e.g. those whose episode just ended; the others keep theirs.
    fn reset_at(&mut self, indices: Vec<i64>) -> PyResult<()> {
        let idx = indices
            .into_iter()
            .map(|i| non_negative("an environment index", i))
            .collect::<PyResult<Vec<_>>>()?;
        self.actor.reset_at(&idx).map_err(act_error)
    }

    /// Actions `[n, A]` (float32, in `[-1, 1]`) for observations `obs` `[n, S]` (float32 or
    /// float64; float64 is rounded to float32, as the Rust environments do), one row per
    /// environment. `deterministic=True` gives `tanh(mean)` (the evaluation's action), else a
    /// sample; `seed` restarts the sampling stream first. A MAPLE policy advances every
    /// environment's recurrent state, so `n` must be the number of environments of the last
    /// `reset` (default 1). `reward` (`n` floats) is what each environment's previous step
    /// returned: a policy whose extractors read the previous reward (`reads_reward`, the
    /// `varibad` baseline) needs it on every step after the first of an episode; the others
    /// ignore it.
    #[pyo3(signature = (obs, deterministic=true, seed=None, reward=None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        deterministic: bool,
        seed: Option<u64>,
        reward: Option<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (s, a) = self.actor.dims();
        let (data, rows) = rows_f32(obs, "obs", s)?;
        if let Some(seed) = seed {
            self.actor.reseed(seed);
        }
        let reward: Option<Vec<f32>> = reward.map(|r| r.into_iter().map(|x| x as f32).collect());
        let actor = &mut self.actor;
        let actions = py
            .detach(|| actor.act(&data, rows, deterministic, reward.as_deref()))
            .map_err(act_error)?;
        array2(py, actions, rows, a)
    }

    /// Observation width `S`.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.actor.dims().0
    }

    /// Action width `A`.
    #[getter]
    fn act_dim(&self) -> usize {
        self.actor.dims().1
    }

    /// Width of the recurrent state (MAPLE's GRU units; 0 for the SAC baselines).
    #[getter]
    fn hidden_dim(&self) -> usize {
        self.actor.hidden_dim()
    }

    /// Width of the context `z` (MAPLE's embedding; 0 for the SAC baselines).
    #[getter]
    fn context_dim(&self) -> usize {
        self.actor.context_dim()
    }

    /// Whether the context extractors read the previous reward (the `varibad` baseline):
    /// `act` then needs `reward=` after an episode's first step.
    #[getter]
    fn reads_reward(&self) -> bool {
        self.actor.reads_reward()
    }

    /// Number of environments the state is kept for.
    #[getter]
    fn n_envs(&self) -> usize {
        self.actor.envs()
    }

    /// The run's algorithm: `maple`, `mopo`, `mopo-loose`, `sac-offline`, `varibad-maple`,
    /// `varibad`, `td3bc`, `iql`, `cql`, `combo` or `mobile`.
    #[getter]
    fn algo(&self) -> &'static str {
        self.algo
    }

    /// The run's task: `hopper`, `halfcheetah` or `walker2d`.
    #[getter]
    fn task(&self) -> &'static str {
        self.task
    }

    /// The run directory, as given.
    #[getter]
    fn run_dir(&self) -> String {
        self.run_dir.to_string_lossy().into_owned()
    }

    /// The checkpoint file the agent was loaded from.
    #[getter]
    fn checkpoint(&self) -> String {
        self.checkpoint.to_string_lossy().into_owned()
    }

    /// Agent updates the checkpoint was trained for.
    #[getter]
    fn updates(&self) -> u64 {
        self.actor.updates()
    }

    /// A copy of the recurrent state the next `act` starts from, `[n, hidden_dim]` float32
    /// (width 0 for the SAC baselines).
    #[getter]
    fn hidden_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, h) = self.state_shape(self.actor.hidden_dim());
        array2(py, self.actor.hidden().to_vec(), n, h)
    }

    /// A copy of the context `z` the last `act` used, `[n, context_dim]` float32 (zero after
    /// a reset; width 0 for the SAC baselines).
    #[getter]
    fn context<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, e) = self.state_shape(self.actor.context_dim());
        array2(py, self.actor.context().to_vec(), n, e)
    }

    /// A copy of the previous actions the next `act` reads, `[n, act_dim]` float32 (zero
    /// after a reset; `[n, 0]` for the stateless SAC baselines).
    #[getter]
    fn last_action<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let w = if self.actor.hidden_dim() > 0 { self.actor.dims().1 } else { 0 };
        let (n, w) = self.state_shape(w);
        array2(py, self.actor.last_action().to_vec(), n, w)
    }

    fn __repr__(&self) -> String {
        format!(
            "Policy(algo={:?}, task={:?}, obs_dim={}, act_dim={}, n_envs={}, run_dir={:?})",
            self.algo,
            self.task,
            self.actor.dims().0,
            self.actor.dims().1,
            self.actor.envs(),
            self.run_dir.display().to_string()
        )
    }
}

impl Policy {
    /// `(n, width)` of a per-environment state array.
    fn state_shape(&self, width: usize) -> (usize, usize) {
        (self.actor.envs(), width)
    }
}

/// Loads the agent of a finished run (`maple train --out run_dir`) as a `Policy`.
///
/// `checkpoint`: another inference checkpoint file of the run's kind instead of the final
/// `checkpoints/agent.safetensors` (used as given when it names a file, else relative to
/// `run_dir`). `n`: environments to keep state for; `seed`: the sampling stream's seed.
/// Errors: `MapleError` (not a run directory, no or a corrupt checkpoint), `ValueError`
/// (`n` not positive).
#[pyfunction]
#[pyo3(signature = (run_dir, checkpoint=None, n=1, seed=0))]
pub fn load_policy(
    py: Python<'_>,
    run_dir: PathBuf,
    checkpoint: Option<PathBuf>,
    n: i64,
    seed: u64,
) -> PyResult<Policy> {
    Policy::new(py, run_dir, checkpoint, n, seed)
}

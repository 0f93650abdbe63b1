//! A training run's checkpoint: the folder `<dir>/state/` holding everything [`super::train`]
//! carries from one step to the next, written so that a kill at any moment leaves either the
//! previous or the new checkpoint whole.
//!
//! | file | what |
//! |---|---|
//! | `progress.safetensors` | the run's identity (settings, task, whether the stream is recorded), step and evaluation counters, the generators, the last update's metrics, the evaluation curve, the snapshots' steps and returns, the recorded stream |
//! | `agent.safetensors` | [`Sac::save_state`]: networks, targets, temperature, Adam moments |
//! | `replay.safetensors` | [`ReplayBuffer::save`] |
//! | `medium.safetensors`, `best.safetensors` | the snapshots ([`maple_nn::Checkpoint`]), when taken |
//!
//! A checkpoint is written into `state.tmp/`, then `state/` becomes `state.old/`, `state.tmp/`
//! becomes `state/` and `state.old/` is removed; [`load`] repairs whichever step a kill
//! interrupted. Every `f64` is stored as its exact bit pattern.

use std::path::{Path, PathBuf};

use maple_agents::sac::{ReplayBuffer, Sac, SacMetrics};
use maple_core::Rng;
use maple_core::tensor_file::{TensorFile, TensorFileWriter};
use maple_env::mujoco::{MujocoConfig, Task};
use maple_nn::Checkpoint;

use super::log::{f64_bits, from_f64_bits};
use super::{EvalRecord, OnlineSacConfig, OnlineSacError, Progress, Snapshot, TransitionLog};

/// The [`maple_core::tensor_file::KIND_KEY`] of `progress.safetensors`.
pub const PROGRESS_KIND: &str = "online_sac_progress";

/// What makes two training runs the same run: a checkpoint is continued only by a call whose
/// identity is equal (the assets folder is not part of it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Identity {
    config: String,
    env: String,
    record: bool,
}

impl Identity {
    pub(crate) fn new(env_cfg: &MujocoConfig, cfg: &OnlineSacConfig, record: bool) -> Self {
        let env = MujocoConfig { assets_dir: None, ..env_cfg.clone() };
        Identity {
            config: serde_json::to_string(cfg).unwrap_or_default(),
            env: serde_json::to_string(&env).unwrap_or_default(),
            record,
        }
    }

    fn check(&self, f: &TensorFile, dir: &Path) -> Result<(), OnlineSacError> {
        let mismatch = |what| OnlineSacError::Mismatch { dir: dir.to_path_buf(), what };
        if f.meta("config")? != self.config {
            return Err(mismatch("the SAC training settings"));
        }
        if f.meta("env")? != self.env {
            return Err(mismatch("the environment"));
        }
        if f.parse::<bool>("record")? != self.record {
            return Err(mismatch("whether the training stream is recorded"));
        }
        Ok(())
    }
}

/// What [`load`] gives back.
pub(crate) struct Resumed {
    pub(crate) agent: Sac,
    pub(crate) buf: ReplayBuffer,
    pub(crate) log: Option<TransitionLog>,
    pub(crate) rng: Rng,
    /// The reset generator before the reset that starts the next episode.
    pub(crate) env_rng: Rng,
    pub(crate) progress: Progress,
    /// The run reached its last step.
    pub(crate) complete: bool,
}

/// What [`save`] writes.
pub(crate) struct Parts<'a> {
    pub(crate) agent: &'a Sac,
    pub(crate) buf: &'a ReplayBuffer,
    pub(crate) log: Option<&'a TransitionLog>,
    pub(crate) rng: &'a Rng,
    pub(crate) env_rng: &'a Rng,
    pub(crate) progress: &'a Progress,
    pub(crate) complete: bool,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OnlineSacError + '_ {
    move |source| OnlineSacError::Io { path: path.to_path_buf(), source }
}

fn folders(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    (dir.join("state"), dir.join("state.tmp"), dir.join("state.old"))
}

/// Writes the checkpoint (see the module doc for the order that survives a kill).
pub(crate) fn save(
    dir: &Path,
    id: &Identity,
    task: Task,
    parts: &Parts<'_>,
) -> Result<(), OnlineSacError> {
    let (cur, tmp, old) = folders(dir);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    parts.agent.save_state(&tmp.join("agent.safetensors"))?;
    parts.buf.save(&tmp.join("replay.safetensors"))?;
    let p = parts.progress;
    let mut w = TensorFileWriter::new(PROGRESS_KIND);
    w.meta("config", id.config.clone())
        .meta("env", id.env.clone())
        .meta("record", id.record.to_string())
        .meta("complete", parts.complete.to_string())
        .meta("step", p.step.to_string())
        .meta("evals", p.evals.to_string())
        .rng("rng", parts.rng)
        .rng("env_rng", parts.env_rng)
        .tensor_owned("scalars", &[4], f64_bits(&[p.train_return, p.wall_s]));
    if let Some(m) = &p.metrics {
        w.tensor_owned("metrics", &[7], metrics_values(m));
    }
    w.tensor_owned("curve", &[p.curve.len(), 16], f64_bits(&curve_values(&p.curve)));
    for (name, snap) in [("medium", &p.medium), ("best", &p.best)] {
        if let Some(sn) = snap {
            sn.checkpoint
                .save(&tmp.join(format!("{name}.safetensors")))
                .map_err(maple_agents::sac::SacError::from)?;
            w.tensor_owned(format!("{name}.at"), &[4], f64_bits(&[sn.step as f64, sn.mean]));
        }
    }
    if let Some(l) = parts.log {
        l.put(&mut w, "log.", task.obs_dim(), task.act_dim(), task.nq());
    }
    w.write(&tmp.join("progress.safetensors"))?;
    if cur.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        std::fs::rename(&cur, &old).map_err(io(&cur))?;
    }
    std::fs::rename(&tmp, &cur).map_err(io(&tmp))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// Reads the newest checkpoint in `dir`, if there is one, after checking it belongs to the run
/// `id` describes. A half-written `state.tmp/` is discarded.
pub(crate) fn load(
    dir: &Path,
    id: &Identity,
    task: Task,
) -> Result<Option<Resumed>, OnlineSacError> {
    let Some(cur) = newest_folder(dir)? else {
        return Ok(None);
    };
    let mut f = TensorFile::open(&cur.join("progress.safetensors"))?;
    f.expect_kind(PROGRESS_KIND)?;
    id.check(&f, dir)?;
    let agent = Sac::load_state(&cur.join("agent.safetensors"))?;
    let buf = ReplayBuffer::load(&cur.join("replay.safetensors"))?;
    let scalars = read_f64s(&mut f, "scalars", 2)?;
    let metrics = read_metrics(&mut f)?;
    let curve = read_curve(&mut f)?;
    let medium = read_snapshot(&mut f, &cur, "medium")?;
    let best = read_snapshot(&mut f, &cur, "best")?;
    let log = if id.record {
        Some(TransitionLog::get(&mut f, "log.", task.obs_dim(), task.act_dim(), task.nq())?)
    } else {
        None
    };
    let progress = Progress {
        step: f.parse("step")?,
        evals: f.parse("evals")?,
        train_return: scalars[0],
        metrics,
        curve,
        medium,
        best,
        wall_s: scalars[1],
    };
    if log.as_ref().is_some_and(|l| l.len() != progress.step) {
        return Err(f.error("the recorded stream's length is not the step count").into());
    }
    Ok(Some(Resumed {
        agent,
        buf,
        log,
        rng: f.rng("rng")?,
        env_rng: f.rng("env_rng")?,
        progress,
        complete: f.parse("complete")?,
    }))
}

/// The newest checkpoint folder of `dir`, if any, after discarding a half-written `state.tmp/`
/// and bringing back `state.old/` when a save was interrupted between its two renames.
fn newest_folder(dir: &Path) -> Result<Option<PathBuf>, OnlineSacError> {
    let (cur, tmp, old) = folders(dir);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    if !cur.exists() && old.exists() {
        std::fs::rename(&old, &cur).map_err(io(&old))?;
    }
    Ok(cur.exists().then_some(cur))
}

/// The last update's metrics, when the run had updated.
fn read_metrics(f: &mut TensorFile) -> Result<Option<SacMetrics>, OnlineSacError> {
    if f.shape("metrics").is_none() {
        return Ok(None);
    }
    let mut m = [0.0f32; 7];
    f.read_into("metrics", &[7], &mut m)?;
    Ok(Some(metrics_from(&m)))
}

/// Every evaluation so far.
fn read_curve(f: &mut TensorFile) -> Result<Vec<EvalRecord>, OnlineSacError> {
    let n = f.shape("curve").map_or(0, |s| s[0]);
    let mut raw = vec![0.0f32; n * 16];
    f.read_into("curve", &[n, 16], &mut raw)?;
    Ok(curve_from(&from_f64_bits(&raw)))
}

/// The policy snapshot `name` (`medium`, `best`), when the run has one.
fn read_snapshot(
    f: &mut TensorFile,
    cur: &Path,
    name: &str,
) -> Result<Option<Snapshot>, OnlineSacError> {
    if f.shape(&format!("{name}.at")).is_none() {
        return Ok(None);
    }
    let at = read_f64s(f, &format!("{name}.at"), 2)?;
    let mut checkpoint = Checkpoint::load(&cur.join(format!("{name}.safetensors")))
        .map_err(maple_agents::sac::SacError::from)?;
    // As it was in memory: the format key is added by every save.
    checkpoint.metadata.remove(maple_nn::FORMAT_KEY);
    Ok(Some(Snapshot { step: at[0] as usize, mean: at[1], checkpoint }))
}

fn read_f64s(f: &mut TensorFile, name: &str, n: usize) -> Result<Vec<f64>, OnlineSacError> {
    let mut raw = vec![0.0f32; 2 * n];
    f.read_into(name, &[2 * n], &mut raw)?;
    Ok(from_f64_bits(&raw))
}

fn metrics_values(m: &SacMetrics) -> Vec<f32> {
    vec![m.qf1_loss, m.qf2_loss, m.q1_mean, m.actor_loss, m.alpha, m.alpha_loss, m.entropy]
}

fn metrics_from(v: &[f32; 7]) -> SacMetrics {
    SacMetrics {
        qf1_loss: v[0],
        qf2_loss: v[1],
        q1_mean: v[2],
        actor_loss: v[3],
        alpha: v[4],
        alpha_loss: v[5],
        entropy: v[6],
        // Online SAC has no conservative term.
        ..SacMetrics::default()
    }
}

/// Eight `f64` per evaluation (the `f32` metrics widen exactly).
fn curve_values(curve: &[EvalRecord]) -> Vec<f64> {
    curve
        .iter()
        .flat_map(|e| {
            [
                e.step as f64,
                e.wall_s,
                e.mean,
                e.std,
                f64::from(e.alpha),
                f64::from(e.qf1_loss),
                f64::from(e.actor_loss),
                e.train_return,
            ]
        })
        .collect()
}

fn curve_from(v: &[f64]) -> Vec<EvalRecord> {
    v.chunks_exact(8)
        .map(|e| EvalRecord {
            step: e[0] as usize,
            wall_s: e[1],
            mean: e[2],
            std: e[3],
            alpha: e[4] as f32,
            qf1_loss: e[5] as f32,
            actor_loss: e[6] as f32,
            train_return: e[7],
        })
        .collect()
}

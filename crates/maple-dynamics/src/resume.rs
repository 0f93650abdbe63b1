//! The fit's resumable state: everything the next epoch needs, written at epoch ends into
//! `STATE_DIR/epoch-EEEEEE/{state.safetensors, state.json}` (a temporary sibling folder renamed
//! into place, so a folder with that name is always complete), and read back by
//! [`crate::fit_resumable`] to continue bitwise where the last complete state left off.

use std::path::{Path, PathBuf};

use maple_core::Rng;
use maple_core::tensor_file::{Digest, TensorFile, TensorFileError, TensorFileWriter};
use serde::{Deserialize, Serialize};

use crate::config::DynamicsConfig;
use crate::data::{Index, TrainingData};
use crate::error::{DynamicsError, Result};
use crate::state::LoopState;

/// Kind of the state's tensor file.
const KIND: &str = "dynamics_fit_state";
/// Version of the state layout (tensors + JSON).
const STATE_VERSION: u32 = 1;
/// Tensor file inside a state folder.
const TENSORS: &str = "state.safetensors";
/// Scalar file inside a state folder.
const SCALARS: &str = "state.json";
/// Prefix of complete state folders (`epoch-000012`).
const PREFIX: &str = "epoch-";
/// Prefix of folders being written.
const TMP_PREFIX: &str = ".tmp-epoch-";

/// What a state was saved for: the config (without the run caps `max_epochs` and
/// `max_wall_secs`, which do not change the trajectory) and a digest of the exact training data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Identity {
    /// The config with `max_epochs` and `max_wall_secs` cleared.
    pub config: DynamicsConfig,
    /// Digest of the widths, rows, inputs and targets (16 hex digits).
    pub data: String,
    /// Usable rows.
    pub rows: usize,
}

impl Identity {
    pub fn new(cfg: &DynamicsConfig, data: &TrainingData) -> Self {
        let mut d = Digest::new();
        for v in [data.obs_dim, data.act_dim, data.len()] {
            d.update_u64(v as u64);
        }
        d.update_f32(&data.inputs);
        d.update_f32(&data.targets);
        let config = DynamicsConfig { max_epochs: None, max_wall_secs: None, ..cfg.clone() };
        Identity { config, data: format!("{:016x}", d.finish()), rows: data.len() }
    }

    /// `None` when equal; otherwise what differs, field by field (`saved` is the state's).
    fn differs(&self, saved: &Identity) -> Option<String> {
        let mut out = Vec::new();
        let (now, then) = (serde_json::to_value(&self.config), serde_json::to_value(&saved.config));
        if let (Ok(serde_json::Value::Object(now)), Ok(serde_json::Value::Object(then))) =
            (now, then)
        {
            for (key, v) in &now {
                let old = then.get(key).cloned().unwrap_or(serde_json::Value::Null);
                if *v != old {
                    out.push(format!("config `{key}` is {old} in the state, {v} now"));
                }
            }
        }
        if self.config != saved.config && out.is_empty() {
            out.push("config differs".into());
        }
        if self.rows != saved.rows || self.data != saved.data {
            out.push(format!(
                "training data differs ({} rows, digest {} in the state; {} rows, digest {} now)",
                saved.rows, saved.data, self.rows, self.data
            ));
        }
        (!out.is_empty()).then(|| out.join("; "))
    }
}

/// The scalars of a state (`state.json`).
#[derive(Serialize, Deserialize)]
struct Scalars {
    version: u32,
    identity: Identity,
    /// Epochs completed.
    epoch: usize,
    steps: usize,
    epochs_since_update: usize,
    best_epoch: Vec<usize>,
    /// `[member]` generator states.
    rngs: Vec<[u64; 4]>,
    /// `[member]` Adam step counts.
    adam_t: Vec<u64>,
    adam_max_t: u64,
    adam_min_t: u64,
    /// Training rows (the bootstrap vectors' length).
    train_rows: usize,
    epoch_secs: Vec<f64>,
    /// Wall time of the fit up to this state (all processes).
    wall_secs: f64,
}

fn io_err(path: &Path, e: std::io::Error) -> DynamicsError {
    DynamicsError::Read { path: path.to_path_buf(), source: e }
}

fn state_err(path: &Path, reason: impl Into<String>) -> DynamicsError {
    DynamicsError::Checkpoint { path: path.to_path_buf(), reason: reason.into() }
}

/// The newest complete state folder under `dir` (`epoch-EEEEEE`, highest E), if any. Temporary
/// folders (a save cut short) are ignored.
pub(crate) fn newest(dir: &Path) -> Option<(usize, PathBuf)> {
    let entries = std::fs::read_dir(dir).ok()?;
    entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let epoch: usize = name.strip_prefix(PREFIX)?.parse().ok()?;
            e.path().join(SCALARS).is_file().then(|| (epoch, e.path()))
        })
        .max_by_key(|(epoch, _)| *epoch)
}

/// Writes the state after `s.epoch` complete epochs into `dir/epoch-EEEEEE` (temporary folder,
/// every file fsynced, rename, then older states and stale temporary folders removed).
pub(crate) fn save(dir: &Path, id: &Identity, s: &LoopState) -> Result<PathBuf> {
    let epoch = s.epoch;
    let fin = dir.join(format!("{PREFIX}{epoch:06}"));
    let tmp = dir.join(format!("{TMP_PREFIX}{epoch:06}"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
    write_tensors(&tmp, s)?;
    let scalars = Scalars::of(id, s);
    let text =
        serde_json::to_string_pretty(&scalars).map_err(|e| state_err(&tmp, e.to_string()))?;
    maple_core::atomic_write(&tmp.join(SCALARS), text.as_bytes())?;
    publish(dir, &tmp, &fin)?;
    remove_stale(dir, epoch);
    Ok(fin)
}

/// Writes the state's tensors (weights, bounds, snapshot, Adam moments, per-epoch losses and
/// the bootstrap samples) into `tmp/state.safetensors`.
fn write_tensors(tmp: &Path, s: &LoopState) -> Result<()> {
    let t = &s.trainer;
    let (k, ml, o) = (t.net.members, t.layout.member_len, t.layout.out_dim);
    let n_train = s.idx.first().map_or(0, Vec::len);
    let e_done = s.report.train_loss.len();
    let flat = |rows: &[Vec<f32>]| rows.iter().flatten().copied().collect::<Vec<f32>>();
    let mut w = TensorFileWriter::new(KIND);
    w.tensor("params", &[k, ml], &t.net.params)
        .tensor("max_logvar", &[o], &t.net.max_logvar)
        .tensor("min_logvar", &[o], &t.net.min_logvar)
        .tensor("snapshot", &[k, ml], &s.snapshot)
        .tensor("best", &[k], &s.best)
        .tensor("adam_max.m", &[o], &t.adam_max.m)
        .tensor("adam_max.v", &[o], &t.adam_max.v)
        .tensor("adam_min.m", &[o], &t.adam_min.m)
        .tensor("adam_min.v", &[o], &t.adam_min.v)
        .tensor_owned("train_loss", &[e_done, k], flat(&s.report.train_loss))
        .tensor_owned("holdout_mse", &[e_done, k], flat(&s.report.holdout_mse));
    for (e, adam) in t.adams.iter().enumerate() {
        w.tensor(format!("adam.{e:04}.m"), &[ml], &adam.m);
        w.tensor(format!("adam.{e:04}.v"), &[ml], &adam.v);
    }
    // Bootstrap indices travel as the bit patterns of f32 values (the file holds f32 only).
    for (e, ix) in s.idx.iter().enumerate() {
        let bits: Vec<f32> = ix.iter().map(|&i| f32::from_bits(i)).collect();
        w.tensor_owned(format!("bootstrap.{e:04}"), &[n_train], bits);
    }
    w.meta("epoch", s.epoch.to_string());
    w.write(&tmp.join(TENSORS)).map_err(|e| state_err(tmp, e.to_string()))
}

impl Scalars {
    /// The scalars of `s`, saved for `id`.
    fn of(id: &Identity, s: &LoopState) -> Scalars {
        let t = &s.trainer;
        Scalars {
            version: STATE_VERSION,
            identity: id.clone(),
            epoch: s.epoch,
            steps: s.report.steps,
            epochs_since_update: s.epochs_since_update,
            best_epoch: s.best_epoch.clone(),
            rngs: s.rngs.iter().map(Rng::state).collect(),
            adam_t: t.adams.iter().map(|a| a.t).collect(),
            adam_max_t: t.adam_max.t,
            adam_min_t: t.adam_min.t,
            train_rows: s.idx.first().map_or(0, Vec::len),
            epoch_secs: s.report.epoch_secs.clone(),
            wall_secs: s.wall_secs,
        }
    }
}

/// Renames the written folder `tmp` over `fin` and fsyncs `dir`.
fn publish(dir: &Path, tmp: &Path, fin: &Path) -> Result<()> {
    if fin.exists() {
        std::fs::remove_dir_all(fin).map_err(|e| io_err(fin, e))?;
    }
    std::fs::rename(tmp, fin).map_err(|e| io_err(fin, e))?;
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
    Ok(())
}

/// Removes every state folder but `epoch`'s, and stale temporary folders: only the newest
/// complete state is kept.
fn remove_stale(dir: &Path, epoch: usize) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().into_owned();
            let older = name
                .strip_prefix(PREFIX)
                .and_then(|n| n.parse::<usize>().ok())
                .is_some_and(|n| n != epoch);
            if older || name.starts_with(TMP_PREFIX) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

/// Reads the state in `path` (a complete `epoch-EEEEEE` folder) into `s`, after checking that
/// it was saved for `id` and that it fits the fit's shapes. Returns the epochs completed.
pub(crate) fn load(path: &Path, id: &Identity, s: &mut LoopState) -> Result<usize> {
    let sc_path = path.join(SCALARS);
    let sc = read_scalars(path, &sc_path, id)?;
    let n_train = s.idx.first().map_or(0, Vec::len);
    let k = s.trainer.net.members;
    let e_done = sc.epoch;
    let lens_ok = sc.best_epoch.len() == k
        && sc.rngs.len() == k
        && sc.adam_t.len() == k
        && sc.train_rows == n_train
        && sc.epoch_secs.len() == e_done;
    if !lens_ok {
        return Err(state_err(&sc_path, "fit state does not fit this ensemble's sizes"));
    }
    let tf_path = path.join(TENSORS);
    let terr = |e: TensorFileError| state_err(&tf_path, e.to_string());
    let mut f = TensorFile::open(&tf_path).map_err(terr)?;
    f.expect_kind(KIND).map_err(terr)?;
    if f.parse::<usize>("epoch").map_err(terr)? != e_done {
        return Err(state_err(&tf_path, "tensor file and state.json are of different epochs"));
    }
    read_trainer(&mut f, &sc, s).map_err(terr)?;
    read_bootstraps(&mut f, &tf_path, &mut s.idx)?;
    let mut rows = |name: &str| -> Result<Vec<Vec<f32>>> {
        let mut v = vec![0.0f32; e_done * k];
        f.read_into(name, &[e_done, k], &mut v).map_err(terr)?;
        Ok(v.chunks(k.max(1)).map(<[f32]>::to_vec).collect())
    };
    s.report.train_loss = rows("train_loss")?;
    s.report.holdout_mse = rows("holdout_mse")?;
    sc.restore(s);
    Ok(e_done)
}

/// Reads `state.json` and checks its version and that it was saved for `id`.
fn read_scalars(path: &Path, sc_path: &Path, id: &Identity) -> Result<Scalars> {
    let text = std::fs::read(sc_path).map_err(|e| io_err(sc_path, e))?;
    let sc: Scalars = serde_json::from_slice(&text)
        .map_err(|e| state_err(sc_path, format!("unreadable fit state: {e}")))?;
    if sc.version != STATE_VERSION {
        return Err(state_err(
            sc_path,
            format!("fit state version {}, this build reads {STATE_VERSION}", sc.version),
        ));
    }
    if let Some(differs) = id.differs(&sc.identity) {
        return Err(DynamicsError::StateMismatch { path: path.to_path_buf(), differs });
    }
    Ok(sc)
}

/// Reads the trainer's weights, bounds and Adam states, and the snapshot and best values.
fn read_trainer(
    f: &mut TensorFile,
    sc: &Scalars,
    s: &mut LoopState,
) -> std::result::Result<(), TensorFileError> {
    let t = &mut s.trainer;
    let (k, ml, o) = (t.net.members, t.layout.member_len, t.layout.out_dim);
    f.read_into("params", &[k, ml], &mut t.net.params)?;
    f.read_into("max_logvar", &[o], &mut t.net.max_logvar)?;
    f.read_into("min_logvar", &[o], &mut t.net.min_logvar)?;
    f.read_into("snapshot", &[k, ml], &mut s.snapshot)?;
    f.read_into("best", &[k], &mut s.best)?;
    f.read_into("adam_max.m", &[o], &mut t.adam_max.m)?;
    f.read_into("adam_max.v", &[o], &mut t.adam_max.v)?;
    f.read_into("adam_min.m", &[o], &mut t.adam_min.m)?;
    f.read_into("adam_min.v", &[o], &mut t.adam_min.v)?;
    t.adam_max.t = sc.adam_max_t;
    t.adam_min.t = sc.adam_min_t;
    for (e, adam) in t.adams.iter_mut().enumerate() {
        f.read_into(&format!("adam.{e:04}.m"), &[ml], &mut adam.m)?;
        f.read_into(&format!("adam.{e:04}.v"), &[ml], &mut adam.v)?;
        adam.t = sc.adam_t[e];
    }
    Ok(())
}

/// Reads every member's bootstrap sample (f32 bit patterns) into `idx`, refusing indices past
/// the training rows.
fn read_bootstraps(f: &mut TensorFile, tf_path: &Path, idx: &mut [Vec<Index>]) -> Result<()> {
    let n_train = idx.first().map_or(0, Vec::len);
    let mut buf = vec![0.0f32; n_train];
    for (e, ix) in idx.iter_mut().enumerate() {
        f.read_into(&format!("bootstrap.{e:04}"), &[n_train], &mut buf)
            .map_err(|e| state_err(tf_path, e.to_string()))?;
        for (i, x) in ix.iter_mut().zip(&buf) {
            *i = x.to_bits();
        }
        if ix.iter().any(|&i| i as usize >= n_train) {
            return Err(state_err(tf_path, format!("bootstrap {e} indexes past {n_train} rows")));
        }
    }
    Ok(())
}

impl Scalars {
    /// Puts the loaded counters, generators and report scalars into `s`.
    fn restore(self, s: &mut LoopState) {
        s.report.epoch_secs = self.epoch_secs;
        s.report.epochs = self.epoch;
        s.report.steps = self.steps;
        s.rngs = self.rngs.into_iter().map(Rng::from_state).collect();
        s.best_epoch = self.best_epoch;
        s.epochs_since_update = self.epochs_since_update;
        s.epoch = self.epoch;
        s.wall_secs = self.wall_secs;
    }
}

//! Save/load (safetensors through `maple_nn::Checkpoint`), the dataset fingerprint, and
//! [`fit_or_load`]: reuse a fitted ensemble for the same data and config, otherwise fit and
//! write it — atomically, and only after a successful fit.

use std::path::{Path, PathBuf};

use maple_data::{Normalizer, Transitions};
use maple_nn::{Checkpoint, Slot};

use crate::config::DynamicsConfig;
use crate::data::TrainingData;
use crate::ensemble::Ensemble;
use crate::error::{DynamicsError, Result};
use crate::fit::{FitObserver, fit_resumable};
use crate::net::{Layout, Net};
use crate::report::FitReport;

/// Metadata key of this crate's checkpoint format version.
pub const DYNAMICS_FORMAT_KEY: &str = "maple_dynamics_format";
/// Current format version.
pub const DYNAMICS_FORMAT_VERSION: &str = "1";
/// File name of the ensemble inside a dynamics folder.
pub const ENSEMBLE_FILE: &str = "ensemble.safetensors";
/// File name of the fit report inside a dynamics folder.
pub const REPORT_FILE: &str = "fit_report.json";
/// File name of the resolved config inside a dynamics folder.
pub const CONFIG_FILE: &str = "config.json";
/// Folder of the resumable fit state inside a dynamics folder (removed once the ensemble is
/// written).
pub const FIT_STATE_DIR: &str = "fit_state";
/// Epochs between two fit states in [`fit_or_load`] (1: an interrupted fit loses at most the
/// epoch it was in; measured cost in `docs/DYNAMICS.md`).
pub const DEFAULT_CHECKPOINT_EVERY: usize = 1;

/// 64-bit FNV-1a, enough to tell datasets apart (not a security hash).
struct Fnv(u64);
impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
}

/// A fingerprint of the transitions a model is fitted on: widths, row count, the caller's
/// `label` (usually the dataset path), every column's f64 sum over all rows, and every value
/// of up to 4,097 evenly spaced rows. 16 hex digits.
pub fn fingerprint(t: &Transitions, label: &str) -> String {
    let mut h = Fnv::new();
    h.bytes(b"maple-dynamics-fingerprint-1");
    let m = t.rewards.len();
    for v in [t.obs_dim, t.act_dim, m, t.observations.len(), t.actions.len()] {
        h.u64(v as u64);
    }
    h.bytes(label.as_bytes());
    for col in [&t.observations, &t.actions, &t.next_observations, &t.rewards] {
        h.u64(col.iter().map(|&x| x as f64).sum::<f64>().to_bits());
    }
    h.u64(t.terminals.iter().filter(|&&x| x).count() as u64);
    if m > 0 && t.observations.len() == m * t.obs_dim && t.actions.len() == m * t.act_dim {
        let samples = 4096.min(m);
        for j in 0..=samples {
            let i = (j * (m - 1)) / samples.max(1);
            h.f32s(t.observation(i));
            h.f32s(t.action(i));
            h.f32s(&t.rewards[i..=i]);
            if t.next_observations.len() == m * t.obs_dim {
                h.f32s(t.next_observation(i));
            }
        }
    }
    format!("{:016x}", h.0)
}

fn ck_err(path: &Path, reason: impl Into<String>) -> DynamicsError {
    DynamicsError::Checkpoint { path: path.to_path_buf(), reason: reason.into() }
}

impl Ensemble {
    /// The member-stacked tensors `(name, local slot, rows, cols)` in checkpoint order.
    fn tensor_table(lay: &Layout) -> Vec<(String, Slot, Vec<usize>)> {
        let mut t = Vec::new();
        for (l, layer) in lay.layers.iter().enumerate() {
            t.push((format!("h{l}.weight"), layer.weight, vec![layer.out_dim, layer.in_dim]));
            t.push((format!("h{l}.bias"), layer.bias, vec![layer.out_dim]));
        }
        let (o, h) = (lay.out_dim, lay.hidden);
        t.push(("mean.weight".into(), lay.mean_weight(), vec![o, h]));
        t.push(("mean.bias".into(), lay.mean_bias(), vec![o]));
        t.push(("logvar.weight".into(), lay.logvar_weight(), vec![o, h]));
        t.push(("logvar.bias".into(), lay.logvar_bias(), vec![o]));
        t
    }

    /// The ensemble as a checkpoint: tensors `h{l}.weight` `[K, out, in]`, `h{l}.bias`
    /// `[K, out]`, `mean.*`, `logvar.*`, `max_logvar`/`min_logvar` `[1+S]`,
    /// `scaler.mean`/`scaler.std` `[S+A]`; metadata `config`, `obs_dim`, `act_dim`, `elites`
    /// (JSON) and `fingerprint` when given.
    pub fn to_checkpoint(&self, fingerprint: Option<&str>) -> Checkpoint {
        let mut ck = Checkpoint::new();
        let k = self.members();
        for (name, slot, shape) in Self::tensor_table(&self.net.layout) {
            let mut v = Vec::with_capacity(k * slot.len);
            for e in 0..k {
                v.extend_from_slice(&self.net.member(e)[slot.range()]);
            }
            let mut full = vec![k];
            full.extend(shape);
            ck.insert(name, &full, &v);
        }
        let o = self.out_dim();
        ck.insert("max_logvar", &[o], &self.net.max_logvar);
        ck.insert("min_logvar", &[o], &self.net.min_logvar);
        let d = self.obs_dim + self.act_dim;
        ck.insert("scaler.mean", &[d], &self.scaler.mean);
        ck.insert("scaler.std", &[d], &self.scaler.std);
        let md = &mut ck.metadata;
        md.insert(DYNAMICS_FORMAT_KEY.into(), DYNAMICS_FORMAT_VERSION.into());
        // Serialising plain structs of numbers cannot fail.
        md.insert("config".into(), serde_json::to_string(&self.config).unwrap_or_default());
        md.insert("obs_dim".into(), self.obs_dim.to_string());
        md.insert("act_dim".into(), self.act_dim.to_string());
        md.insert("elites".into(), serde_json::to_string(&self.elites).unwrap_or_default());
        if let Some(fp) = fingerprint {
            md.insert("fingerprint".into(), fp.into());
        }
        ck
    }

    /// Writes the ensemble atomically (temporary file, fsync, rename).
    pub fn save(&self, path: &Path, fingerprint: Option<&str>) -> Result<()> {
        self.to_checkpoint(fingerprint).save(path)?;
        Ok(())
    }

    /// Rebuilds an ensemble from a checkpoint written by [`Ensemble::to_checkpoint`]; `path`
    /// is for messages. Predictions of the result are bitwise those of the saved ensemble.
    pub fn from_checkpoint(ck: &Checkpoint, path: &Path) -> Result<Self> {
        let meta = |key: &str| {
            ck.metadata.get(key).ok_or_else(|| ck_err(path, format!("missing metadata `{key}`")))
        };
        let version = meta(DYNAMICS_FORMAT_KEY)?;
        if version != DYNAMICS_FORMAT_VERSION {
            return Err(ck_err(
                path,
                format!("format version {version}, this build reads {DYNAMICS_FORMAT_VERSION}"),
            ));
        }
        let config: DynamicsConfig = serde_json::from_str(meta("config")?)
            .map_err(|e| ck_err(path, format!("config: {e}")))?;
        config.validate()?;
        let num = |key: &str| -> Result<usize> {
            meta(key)?.parse().map_err(|e| ck_err(path, format!("{key}: {e}")))
        };
        let (s, a) = (num("obs_dim")?, num("act_dim")?);
        let elites: Vec<usize> = serde_json::from_str(meta("elites")?)
            .map_err(|e| ck_err(path, format!("elites: {e}")))?;
        let k = config.members;
        if elites.len() != config.elites || elites.iter().any(|&e| e >= k) {
            return Err(ck_err(path, format!("elites {elites:?} do not fit {k} members")));
        }
        let layout = Layout::new(s + a, 1 + s, config.hidden_units, config.hidden_layers);
        let mut net = Net::zeros(layout.clone(), k, 0.0, 0.0);
        let tensor = |name: &str, shape: &[usize]| -> Result<&Vec<f32>> {
            let (sh, v) = ck
                .tensors
                .get(name)
                .ok_or_else(|| ck_err(path, format!("missing tensor {name}")))?;
            if sh != shape {
                return Err(ck_err(
                    path,
                    format!("tensor {name}: shape {sh:?}, expected {shape:?}"),
                ));
            }
            Ok(v)
        };
        let ml = layout.member_len;
        for (name, slot, shape) in Self::tensor_table(&layout) {
            let mut full = vec![k];
            full.extend(shape);
            let v = tensor(&name, &full)?;
            for e in 0..k {
                net.params[e * ml..(e + 1) * ml][slot.range()]
                    .copy_from_slice(&v[e * slot.len..(e + 1) * slot.len]);
            }
        }
        net.max_logvar.copy_from_slice(tensor("max_logvar", &[1 + s])?);
        net.min_logvar.copy_from_slice(tensor("min_logvar", &[1 + s])?);
        let scaler = Normalizer {
            mean: tensor("scaler.mean", &[s + a])?.clone(),
            std: tensor("scaler.std", &[s + a])?.clone(),
        };
        Ok(Ensemble::from_parts(config, s, a, net, scaler, elites))
    }

    /// Reads an ensemble written by [`Ensemble::save`]; also returns its fingerprint, if any.
    pub fn load(path: &Path) -> Result<(Self, Option<String>)> {
        let ck = Checkpoint::load(path)?;
        let fp = ck.metadata.get("fingerprint").cloned();
        Ok((Self::from_checkpoint(&ck, path)?, fp))
    }
}

/// What [`fit_or_load`] did.
#[derive(Debug)]
pub struct FitOutcome {
    /// The ensemble (fitted now or loaded).
    pub ensemble: Ensemble,
    /// The fit's report (read back from `fit_report.json` when loaded; `None` if that file is
    /// missing or unreadable).
    pub report: Option<FitReport>,
    /// True when an existing ensemble was reused.
    pub loaded: bool,
    /// Why an existing `ensemble.safetensors` was not reused, if there was one.
    pub not_reused: Option<String>,
    /// The dataset fingerprint.
    pub fingerprint: String,
    /// The ensemble file.
    pub path: PathBuf,
}

/// Loads `dir/ensemble.safetensors` when it was fitted on data with the same fingerprint, the
/// same config and the same dims; otherwise fits and writes `fit_report.json`, `config.json`
/// and, last, `ensemble.safetensors` (each atomically) — the ensemble file exists only after a
/// successful fit, so its presence means "complete". The fit is resumable: its state goes to
/// `dir/fit_state/` after every epoch ([`DEFAULT_CHECKPOINT_EVERY`]), an interrupted fit
/// continues from there, and the folder is removed once the ensemble is written
/// ([`fit_or_load_with`] sets the interval).
pub fn fit_or_load(
    dir: &Path,
    t: &Transitions,
    label: &str,
    cfg: &DynamicsConfig,
    observer: &mut dyn FitObserver,
) -> Result<FitOutcome> {
    fit_or_load_with(dir, t, label, cfg, observer, DEFAULT_CHECKPOINT_EVERY)
}

/// [`fit_or_load`] writing the fit state every `checkpoint_every` epochs; 0 = no state is
/// written nor resumed from (the folder is left alone).
pub fn fit_or_load_with(
    dir: &Path,
    t: &Transitions,
    label: &str,
    cfg: &DynamicsConfig,
    observer: &mut dyn FitObserver,
    checkpoint_every: usize,
) -> Result<FitOutcome> {
    cfg.validate()?;
    let fp = fingerprint(t, label);
    let path = dir.join(ENSEMBLE_FILE);
    let mut not_reused = None;
    if path.exists() {
        match reusable(&path, &fp, t, cfg) {
            Ok(ens) => {
                let report = std::fs::read(dir.join(REPORT_FILE))
                    .ok()
                    .and_then(|b| serde_json::from_slice(&b).ok());
                return Ok(FitOutcome {
                    ensemble: ens,
                    report,
                    loaded: true,
                    not_reused: None,
                    fingerprint: fp,
                    path,
                });
            }
            Err(why) => not_reused = Some(why),
        }
    }
    let data = TrainingData::from_transitions(t, cfg.drop_nonfinite)?;
    let state = dir.join(FIT_STATE_DIR);
    let state = (checkpoint_every > 0).then_some(state.as_path());
    let (ens, mut report) = fit_resumable(&data, cfg, observer, state, checkpoint_every)?;
    report.fingerprint = Some(fp.clone());
    maple_core::atomic_write(&dir.join(REPORT_FILE), to_json(&report).as_bytes())?;
    maple_core::atomic_write(&dir.join(CONFIG_FILE), to_json(cfg).as_bytes())?;
    ens.save(&path, Some(&fp))?;
    if let Some(state) = state {
        // The ensemble is complete: the state has served its purpose.
        let _ = std::fs::remove_dir_all(state);
    }
    Ok(FitOutcome {
        ensemble: ens,
        report: Some(report),
        loaded: false,
        not_reused,
        fingerprint: fp,
        path,
    })
}

/// The ensemble at `path` when it was fitted on data with fingerprint `fp`, with `cfg` and
/// `t`'s dims; otherwise why it is not reused.
fn reusable(
    path: &Path,
    fp: &str,
    t: &Transitions,
    cfg: &DynamicsConfig,
) -> std::result::Result<Ensemble, String> {
    let (ens, old_fp) = Ensemble::load(path).map_err(|e| format!("unreadable: {e}"))?;
    if old_fp.as_deref() != Some(fp) {
        Err(format!(
            "dataset fingerprint differs ({} vs {fp})",
            old_fp.as_deref().unwrap_or("none")
        ))
    } else if ens.config() != cfg {
        Err("config differs".into())
    } else if ens.obs_dim != t.obs_dim || ens.act_dim != t.act_dim {
        Err("dims differ".into())
    } else {
        Ok(ens)
    }
}

/// Pretty JSON of a plain serialisable struct (numbers, strings, vectors: cannot fail).
fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default()
}

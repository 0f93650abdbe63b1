//! [`DynamicsConfig`]: every constant of the ensemble and its fitting, defaults = the official
//! MAPLE code (`docs/REFERENCES.md` R2.3).

use serde::{Deserialize, Serialize};

use crate::error::{DynamicsError, Result};
use maple_nn::{AdamConfig, Init};

/// The probabilistic dynamics ensemble and how it is fitted.
///
/// `DynamicsConfig::default()` is the official MAPLE/MOPO D4RL setting. Source notes name the
/// reference file the value comes from (`maple/models/{constructor,bnn}.py` in
/// `xionghuichen/MAPLE`; MOPO = `tianheyu927/mopo`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsConfig {
    /// Ensemble size K (count). Official: 20 (`--model_suffix`), MAPLE-200: 200, NeoRL: 50.
    pub members: usize,
    /// Elites E kept for rollouts (count), the E members with the lowest holdout MSE. Official:
    /// `int(K/7·5)` = 14 for K = 20 (see [`default_elites`]).
    pub elites: usize,
    /// Units per hidden layer (count). Official: 200 (`constructor.py`); polixir 256.
    pub hidden_units: usize,
    /// Number of hidden layers (count), each followed by swish `x·sigmoid(x)`. Official: 4.
    pub hidden_layers: usize,
    /// L2 coefficient per hidden layer (dimensionless; loss term `wd·½‖W‖²`, weights only, no
    /// biases), one per hidden layer. Official: 2.5e-5, 5e-5, 7.5e-5, 7.5e-5.
    pub hidden_decay: Vec<f32>,
    /// L2 coefficient of the mean head (dimensionless). Official: 1e-4.
    pub mean_decay: f32,
    /// L2 coefficient of the separate log-variance head (dimensionless). Official: 1e-4.
    pub logvar_decay: f32,
    /// Initial learned upper log-variance bound (log of squared target units), shared by all
    /// members, one per output dim. Official: +0.5 (`bnn.py`, `max_logvar`).
    pub max_logvar_init: f32,
    /// Initial learned lower log-variance bound (log of squared target units). Official: −10.
    pub min_logvar_init: f32,
    /// Coefficient of the bound regulariser `c·Σ max_logvar − c·Σ min_logvar` (dimensionless).
    /// Official: 0.01.
    pub logvar_bound_reg: f32,
    /// Weight initialisation. Official: truncated normal (±2σ), σ = 1/(2√fan_in), zero biases.
    pub init: Init,
    /// Optimiser (Adam, every constant explicit). Official: `tf.train.AdamOptimizer(1e-3)` =
    /// lr 1e-3, β = (0.9, 0.999), ε = 1e-8 (TF's default ε is 1e-8 too), no decoupled decay.
    pub optimizer: AdamConfig,
    /// Minibatch rows per member per step (count). Official: 256.
    pub batch_size: usize,
    /// Holdout share of the rows (fraction in [0, 1]) before the cap. Official: 0.2.
    pub holdout_fraction: f64,
    /// Holdout cap (rows): holdout = `min(int(fraction·N), holdout_max)`. Official: 1000
    /// (`max_logging`), so D4RL runs validate on only 1000 rows.
    pub holdout_max: usize,
    /// Exact holdout size (rows) overriding fraction and cap; `None` = the reference rule.
    pub holdout_rows: Option<usize>,
    /// Early-stopping patience (epochs): stop once no member improved for more than this many
    /// consecutive epochs. Official: 5 (`max_epochs_since_update`).
    pub patience: usize,
    /// A member improves when `(best − current)/best > threshold` (dimensionless). Official
    /// MAPLE: 0; MOPO: 0.01.
    pub improvement_threshold: f32,
    /// Cap on training epochs (count); `None` = until early stopping. Official: none
    /// (`max_epochs=None`).
    pub max_epochs: Option<usize>,
    /// Cap on fitting wall time (seconds), checked after every epoch; `None` = no cap. Official:
    /// MOPO's `max_t` (none for D4RL).
    pub max_wall_secs: Option<f64>,
    /// Drop transitions containing NaN/inf instead of failing (bool). Reference: no check at all.
    pub drop_nonfinite: bool,
    /// Seed of every random draw of the fit (holdout split, init, bootstrap, shuffles). Official
    /// runs use 88. The split is documented in `docs/DYNAMICS.md`.
    pub seed: u64,
}

/// `int(K/7·5)`: the official elite count for K members (20 → 14, 200 → 142, 50 → 35).
pub fn default_elites(members: usize) -> usize {
    ((members as f64 / 7.0 * 5.0) as usize).max(1)
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        DynamicsConfig {
            members: 20,
            elites: default_elites(20),
            hidden_units: 200,
            hidden_layers: 4,
            hidden_decay: vec![2.5e-5, 5e-5, 7.5e-5, 7.5e-5],
            mean_decay: 1e-4,
            logvar_decay: 1e-4,
            max_logvar_init: 0.5,
            min_logvar_init: -10.0,
            logvar_bound_reg: 0.01,
            init: Init::TruncatedNormalFanIn,
            optimizer: AdamConfig::torch_adam(1e-3),
            batch_size: 256,
            holdout_fraction: 0.2,
            holdout_max: 1000,
            holdout_rows: None,
            patience: 5,
            improvement_threshold: 0.0,
            max_epochs: None,
            max_wall_secs: None,
            drop_nonfinite: false,
            seed: 88,
        }
    }
}

impl DynamicsConfig {
    /// The official MAPLE setting (same as `Default`).
    pub fn official() -> Self {
        Self::default()
    }

    /// MOPO's variant: identical except the improvement threshold 0.01.
    pub fn mopo() -> Self {
        DynamicsConfig { improvement_threshold: 0.01, ..Self::default() }
    }

    /// Holdout rows for a dataset of `n` usable rows.
    pub fn holdout_size(&self, n: usize) -> usize {
        self.holdout_rows.unwrap_or_else(|| {
            (((self.holdout_fraction * n as f64) as usize).min(self.holdout_max)).min(n)
        })
    }

    /// Checks every field; each error names the field and what would work.
    pub fn validate(&self) -> Result<()> {
        self.check_architecture()?;
        self.check_regularisers()?;
        check_optimizer(&self.optimizer)?;
        self.check_fitting()
    }

    /// Ensemble size, elites and the hidden layers.
    fn check_architecture(&self) -> Result<()> {
        if self.members == 0 {
            return bad("members", "must be at least 1".into());
        }
        if self.elites == 0 || self.elites > self.members {
            return bad(
                "elites",
                format!("must be in 1..={} (members), got {}", self.members, self.elites),
            );
        }
        if self.hidden_units == 0 {
            return bad("hidden_units", "must be at least 1".into());
        }
        if self.hidden_layers == 0 {
            return bad("hidden_layers", "must be at least 1".into());
        }
        if self.hidden_decay.len() != self.hidden_layers {
            return bad(
                "hidden_decay",
                format!(
                    "needs one value per hidden layer ({}), got {}",
                    self.hidden_layers,
                    self.hidden_decay.len()
                ),
            );
        }
        Ok(())
    }

    /// The L2 coefficients and the initial log-variance bounds.
    fn check_regularisers(&self) -> Result<()> {
        for (field, v) in [
            ("hidden_decay", self.hidden_decay.iter().copied().fold(0.0f32, f32::max)),
            ("hidden_decay", self.hidden_decay.iter().copied().fold(0.0f32, f32::min)),
            ("mean_decay", self.mean_decay),
            ("logvar_decay", self.logvar_decay),
            ("logvar_bound_reg", self.logvar_bound_reg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        if !self.hidden_decay.iter().all(|v| v.is_finite()) {
            return bad("hidden_decay", "must be finite".into());
        }
        if !(self.max_logvar_init.is_finite()
            && self.min_logvar_init.is_finite()
            && self.max_logvar_init > self.min_logvar_init)
        {
            return bad(
                "max_logvar_init",
                format!(
                    "must be finite and above min_logvar_init ({}), got {}",
                    self.min_logvar_init, self.max_logvar_init
                ),
            );
        }
        Ok(())
    }

    /// Minibatch, holdout, early stopping and the epoch and wall-time caps.
    fn check_fitting(&self) -> Result<()> {
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.holdout_fraction) {
            return bad(
                "holdout_fraction",
                format!("must be in [0, 1], got {}", self.holdout_fraction),
            );
        }
        if self.holdout_rows == Some(0) || (self.holdout_rows.is_none() && self.holdout_max == 0) {
            return bad(
                "holdout_rows",
                "the holdout must keep at least 1 row (early stopping and elites need it)".into(),
            );
        }
        if !(self.improvement_threshold.is_finite() && self.improvement_threshold >= 0.0) {
            return bad(
                "improvement_threshold",
                format!("must be finite and ≥ 0, got {}", self.improvement_threshold),
            );
        }
        if self.max_epochs == Some(0) {
            return bad("max_epochs", "must be at least 1 (or unset)".into());
        }
        if let Some(t) = self.max_wall_secs
            && !(t.is_finite() && t > 0.0)
        {
            return bad("max_wall_secs", format!("must be finite and > 0, got {t}"));
        }
        Ok(())
    }
}

/// The configuration error for `field`.
fn bad(field: &'static str, reason: String) -> Result<()> {
    Err(DynamicsError::Config { field, reason })
}

/// Adam's learning rate, β, ε and decoupled decay.
fn check_optimizer(o: &AdamConfig) -> Result<()> {
    if !(o.lr.is_finite() && o.lr > 0.0) {
        return bad("optimizer.lr", format!("must be finite and > 0, got {}", o.lr));
    }
    if !((0.0..1.0).contains(&o.beta1) && (0.0..1.0).contains(&o.beta2)) {
        return bad("optimizer.beta1", format!("β must be in [0, 1), got {o:?}"));
    }
    if !(o.eps.is_finite() && o.eps > 0.0) {
        return bad("optimizer.eps", format!("must be finite and > 0, got {}", o.eps));
    }
    if !(o.weight_decay.is_finite() && o.weight_decay >= 0.0) {
        return bad("optimizer.weight_decay", format!("must be ≥ 0, got {}", o.weight_decay));
    }
    Ok(())
}

#[cfg(test)]
mod tests;

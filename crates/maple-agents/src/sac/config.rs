//! [`SacConfig`] and the options the offline baselines add to SAC: the conservative critic
//! term of CQL and COMBO ([`ConservativeConfig`]; the baselines spec, §4–§5),
//! the deterministic backup ([`SacConfig::backup_entropy`]), MOBILE's temperature cap
//! ([`SacConfig::alpha_max`]) and the cosine-annealed actor learning rate
//! ([`SacConfig::actor_lr_decay_updates`]). Every option defaults to plain SAC, also for
//! configs written before it existed.

use crate::sac_core::UpdateOrder;

use super::SacError;

/// SAC's hyper-parameters. Every field is validated by [`SacConfig::validate`] before any
/// network is built.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SacConfig {
    /// Observation dimension `S`.
    pub obs_dim: usize,
    /// Action dimension `A` (actions live in `[−1, 1]^A`).
    pub act_dim: usize,
    /// Hidden layer widths of the actor and of each critic (ReLU). Reference: `[256, 256]`.
    pub hidden: Vec<usize>,
    /// Discount γ. Reference: 0.99.
    pub gamma: f32,
    /// Polyak coefficient τ of the target critics, applied after every update. Reference: 0.005.
    pub tau: f32,
    /// Actor Adam learning rate. Reference: 3e-4.
    pub actor_lr: f32,
    /// Critic Adam learning rate (each critic has its own Adam). Reference: 3e-4.
    pub critic_lr: f32,
    /// Adam learning rate on `log α`. Reference: 3e-4.
    pub alpha_lr: f32,
    /// Minibatch size of one update. Reference: 256.
    pub batch_size: usize,
    /// Initial temperature α. Reference: 1 (`log α = 0`).
    pub init_alpha: f32,
    /// Tune α towards the target entropy (`true`, the reference) or keep `init_alpha` fixed.
    pub auto_alpha: bool,
    /// Target entropy H̄; `None` = `−A` (the SAC paper / polixir; the official MAPLE uses −3).
    pub target_entropy: Option<f32>,
    /// Lower clamp of the actor's log standard deviation. Reference (rlkit, the D4RL behaviour
    /// policies' code): −20.
    pub log_std_min: f32,
    /// Upper clamp of the actor's log standard deviation. Reference: 2.
    pub log_std_max: f32,
    /// Clip of the Bellman target `y` to `[lo, hi]` (MAPLE's bounds, docs/REFERENCES.md R2.7,
    /// [`crate::context_sac::q_target_bounds`]); `None` (the default, and what configs written
    /// before the field existed read as) = no clip.
    #[serde(default)]
    pub q_target_bounds: Option<(f32, f32)>,
    /// Whether the actor or the temperature is updated first after the critics. Default (also
    /// for configs written before the field existed): [`UpdateOrder::CriticActorAlpha`].
    #[serde(default = "UpdateOrder::sac_default")]
    pub update_order: UpdateOrder,
    /// Whether the Bellman target carries the entropy term `−α log π(a′|s′)` (`true`, SAC, the
    /// default also for configs written before the field existed); `false` = the deterministic
    /// backup of CQL, COMBO and MOBILE (CQLo `deterministic_backup`, JCQL `backup_entropy`,
    /// KIT/MOB `deterministic_backup=True`).
    #[serde(default = "backup_entropy_default", skip_serializing_if = "is_true")]
    pub backup_entropy: bool,
    /// CQL(H)'s conservative term added to each critic's loss (CQL; COMBO on mixed batches);
    /// `None` (the default) = plain SAC critics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conservative: Option<ConservativeConfig>,
    /// Upper bound on α, applied after every temperature step by clamping
    /// `log α ≤ ln(alpha_max)`: MOBILE's `α ∈ [0, 1]` (MOB `policies/mobile.py::learn`, which
    /// clamps the α it uses rather than `log α`). `None` (the default) = no bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha_max: Option<f32>,
    /// `Some(T)`: cosine decay of the actor's learning rate over `T` updates, `lr_t = actor_lr ·
    /// (1 + cos(π · min(t, T)/T)) / 2` before update `t` (0-based) — COMBO and MOBILE anneal it
    /// to 0 over training (KIT `run_combo.py`, MOB `default.py` `lr_scheduler`, per epoch there,
    /// per update here). `None` (the default) = constant `actor_lr`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actor_lr_decay_updates: Option<u64>,
}

fn backup_entropy_default() -> bool {
    true
}

/// The new fields are left out of a written config at their defaults, so the `config.toml` of
/// the algorithms that do not use them reads as before they existed.
fn is_true(v: &bool) -> bool {
    *v
}

/// The conservative critic term of CQL(H) with importance sampling (Kumar et al. 2020): for each
/// push-down state, `T · logsumexp` over `3N` candidate actions' Q, minus the data's Q.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ConservativeConfig {
    /// α_cql, the weight of the term in each critic's loss. Default 5.0 (JCQL
    /// `cql_min_q_weight`; CORL 10.0, CQLo script 1.0 with Lagrange; COMBO's β per task, KIT
    /// `run_combo.py`).
    pub weight: f32,
    /// N, the actions sampled per state from each of the three proposals (uniform, π(·|s),
    /// π(·|s′)). Default 10 (CQLo, JCQL, CORL and KIT alike).
    pub samples: usize,
    /// T, the logsumexp temperature. Default 1.0 (CQLo, JCQL, CORL and KIT alike).
    pub temperature: f32,
    /// The Lagrange (automatic) form of the weight; `None` (the default, JCQL `cql_lagrange =
    /// False`) = the fixed weight.
    pub lagrange: Option<CqlLagrange>,
    /// The states the push-down term runs over. Default [`ConservativeStates::All`] (CQL).
    pub states: ConservativeStates,
}

/// CQL's Lagrange form (JCQL/CORL): `L_C,k = α′ · α_cql · (diff_k − τ)`, `α′ = clamp(exp(log
/// α′), 0, 1e6)`, and `α′` ascends `(L_C,1 + L_C,2)/2` by one Adam step per update.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CqlLagrange {
    /// τ, the target gap. Default 5.0 (the CQLo D4RL script's Lagrange threshold).
    pub target_gap: f32,
    /// Initial `log α′`. Default 1.0 (JCQL `Scalar(1.0)`; CORL 1.0; CQLo 0).
    pub log_alpha_prime_init: f32,
    /// Adam learning rate on `log α′`. Default 3e-4 (= the critic lr: CQLo, JCQL `qf_lr`).
    pub lr: f32,
}

impl Default for CqlLagrange {
    fn default() -> Self {
        CqlLagrange { target_gap: 5.0, log_alpha_prime_init: 1.0, lr: 3e-4 }
    }
}

/// Which batch rows the conservative push-down (logsumexp) term runs over; the push-up term
/// `mean Q_k(s, a)` always runs over the batch's real rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConservativeStates {
    /// Every batch row: CQL (all rows real), KIT COMBO `rho_s = mix`.
    #[default]
    All,
    /// Only the batch's model rows (rows ≥ `n_real` of [`crate::sac::Sac::update_mixed`]; all
    /// rows when there are none): the COMBO paper's `s ~ d^π_M̂`, our COMBO default.
    Model,
}

impl Default for ConservativeConfig {
    fn default() -> Self {
        Self::cql()
    }
}

impl ConservativeConfig {
    /// CQL's defaults (JCQL): α_cql 5, N 10, T 1, no Lagrange, push-down over every row.
    pub fn cql() -> Self {
        ConservativeConfig {
            weight: 5.0,
            samples: 10,
            temperature: 1.0,
            lagrange: None,
            states: ConservativeStates::All,
        }
    }

    /// COMBO's form (KIT `COMBOPolicy`): weight β (per task, KIT `run_combo.py`), N 10, T 1, no
    /// Lagrange, push-down over the model rows (the paper's `d^π_M̂`).
    pub fn combo(beta: f32) -> Self {
        ConservativeConfig { weight: beta, states: ConservativeStates::Model, ..Self::cql() }
    }

    /// Checks every field; `Err((field, why))` names the first that fails.
    fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.weight.is_finite() && self.weight >= 0.0) {
            return Err(("conservative.weight", format!("{} must be ≥ 0 and finite", self.weight)));
        }
        if self.samples == 0 {
            return Err(("conservative.samples", "need at least 1 action per proposal".into()));
        }
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            let why = format!("{} must be positive and finite", self.temperature);
            return Err(("conservative.temperature", why));
        }
        if let Some(l) = &self.lagrange {
            if !(l.target_gap.is_finite() && l.log_alpha_prime_init.is_finite()) {
                let why = "target_gap and log_alpha_prime_init must be finite".to_string();
                return Err(("conservative.lagrange", why));
            }
            if !(l.lr.is_finite() && l.lr > 0.0) {
                let why = format!("{} must be positive and finite", l.lr);
                return Err(("conservative.lagrange.lr", why));
            }
        }
        Ok(())
    }
}

impl SacConfig {
    /// The reference defaults for an `obs_dim`-dimensional observation and `act_dim` actions.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        SacConfig {
            obs_dim,
            act_dim,
            hidden: vec![256, 256],
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            batch_size: 256,
            init_alpha: 1.0,
            auto_alpha: true,
            target_entropy: None,
            log_std_min: -20.0,
            log_std_max: 2.0,
            q_target_bounds: None,
            update_order: UpdateOrder::sac_default(),
            backup_entropy: backup_entropy_default(),
            conservative: None,
            alpha_max: None,
            actor_lr_decay_updates: None,
        }
    }

    /// The target entropy actually used.
    pub fn target_entropy(&self) -> f32 {
        self.target_entropy.unwrap_or(-(self.act_dim as f32))
    }

    /// The actor's learning rate for the update after `t` updates: `actor_lr`, or its cosine
    /// decay `actor_lr · (1 + cos(π · min(t, T)/T)) / 2` with
    /// [`SacConfig::actor_lr_decay_updates`] = `Some(T)` (computed in `f64`).
    pub fn actor_lr_at(&self, t: u64) -> f32 {
        crate::sac_core::cosine_lr(self.actor_lr, t, self.actor_lr_decay_updates)
    }

    /// Checks every field; the message says what to change.
    pub fn validate(&self) -> Result<(), SacError> {
        let bad = |field: &'static str, reason: String| Err(SacError::Config { field, reason });
        if self.obs_dim == 0 || self.act_dim == 0 {
            return bad("obs_dim/act_dim", "dimensions must be positive".into());
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", format!("{:?}: need at least one positive width", self.hidden));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma", format!("{} is outside [0, 1]", self.gamma));
        }
        let rates = [self.actor_lr, self.critic_lr, self.alpha_lr, self.init_alpha];
        if let Err((f, why)) = crate::sac_core::check_rates(self.tau, rates) {
            return bad(f, why);
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive".into());
        }
        if self.log_std_min.partial_cmp(&self.log_std_max) != Some(std::cmp::Ordering::Less) {
            return bad("log_std_min", "must be below log_std_max".into());
        }
        if let Some((lo, hi)) = self.q_target_bounds
            && lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less)
        {
            return bad("q_target_bounds", format!("({lo}, {hi}): need lo < hi"));
        }
        self.validate_options()
    }

    /// The checks of the baselines' options (conservative term, α cap, actor lr decay).
    fn validate_options(&self) -> Result<(), SacError> {
        let bad = |field: &'static str, reason: String| Err(SacError::Config { field, reason });
        if let Some(c) = &self.conservative
            && let Err((f, why)) = c.check()
        {
            return bad(f, why);
        }
        if let Some(m) = self.alpha_max
            && !(m.is_finite() && m > 0.0)
        {
            return bad("alpha_max", format!("{m} must be positive and finite"));
        }
        if self.actor_lr_decay_updates == Some(0) {
            return bad("actor_lr_decay_updates", "need T ≥ 1 updates (or None)".into());
        }
        Ok(())
    }
}

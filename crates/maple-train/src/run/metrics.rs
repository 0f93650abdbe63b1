//! What a run records per epoch: the update means of an epoch, the `metrics.csv` columns and
//! one row of them.

use serde::{Deserialize, Serialize};

use crate::rollout::RolloutStats;

/// Epoch means of the update metrics (`train/…` columns).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateMeans {
    /// `train/qf1_loss`.
    pub qf1_loss: f64,
    /// `train/qf2_loss`.
    pub qf2_loss: f64,
    /// `train/q1_mean`: mean Q1 on the batches.
    pub q1_mean: f64,
    /// `train/target_q_mean` (only the context SAC reports it; NaN in the CSV otherwise).
    pub target_q_mean: Option<f64>,
    /// `train/actor_loss`.
    pub actor_loss: f64,
    /// `train/alpha`.
    pub alpha: f64,
    /// `train/alpha_loss`.
    pub alpha_loss: f64,
    /// `train/entropy`.
    pub entropy: f64,
    /// `train/target_clipped_low`: share of Bellman targets raised to the Q lower bound
    /// (context SAC only; NaN in the CSV otherwise).
    pub target_clipped_low: Option<f64>,
    /// `train/target_clipped_high`: share lowered to the Q upper bound.
    pub target_clipped_high: Option<f64>,
    /// `train/vae_state`, `train/vae_reward`, `train/vae_kl`: the VariBAD auxiliary task's
    /// unweighted terms, mean of both extractors (`varibad-maple`, `varibad`; NaN otherwise).
    pub vae: Option<[f64; 3]>,
    /// The comparison suite's own terms (`train/cql_gap` … `train/bellman_penalty`).
    #[serde(default)]
    pub terms: SuiteTerms,
}

/// A mean over only the updates that computed the value (a term of some algorithms only, or of
/// some updates only, as TD3+BC's delayed actor step): absent when none did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PartialMean {
    sum: f64,
    count: u64,
}

impl PartialMean {
    /// One update's value.
    pub fn of(x: f64) -> Self {
        PartialMean { sum: x, count: 1 }
    }

    /// Adds `other`'s updates.
    pub fn add(&mut self, other: &PartialMean) {
        self.sum += other.sum;
        self.count += other.count;
    }

    /// The mean over the updates that computed it (`None` when none did).
    pub fn value(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

/// The comparison suite's own diagnostics: the terms each of its papers reads, NaN in the CSV
/// for the algorithms without them. Each is the mean over the epoch's updates that computed it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuiteTerms {
    /// `train/cql_gap`: CQL's and COMBO's `(diff_1 + diff_2)/2`, the pushed-down
    /// `T·logsumexp Q` over the pushed-up `Q(s, a)` (before the critic step).
    pub cql_gap: PartialMean,
    /// `train/cql_alpha_prime`: the Lagrange multiplier α′ after its step (Lagrange form only).
    pub cql_alpha_prime: PartialMean,
    /// `train/bc_lambda`: TD3+BC's `λ = α / mean|Q(s, π(s))|` (actor steps only).
    pub bc_lambda: PartialMean,
    /// `train/bc_loss`: TD3+BC's behaviour-cloning term `mean (π(s) − a)²` (actor steps only).
    pub bc_loss: PartialMean,
    /// `train/value_loss`: IQL's expectile loss `L_V` (before the value step).
    pub value_loss: PartialMean,
    /// `train/v_mean`: IQL's mean `V(s)` on the batch (before the value step).
    pub v_mean: PartialMean,
    /// `train/adv_weight_mean`: IQL's mean advantage weight `min(exp(β·A), 100)`.
    pub adv_weight_mean: PartialMean,
    /// `train/bellman_penalty`: MOBILE's mean penalty `u` over the batch's model rows.
    pub bellman_penalty: PartialMean,
}

impl SuiteTerms {
    /// `(column, mean)` of every term, in [`METRIC_COLUMNS`] order.
    pub fn columns(&self) -> [(&'static str, PartialMean); 8] {
        [
            ("train/cql_gap", self.cql_gap),
            ("train/cql_alpha_prime", self.cql_alpha_prime),
            ("train/bc_lambda", self.bc_lambda),
            ("train/bc_loss", self.bc_loss),
            ("train/value_loss", self.value_loss),
            ("train/v_mean", self.v_mean),
            ("train/adv_weight_mean", self.adv_weight_mean),
            ("train/bellman_penalty", self.bellman_penalty),
        ]
    }

    /// Adds `other`'s updates to every term.
    pub fn add(&mut self, other: &SuiteTerms) {
        for (a, b) in [
            (&mut self.cql_gap, &other.cql_gap),
            (&mut self.cql_alpha_prime, &other.cql_alpha_prime),
            (&mut self.bc_lambda, &other.bc_lambda),
            (&mut self.bc_loss, &other.bc_loss),
            (&mut self.value_loss, &other.value_loss),
            (&mut self.v_mean, &other.v_mean),
            (&mut self.adv_weight_mean, &other.adv_weight_mean),
            (&mut self.bellman_penalty, &other.bellman_penalty),
        ] {
            a.add(b);
        }
    }
}

impl From<&maple_agents::context_sac::ContextSacMetrics> for UpdateMeans {
    fn from(m: &maple_agents::context_sac::ContextSacMetrics) -> Self {
        UpdateMeans {
            qf1_loss: m.qf1_loss as f64,
            qf2_loss: m.qf2_loss as f64,
            q1_mean: m.q1_mean as f64,
            target_q_mean: Some(m.target_q_mean as f64),
            actor_loss: m.actor_loss as f64,
            alpha: m.alpha as f64,
            alpha_loss: m.alpha_loss as f64,
            entropy: m.entropy as f64,
            target_clipped_low: Some(m.target_clipped_low as f64),
            target_clipped_high: Some(m.target_clipped_high as f64),
            vae: m.vae.map(|v| [v.state as f64, v.reward as f64, v.kl as f64]),
            terms: SuiteTerms::default(),
        }
    }
}

impl From<&maple_agents::sac::SacMetrics> for UpdateMeans {
    fn from(m: &maple_agents::sac::SacMetrics) -> Self {
        UpdateMeans {
            qf1_loss: m.qf1_loss as f64,
            qf2_loss: m.qf2_loss as f64,
            q1_mean: m.q1_mean as f64,
            target_q_mean: None,
            actor_loss: m.actor_loss as f64,
            alpha: m.alpha as f64,
            alpha_loss: m.alpha_loss as f64,
            entropy: m.entropy as f64,
            target_clipped_low: None,
            target_clipped_high: None,
            vae: None,
            terms: SuiteTerms::default(),
        }
    }
}

/// Sum of two optional means (a missing one counts as absent, not zero).
fn add_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a + b),
        (None, b) => b,
        (a, None) => a,
    }
}

impl UpdateMeans {
    /// `(column, value)` of every reported metric, in [`METRIC_COLUMNS`] order.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        let mut v = vec![
            ("train/qf1_loss", self.qf1_loss),
            ("train/qf2_loss", self.qf2_loss),
            ("train/q1_mean", self.q1_mean),
        ];
        if let Some(t) = self.target_q_mean {
            v.push(("train/target_q_mean", t));
        }
        v.extend([
            ("train/actor_loss", self.actor_loss),
            ("train/alpha", self.alpha),
            ("train/alpha_loss", self.alpha_loss),
            ("train/entropy", self.entropy),
        ]);
        if let Some(x) = self.target_clipped_low {
            v.push(("train/target_clipped_low", x));
        }
        if let Some(x) = self.target_clipped_high {
            v.push(("train/target_clipped_high", x));
        }
        if let Some([st, rw, kl]) = self.vae {
            v.extend([("train/vae_state", st), ("train/vae_reward", rw), ("train/vae_kl", kl)]);
        }
        v.extend(self.terms.columns().iter().filter_map(|&(c, m)| m.value().map(|x| (c, x))));
        v
    }

    /// Adds `x` (one update's values) to these running sums.
    pub fn add(&mut self, x: &UpdateMeans) {
        self.qf1_loss += x.qf1_loss;
        self.qf2_loss += x.qf2_loss;
        self.q1_mean += x.q1_mean;
        self.target_q_mean = add_opt(self.target_q_mean, x.target_q_mean);
        self.target_clipped_low = add_opt(self.target_clipped_low, x.target_clipped_low);
        self.target_clipped_high = add_opt(self.target_clipped_high, x.target_clipped_high);
        self.vae = match (self.vae, x.vae) {
            (Some(a), Some(b)) => Some([a[0] + b[0], a[1] + b[1], a[2] + b[2]]),
            (a, b) => a.or(b),
        };
        self.actor_loss += x.actor_loss;
        self.alpha += x.alpha;
        self.alpha_loss += x.alpha_loss;
        self.entropy += x.entropy;
        self.terms.add(&x.terms);
    }

    /// Divides every sum by `n` (the [`SuiteTerms`] keep their own counts).
    pub fn scale(&mut self, n: usize) {
        let k = 1.0 / n.max(1) as f64;
        for x in [
            &mut self.qf1_loss,
            &mut self.qf2_loss,
            &mut self.q1_mean,
            &mut self.actor_loss,
            &mut self.alpha,
            &mut self.alpha_loss,
            &mut self.entropy,
        ] {
            *x *= k;
        }
        for t in
            [&mut self.target_q_mean, &mut self.target_clipped_low, &mut self.target_clipped_high]
                .into_iter()
                .flatten()
        {
            *t *= k;
        }
        for t in self.vae.iter_mut().flatten() {
            *t *= k;
        }
    }
}

/// `metrics.csv`'s header, one entry per column; the order never changes (new columns are only
/// ever appended to a group). `time/*` are wall seconds (they differ between identical runs).
pub const METRIC_COLUMNS: [&str; 43] = [
    "epoch",
    "updates",
    "time/epoch_secs",
    "time/rollout_secs",
    "time/update_secs",
    "time/eval_secs",
    "rollout/rows",
    "rollout/valid_steps",
    "rollout/terminated_frac",
    "rollout/mean_length",
    "rollout/penalty_mean",
    "rollout/penalty_max",
    "rollout/reward_raw_mean",
    "rollout/reward_mean",
    "rollout/state_clipped",
    "rollout/bound_cut_frac",
    "model_pool/rows",
    "train/qf1_loss",
    "train/qf2_loss",
    "train/q1_mean",
    "train/target_q_mean",
    "train/actor_loss",
    "train/alpha",
    "train/alpha_loss",
    "train/entropy",
    "train/target_clipped_low",
    "train/target_clipped_high",
    "train/vae_state",
    "train/vae_reward",
    "train/vae_kl",
    "train/cql_gap",
    "train/cql_alpha_prime",
    "train/bc_lambda",
    "train/bc_loss",
    "train/value_loss",
    "train/v_mean",
    "train/adv_weight_mean",
    "train/bellman_penalty",
    "eval/return_mean",
    "eval/return_std",
    "eval/length_mean",
    "eval/normalized_score",
    "refreshed",
];

/// One epoch's record (a `metrics.csv` row).
#[derive(Clone, Debug, PartialEq)]
pub struct EpochMetrics {
    /// 0-based epoch.
    pub epoch: usize,
    /// Agent updates so far.
    pub updates: u64,
    /// Wall seconds of the whole epoch.
    pub epoch_secs: f64,
    /// Wall seconds of the rollouts.
    pub rollout_secs: f64,
    /// Wall seconds of the updates.
    pub update_secs: f64,
    /// Wall seconds of the evaluation.
    pub eval_secs: f64,
    /// What the rollouts produced (all zero without a model).
    pub rollout: RolloutStats,
    /// Rows in the model buffer after the push (windows for MAPLE, transitions for SAC).
    pub model_pool_rows: usize,
    /// Epoch means of the update metrics.
    pub train: UpdateMeans,
    /// Mean evaluation return (NaN without evaluation).
    pub eval_return_mean: f64,
    /// Its population std.
    pub eval_return_std: f64,
    /// Mean evaluation episode length.
    pub eval_length_mean: f64,
    /// D4RL-normalised score of the mean return (×100).
    pub eval_normalized_score: f64,
    /// Whether the end-of-epoch work refreshed the env pool's hidden states.
    pub refreshed: bool,
}

impl EpochMetrics {
    /// The row in [`METRIC_COLUMNS`] order.
    pub fn csv_row(&self) -> String {
        let r = &self.rollout;
        let rows = r.rows.max(1) as f64;
        let t = &self.train;
        let mut v: Vec<String> = vec![
            self.epoch.to_string(),
            self.updates.to_string(),
            format!("{:.3}", self.epoch_secs),
            format!("{:.3}", self.rollout_secs),
            format!("{:.3}", self.update_secs),
            format!("{:.3}", self.eval_secs),
            r.rows.to_string(),
            r.valid_steps.to_string(),
            (r.terminated as f64 / rows).to_string(),
            (r.valid_steps as f64 / rows).to_string(),
            r.penalty_mean.to_string(),
            r.penalty_max.to_string(),
            r.reward_raw_mean.to_string(),
            r.reward_mean.to_string(),
            r.state_clipped.to_string(),
            (r.bound_cut as f64 / rows).to_string(),
            self.model_pool_rows.to_string(),
            t.qf1_loss.to_string(),
            t.qf2_loss.to_string(),
            t.q1_mean.to_string(),
            t.target_q_mean.unwrap_or(f64::NAN).to_string(),
            t.actor_loss.to_string(),
            t.alpha.to_string(),
            t.alpha_loss.to_string(),
            t.entropy.to_string(),
            t.target_clipped_low.unwrap_or(f64::NAN).to_string(),
            t.target_clipped_high.unwrap_or(f64::NAN).to_string(),
            t.vae.map_or(f64::NAN, |v| v[0]).to_string(),
            t.vae.map_or(f64::NAN, |v| v[1]).to_string(),
            t.vae.map_or(f64::NAN, |v| v[2]).to_string(),
        ];
        v.extend(t.terms.columns().iter().map(|(_, m)| m.value().unwrap_or(f64::NAN).to_string()));
        v.extend([
            self.eval_return_mean.to_string(),
            self.eval_return_std.to_string(),
            self.eval_length_mean.to_string(),
            self.eval_normalized_score.to_string(),
            u8::from(self.refreshed).to_string(),
        ]);
        debug_assert_eq!(v.len(), METRIC_COLUMNS.len());
        v.join(",")
    }
}

/// `csv` (a `metrics.csv`) in [`METRIC_COLUMNS`]' order: every column found by its name, a
/// column its header lacks written `NaN` (a file from before that column existed), columns
/// no longer known dropped. A file already in today's columns comes back unchanged.
pub fn with_current_columns(csv: &str) -> String {
    let mut lines = csv.lines();
    let Some(header) = lines.next() else {
        return format!("{}\n", METRIC_COLUMNS.join(","));
    };
    let current = METRIC_COLUMNS.join(",");
    if header == current {
        return csv.to_string();
    }
    let old: Vec<&str> = header.split(',').collect();
    let at: Vec<Option<usize>> =
        METRIC_COLUMNS.iter().map(|c| old.iter().position(|o| o == c)).collect();
    let mut out = current;
    out.push('\n');
    for line in lines.filter(|l| !l.is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        let row: Vec<&str> =
            at.iter().map(|k| k.and_then(|k| cells.get(k).copied()).unwrap_or("NaN")).collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests;

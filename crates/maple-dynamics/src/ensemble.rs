//! A fitted ensemble: prediction for all members (the rollout path) or one member per row,
//! Gaussian sampling with an explicit RNG, and the uncertainty penalties.

use maple_core::Rng;
use maple_data::Normalizer;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::DynamicsConfig;
use crate::error::{DynamicsError, Result};
use crate::net::Net;

/// Which members a penalty looks at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MemberSet {
    /// Every trained member (official MAPLE: all 20 or 200, elites or not).
    All,
    /// Only the elites (polixir: the 14 selected members).
    Elites,
}

/// The reward penalty `U(s, a)` of a model transition (`r̃ = r − λ·U`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Penalty {
    /// "Aleatoric", the paper's and both MAPLE codes' choice: `max_k ‖σ_k(s, a)‖₂`, σ the
    /// per-member std vector over all `1 + S` output dims (reward included).
    MaxStdNorm {
        /// Members the max runs over.
        members: MemberSet,
    },
    /// Ensemble disagreement (polixir's `uncertainty_mode='disagreement'`):
    /// `max_k ‖μ_k − μ̄‖₂` over the next-state dims (reward excluded), `μ̄` the mean over the
    /// same members.
    Disagreement {
        /// Members the mean and max run over.
        members: MemberSet,
    },
    /// Ensemble std: `‖std_k(μ_k)‖₂` over the next-state dims — the L2 norm of the per-dim
    /// population std (ddof 0) of the members' means.
    EnsembleStd {
        /// Members the std runs over.
        members: MemberSet,
    },
}

impl Default for Penalty {
    /// The official choice: `MaxStdNorm` over all members.
    fn default() -> Self {
        Penalty::MaxStdNorm { members: MemberSet::All }
    }
}

/// Reusable buffers of one all-member prediction on up to `capacity` rows: allocate once, pass
/// to [`Ensemble::predict_into`] every rollout step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prediction {
    /// Members K.
    pub members: usize,
    /// Rows N of the last prediction.
    pub rows: usize,
    /// Output width `1 + S`.
    pub out_dim: usize,
    /// `[N, S + A]` standardised inputs (scratch).
    pub inputs: Vec<f32>,
    /// `[K, N, 1 + S]`: per member, reward mean then next-state mean (`s` added back).
    pub mean: Vec<f32>,
    /// `[K, N, 1 + S]`: bounded log-variances of the same.
    pub logvar: Vec<f32>,
    /// `[K]`: which members the last prediction computed (all, unless it was
    /// [`Ensemble::predict_members_into`]; empty = all); sampling from or penalising over
    /// another member is an error.
    pub computed: Vec<bool>,
}

impl Prediction {
    /// Buffers for `members` members, `rows` rows, `in_dim` inputs and `out_dim` outputs.
    pub fn with_capacity(members: usize, rows: usize, in_dim: usize, out_dim: usize) -> Self {
        Prediction {
            members,
            rows: 0,
            out_dim,
            inputs: Vec::with_capacity(rows * in_dim),
            mean: Vec::with_capacity(members * rows * out_dim),
            logvar: Vec::with_capacity(members * rows * out_dim),
            computed: Vec::with_capacity(members),
        }
    }

    /// An error unless every member in `members` was computed by the last prediction.
    fn check_computed(&self, members: &[usize], what: &str) -> Result<()> {
        let missing =
            |k: usize| !self.computed.is_empty() && !self.computed.get(k).copied().unwrap_or(false);
        match members.iter().find(|&&k| k < self.members && missing(k)) {
            None => Ok(()),
            Some(k) => Err(DynamicsError::Shape {
                what: what.to_string(),
                expected: "members computed by the last prediction".into(),
                found: format!("member {k}, which was not computed"),
            }),
        }
    }

    /// Member `k`'s means `[N, 1 + S]`.
    pub fn member_mean(&self, k: usize) -> &[f32] {
        let w = self.rows * self.out_dim;
        &self.mean[k * w..(k + 1) * w]
    }

    /// Member `k`'s log-variances `[N, 1 + S]`.
    pub fn member_logvar(&self, k: usize) -> &[f32] {
        let w = self.rows * self.out_dim;
        &self.logvar[k * w..(k + 1) * w]
    }

    /// Draws one Gaussian sample per row from the member `members[r]` chosen for that row:
    /// `y = μ + e^{lv/2}·ε`, `ε ~ N(0, I)` drawn row by row from `rng`. Writes the reward
    /// `[N]` and next observation `[N, S]`.
    pub fn sample(
        &self,
        members: &[usize],
        rng: &mut Rng,
        reward: &mut [f32],
        next_obs: &mut [f32],
    ) -> Result<()> {
        self.per_row(members, reward, next_obs, |m, lv| m + (0.5 * lv).exp() * rng.normal())
    }

    /// Writes the mean `μ` of the member `members[r]` chosen for each row, without noise and
    /// without random draws: the reward `[N]` and next observation `[N, S]`.
    pub fn means(&self, members: &[usize], reward: &mut [f32], next_obs: &mut [f32]) -> Result<()> {
        self.per_row(members, reward, next_obs, |m, _| m)
    }

    /// Writes `value(μ, lv)` of each row's member `members[r]`, row by row: the reward, then the
    /// next observation's dimensions in order.
    fn per_row(
        &self,
        members: &[usize],
        reward: &mut [f32],
        next_obs: &mut [f32],
        mut value: impl FnMut(f32, f32) -> f32,
    ) -> Result<()> {
        let (n, o) = (self.rows, self.out_dim);
        let s = o - 1;
        check_len("members", members.len(), n)?;
        check_len("reward", reward.len(), n)?;
        check_len("next_obs", next_obs.len(), n * s)?;
        self.check_computed(members, "sampled member")?;
        for r in 0..n {
            let k = members[r];
            if k >= self.members {
                return Err(DynamicsError::Shape {
                    what: format!("members[{r}]"),
                    expected: format!("a member index < {}", self.members),
                    found: k.to_string(),
                });
            }
            let base = (k * n + r) * o;
            let (m, lv) = (&self.mean[base..base + o], &self.logvar[base..base + o]);
            reward[r] = value(m[0], lv[0]);
            for j in 0..s {
                next_obs[r * s + j] = value(m[1 + j], lv[1 + j]);
            }
        }
        Ok(())
    }
}

fn check_len(what: &str, found: usize, expected: usize) -> Result<()> {
    if found != expected {
        return Err(DynamicsError::Shape {
            what: what.into(),
            expected: format!("{expected} values"),
            found: format!("{found} values"),
        });
    }
    Ok(())
}

/// A fitted probabilistic dynamics ensemble: K Gaussian models of `[r, Δs]` given `[s, a]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Ensemble {
    pub(crate) config: DynamicsConfig,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) net: Net,
    pub(crate) scaler: Normalizer,
    pub(crate) elites: Vec<usize>,
    /// `net`'s parameters with the weights transposed, for the inference passes
    /// ([`Net::transposed`]: the faster product layout; within rounding of the `[out, in]`
    /// path, see `Net::forward_block`).
    pub(crate) transposed: Vec<f32>,
}

impl Ensemble {
    pub(crate) fn from_parts(
        config: DynamicsConfig,
        obs_dim: usize,
        act_dim: usize,
        net: Net,
        scaler: Normalizer,
        elites: Vec<usize>,
    ) -> Self {
        let transposed = net.transposed();
        Ensemble { config, obs_dim, act_dim, net, scaler, elites, transposed }
    }

    /// The configuration it was fitted with.
    pub fn config(&self) -> &DynamicsConfig {
        &self.config
    }
    /// Observation width S.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Action width A.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    /// Members K.
    pub fn members(&self) -> usize {
        self.net.members
    }
    /// Output width `1 + S` (reward, then state).
    pub fn out_dim(&self) -> usize {
        1 + self.obs_dim
    }
    /// The elites, best first.
    pub fn elites(&self) -> &[usize] {
        &self.elites
    }
    /// The input scaler (fitted on the training split).
    pub fn scaler(&self) -> &Normalizer {
        &self.scaler
    }
    /// The learned log-variance bounds `(max, min)`, `[1 + S]` each.
    pub fn logvar_bounds(&self) -> (&[f32], &[f32]) {
        (&self.net.max_logvar, &self.net.min_logvar)
    }

    /// A uniformly random elite for each of `out.len()` rows (official rollouts: a fresh elite
    /// per sample per step).
    pub fn random_elites(&self, rng: &mut Rng, out: &mut [usize]) {
        for m in out {
            *m = self.elites[rng.below(self.elites.len())];
        }
    }

    fn check_inputs(&self, obs: &[f32], act: &[f32], n: usize) -> Result<()> {
        let (s, a) = (self.obs_dim, self.act_dim);
        if obs.len() != n * s {
            return Err(DynamicsError::Shape {
                what: "observations".into(),
                expected: format!("[{n}, {s}] = {} values", n * s),
                found: format!("{} values", obs.len()),
            });
        }
        if act.len() != n * a {
            return Err(DynamicsError::Shape {
                what: "actions".into(),
                expected: format!("[{n}, {a}] = {} values", n * a),
                found: format!("{} values", act.len()),
            });
        }
        Ok(())
    }

    /// Writes standardised `[s, a]` rows into `x` (resized to `n·(S+A)`; no allocation once it
    /// has the capacity).
    pub(crate) fn standardise(&self, obs: &[f32], act: &[f32], n: usize, x: &mut Vec<f32>) {
        let (s, a) = (self.obs_dim, self.act_dim);
        let d = s + a;
        x.resize(n * d, 0.0);
        let (mean, std) = (&self.scaler.mean, &self.scaler.std);
        x.par_chunks_mut(d * 1024).enumerate().for_each(|(c, xc)| {
            for (r, row) in xc.chunks_exact_mut(d).enumerate() {
                let g = c * 1024 + r;
                row[..s].copy_from_slice(&obs[g * s..(g + 1) * s]);
                row[s..].copy_from_slice(&act[g * a..(g + 1) * a]);
                for ((v, m), sd) in row.iter_mut().zip(mean).zip(std) {
                    *v = (*v - m) / sd;
                }
            }
        });
    }

    /// The rollout path: every member on the same `n` rows `obs` `[n, S]`, `act` `[n, A]`,
    /// forward only, blocked over (member, 128-row block) tasks in parallel, into `out`'s
    /// preallocated buffers (resized to `n` rows; no allocation once they have the capacity).
    /// Means are `[r, s′]` (the state part has `s` added back), log-variances bounded.
    pub fn predict_into(
        &self,
        obs: &[f32],
        act: &[f32],
        n: usize,
        out: &mut Prediction,
    ) -> Result<()> {
        self.predict_where(obs, act, n, &vec![true; self.members()], out)
    }

    /// [`Ensemble::predict_into`] for the listed members only (for a rollout whose samples
    /// and penalty use the elites alone): the listed members' outputs are bitwise those of the
    /// all-member call; the others are marked not computed in [`Prediction::computed`] and
    /// filled with NaN.
    pub fn predict_members_into(
        &self,
        obs: &[f32],
        act: &[f32],
        n: usize,
        members: &[usize],
        out: &mut Prediction,
    ) -> Result<()> {
        let mut which = vec![false; self.members()];
        for &k in members {
            if k >= self.members() {
                return Err(DynamicsError::Shape {
                    what: "predicted members".into(),
                    expected: format!("indices < {}", self.members()),
                    found: format!("{members:?}"),
                });
            }
            which[k] = true;
        }
        self.predict_where(obs, act, n, &which, out)
    }

    fn predict_where(
        &self,
        obs: &[f32],
        act: &[f32],
        n: usize,
        which: &[bool],
        out: &mut Prediction,
    ) -> Result<()> {
        self.check_inputs(obs, act, n)?;
        let (k, o, s) = (self.members(), self.out_dim(), self.obs_dim);
        self.standardise(obs, act, n, &mut out.inputs);
        out.members = k;
        out.rows = n;
        out.out_dim = o;
        out.mean.resize(k * n * o, 0.0);
        out.logvar.resize(k * n * o, 0.0);
        out.computed.clear();
        out.computed.extend_from_slice(which);
        let t = Some(&self.transposed[..]);
        self.net.infer_normalized_where(&out.inputs, n, which, &mut out.mean, &mut out.logvar, t);
        // Δs → s′ = s + Δs; members not computed are NaN.
        out.mean
            .par_chunks_mut(n * o)
            .zip(out.logvar.par_chunks_mut(n * o))
            .zip(which.par_iter())
            .for_each(|((m, v), &on)| {
                if !on {
                    m.fill(f32::NAN);
                    v.fill(f32::NAN);
                    return;
                }
                for (row, so) in m.chunks_exact_mut(o).zip(obs.chunks_exact(s)) {
                    row[1..].iter_mut().zip(so).for_each(|(v, x)| *v += x);
                }
            });
        Ok(())
    }

    /// Convenience: [`Ensemble::predict_into`] into fresh buffers.
    pub fn predict(&self, obs: &[f32], act: &[f32], n: usize) -> Result<Prediction> {
        let mut p = Prediction::default();
        self.predict_into(obs, act, n, &mut p)?;
        Ok(p)
    }

    /// Targets-space forward on already standardised inputs `x` `[n, S+A]`: means of
    /// `[r, Δs]` and bounded log-variances, `[K, n, 1+S]` each. The raw network, for tests
    /// and tools.
    pub fn forward_standardised(
        &self,
        x: &[f32],
        n: usize,
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<()> {
        let (d, o, k) = (self.obs_dim + self.act_dim, self.out_dim(), self.members());
        check_len("standardised inputs", x.len(), n * d)?;
        check_len("mean", mean.len(), k * n * o)?;
        check_len("logvar", logvar.len(), k * n * o)?;
        let all = vec![true; self.net.members];
        self.net.infer_normalized_where(x, n, &all, mean, logvar, Some(&self.transposed));
        Ok(())
    }

    /// One member per row: row `r` is predicted by member `members[r]` only. Writes means
    /// `[n, 1 + S]` (`[r, s′]`) and bounded log-variances `[n, 1 + S]`. Rows are grouped by
    /// member and each member runs once on its rows (in parallel across members).
    pub fn predict_per_row(
        &self,
        obs: &[f32],
        act: &[f32],
        members: &[usize],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<()> {
        let n = members.len();
        self.check_inputs(obs, act, n)?;
        let (k, o, s, d) =
            (self.members(), self.out_dim(), self.obs_dim, self.obs_dim + self.act_dim);
        check_len("mean", mean.len(), n * o)?;
        check_len("logvar", logvar.len(), n * o)?;
        if let Some((r, &m)) = members.iter().enumerate().find(|(_, m)| **m >= k) {
            return Err(DynamicsError::Shape {
                what: format!("members[{r}]"),
                expected: format!("a member index < {k}"),
                found: m.to_string(),
            });
        }
        let mut x = Vec::new();
        self.standardise(obs, act, n, &mut x);
        let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); k];
        for (r, &m) in members.iter().enumerate() {
            rows_of[m].push(r);
        }
        let results: Vec<(Vec<f32>, Vec<f32>)> = rows_of
            .par_iter()
            .enumerate()
            .map(|(m, rows)| {
                let mut xm = Vec::with_capacity(rows.len() * d);
                for &r in rows {
                    xm.extend_from_slice(&x[r * d..(r + 1) * d]);
                }
                let mut mu = vec![0.0; rows.len() * o];
                let mut lv = vec![0.0; rows.len() * o];
                self.net.infer_member(m, &xm, rows.len(), &mut mu, &mut lv, Some(&self.transposed));
                (mu, lv)
            })
            .collect();
        for (rows, (mu, lv)) in rows_of.iter().zip(&results) {
            for (i, &r) in rows.iter().enumerate() {
                mean[r * o..(r + 1) * o].copy_from_slice(&mu[i * o..(i + 1) * o]);
                logvar[r * o..(r + 1) * o].copy_from_slice(&lv[i * o..(i + 1) * o]);
                mean[r * o + 1..(r + 1) * o]
                    .iter_mut()
                    .zip(&obs[r * s..(r + 1) * s])
                    .for_each(|(v, x)| *v += x);
            }
        }
        Ok(())
    }

    /// The penalty `U` of every row of `pred` into `out` `[N]` (see [`Penalty`]).
    pub fn penalty(&self, pred: &Prediction, penalty: Penalty, out: &mut [f32]) -> Result<()> {
        let all: Vec<usize>;
        let set = match penalty {
            Penalty::MaxStdNorm { members }
            | Penalty::Disagreement { members }
            | Penalty::EnsembleStd { members } => members,
        };
        let members: &[usize] = match set {
            MemberSet::Elites => &self.elites,
            MemberSet::All => {
                all = (0..pred.members).collect();
                &all
            }
        };
        penalty_of(pred, penalty, members, out)
    }
}

/// [`Ensemble::penalty`] over an explicit member list (exposed for tests and tools).
pub fn penalty_of(
    pred: &Prediction,
    penalty: Penalty,
    members: &[usize],
    out: &mut [f32],
) -> Result<()> {
    let (n, o) = (pred.rows, pred.out_dim);
    check_len("penalty output", out.len(), n)?;
    if members.is_empty() || members.iter().any(|&m| m >= pred.members) {
        return Err(DynamicsError::Shape {
            what: "penalty members".into(),
            expected: format!("a non-empty list of indices < {}", pred.members),
            found: format!("{members:?}"),
        });
    }
    pred.check_computed(members, "penalty member")?;
    let at = |k: usize, r: usize| (k * n + r) * o;
    out.par_iter_mut().enumerate().for_each(|(r, u)| {
        *u = match penalty {
            Penalty::MaxStdNorm { .. } => members
                .iter()
                .map(|&k| {
                    let lv = &pred.logvar[at(k, r)..at(k, r) + o];
                    // ‖σ‖₂ = sqrt(Σ e^{lv}).
                    (lv.iter().map(|&v| (v as f64).exp()).sum::<f64>()).sqrt() as f32
                })
                .fold(f32::NEG_INFINITY, f32::max),
            Penalty::Disagreement { .. } | Penalty::EnsembleStd { .. } => {
                let km = members.len() as f64;
                let mut mean = [0.0f64; 64];
                let mut heap;
                let mbar: &mut [f64] = if o - 1 <= 64 {
                    &mut mean[..o - 1]
                } else {
                    heap = vec![0.0f64; o - 1];
                    &mut heap
                };
                for &k in members {
                    let m = &pred.mean[at(k, r) + 1..at(k, r) + o];
                    mbar.iter_mut().zip(m).for_each(|(a, &b)| *a += b as f64 / km);
                }
                let dev = |k: usize| -> f64 {
                    let m = &pred.mean[at(k, r) + 1..at(k, r) + o];
                    m.iter().zip(mbar.iter()).map(|(&a, &b)| (a as f64 - b).powi(2)).sum()
                };
                if matches!(penalty, Penalty::Disagreement { .. }) {
                    members.iter().map(|&k| dev(k)).fold(0.0f64, f64::max).sqrt() as f32
                } else {
                    // Σ_d var_d = (1/K) Σ_k ‖μ_k − μ̄‖².
                    (members.iter().map(|&k| dev(k)).sum::<f64>() / km).sqrt() as f32
                }
            }
        };
    });
    Ok(())
}

#[cfg(test)]
mod tests;

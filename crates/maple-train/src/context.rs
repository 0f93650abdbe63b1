//! Appendix F.5: what the policy's context `z` knows about the dynamics.
//!
//! * [`model_experiment`] — dataset states rolled out `H` steps inside the ensemble with **each
//!   member fixed** for the whole trajectory (`RolloutStarts::members`), the policy acting as in
//!   training (sampled, from a zero hidden state and a zero previous action, like an episode's
//!   start); per step and member the statistic `y` of the context ([`Statistic`]) and, per step,
//!   how well the members' contexts separate ([`separability`]: between-member over
//!   within-member variance of `z`), so "separable after k steps" is a number
//!   ([`ModelExperiment::separable_after`]).
//! * [`deployment_trace`] — one episode in the real task (nominal or perturbed), the context
//!   and reward per step, optionally with the policy GRU's hidden state replaced at given steps
//!   ([`Disturbance`]) and the steps until `y` is back in its pre-disturbance band
//!   ([`recovery_steps`]).
//!
//! The statistic: the appendix writes `y_i = |z|_i / Dim(Z)` and reports ranges of
//! [6.9, 7.6] (HalfCheetah) and [4.0, 4.2] (Walker2d), which a tanh-bounded 16-d `z` cannot give
//! divided by 16 (at most 1). The default [`Statistic::L1`] is `Σ_i |z_i|` (in `[0, Dim(Z)]`,
//! where such ranges fit); [`Statistic::MeanAbs`] is the literal `Σ_i |z_i| / Dim(Z)` (what the
//! official `vis` code plots). Separability uses the whole vector `z`, not `y`.

use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;
use maple_data::{PoolDims, RolloutStarts, SequenceBatch};
use maple_dynamics::{Ensemble, MemberSet, Penalty};
use maple_env::{EnvError, Task};
use serde::{Deserialize, Serialize};

use crate::env::EvalEnvs;
use crate::rollout::{
    EnsembleModel, RolloutBounds, RolloutConfig, RolloutError, RolloutPolicy, rollout,
};

/// What can go wrong in the context experiments.
#[derive(Debug, thiserror::Error)]
pub enum ContextError {
    /// A setting cannot work.
    #[error("invalid context setting {field} = {value}: {why}")]
    Setting {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: String,
        /// Why not.
        why: &'static str,
    },
    /// The model rollout failed.
    #[error(transparent)]
    Rollout(#[from] RolloutError),
    /// The environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// The scalar read off a context vector `z` per step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Statistic {
    /// `Σ_i |z_i|` (the default; see the module docs for why).
    #[default]
    L1,
    /// `Σ_i |z_i| / Dim(Z)`: the appendix's formula read literally.
    MeanAbs,
}

impl Statistic {
    /// `y` of one context vector.
    pub fn of(self, z: &[f32]) -> f64 {
        let l1: f64 = z.iter().map(|v| f64::from(v.abs())).sum();
        match self {
            Statistic::L1 => l1,
            Statistic::MeanAbs => l1 / z.len().max(1) as f64,
        }
    }

    /// Its name in files and flags.
    pub fn name(self) -> &'static str {
        match self {
            Statistic::L1 => "l1",
            Statistic::MeanAbs => "mean-abs",
        }
    }
}

/// Between-group over within-group variance of row vectors: `groups[g]` holds `[n_g, w]`
/// row-major. `Σ_g n_g ‖μ_g − μ‖² / Σ_g Σ_j ‖x_j − μ_g‖²` (traces of the scatter matrices);
/// 0 when every group has the same mean, large when the groups are tight and apart, `+∞` when
/// the groups are points at different places; NaN with fewer than two non-empty groups.
pub fn separability(groups: &[&[f32]], w: usize) -> f64 {
    let live: Vec<&[f32]> = groups.iter().copied().filter(|g| !g.is_empty()).collect();
    if live.len() < 2 || w == 0 {
        return f64::NAN;
    }
    let mean_of = |g: &[f32]| {
        let n = (g.len() / w) as f64;
        let mut m = vec![0.0f64; w];
        for row in g.chunks_exact(w) {
            m.iter_mut().zip(row).for_each(|(m, &x)| *m += f64::from(x));
        }
        m.iter_mut().for_each(|m| *m /= n);
        m
    };
    let means: Vec<Vec<f64>> = live.iter().map(|g| mean_of(g)).collect();
    let total: usize = live.iter().map(|g| g.len() / w).sum();
    let mut mu = vec![0.0f64; w];
    for (g, m) in live.iter().zip(&means) {
        let n = (g.len() / w) as f64;
        mu.iter_mut().zip(m).for_each(|(u, &v)| *u += n * v / total as f64);
    }
    let (mut between, mut within) = (0.0f64, 0.0f64);
    for (g, m) in live.iter().zip(&means) {
        let n = (g.len() / w) as f64;
        between += n * m.iter().zip(&mu).map(|(a, b)| (a - b) * (a - b)).sum::<f64>();
        for row in g.chunks_exact(w) {
            within += row.iter().zip(m).map(|(&x, &c)| (f64::from(x) - c).powi(2)).sum::<f64>();
        }
    }
    if within == 0.0 {
        return if between == 0.0 { 0.0 } else { f64::INFINITY };
    }
    between / within
}

/// Mean and population std of `v` (NaN, NaN when empty).
fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt())
}

/// The context statistic of one member over the steps of the model experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemberCurve {
    /// The ensemble member the trajectories ran in.
    pub member: usize,
    /// Mean `y` over the live rows, per step.
    pub mean: Vec<f64>,
    /// Its population std, per step.
    pub std: Vec<f64>,
    /// Live (not yet terminated) rows per step.
    pub rows: Vec<usize>,
}

/// The F.5 model experiment's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelExperiment {
    /// The statistic `y`.
    pub statistic: Statistic,
    /// Start states.
    pub states: usize,
    /// Steps per trajectory.
    pub horizon: usize,
    /// One curve per member.
    pub curves: Vec<MemberCurve>,
    /// [`separability`] of the members' contexts `z`, per step: can one context tell its
    /// member (start-state variation counts against it).
    pub separability: Vec<f64>,
    /// Per step, the spread of the members' mean `y` (population std over members) in units of
    /// the standard error of a member's mean (`sqrt(mean_k std_k² / n_k)`): whether the curves
    /// of Fig. 12 differ by more than their sampling noise. Large with many states even where
    /// single contexts overlap.
    pub mean_separation: Vec<f64>,
}

/// The first index from which `v` stays at or above `threshold` to its end (NaN counts as
/// below); `None` if its last entry is below.
fn stays_above_from(v: &[f64], threshold: f64) -> Option<usize> {
    let mut first = None;
    for (i, &s) in v.iter().enumerate() {
        if s >= threshold {
            first.get_or_insert(i);
        } else {
            first = None;
        }
    }
    first
}

impl ModelExperiment {
    /// The first step (0-based) from which the separability stays at or above `threshold` to
    /// the horizon; `None` if the last step is below it.
    pub fn separable_after(&self, threshold: f64) -> Option<usize> {
        stays_above_from(&self.separability, threshold)
    }

    /// The first step from which [`ModelExperiment::mean_separation`] stays at or above
    /// `threshold` standard errors.
    pub fn curves_apart_after(&self, threshold: f64) -> Option<usize> {
        stays_above_from(&self.mean_separation, threshold)
    }
}

/// [`ModelExperiment::mean_separation`] at step `i` of `curves`.
fn mean_separation_at(curves: &[MemberCurve], i: usize) -> f64 {
    let live: Vec<&MemberCurve> =
        curves.iter().filter(|c| c.rows.get(i).is_some_and(|&n| n > 0)).collect();
    if live.len() < 2 {
        return f64::NAN;
    }
    let means: Vec<f64> = live.iter().map(|c| c.mean[i]).collect();
    let (_, spread) = mean_std(&means);
    let se2 =
        live.iter().map(|c| c.std[i].powi(2) / c.rows[i] as f64).sum::<f64>() / live.len() as f64;
    if se2 == 0.0 {
        return if spread == 0.0 { 0.0 } else { f64::INFINITY };
    }
    spread / se2.sqrt()
}

/// A [`RolloutPolicy`] that acts like training rollouts (sampled [`ContextSac::act_into`] on all
/// rows at once) and keeps the context of every live row at every step.
struct Recorder<'a> {
    agent: &'a ContextSac,
    scratch: ContextActScratch,
    /// Per step, the live rows' `z` `[live, E]` in row order.
    steps: Vec<Vec<f32>>,
}

impl RolloutPolicy for Recorder<'_> {
    fn act_batch(
        &mut self,
        obs: &[f32],
        last_action: &[f32],
        hidden: &[f32],
        n: usize,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let sc = &mut self.scratch;
        self.agent.act_into(obs, last_action, hidden, n, false, rng, sc, action, new_hidden);
        let e = self.agent.config().embed_dim;
        self.steps.push(sc.contexts()[..n * e].to_vec());
    }
}

/// Settings of [`model_experiment`].
#[derive(Clone, Debug, PartialEq)]
pub struct ModelExperimentSettings {
    /// Steps per trajectory. Appendix F.5: 10.
    pub horizon: usize,
    /// The members to run (each for every start). Appendix F.5 shows 10 of them.
    pub members: Vec<usize>,
    /// The statistic `y`.
    pub statistic: Statistic,
}

/// Rolls every start of `start_obs` (`[n, S]`) out in each member of `settings.members` (the
/// same starts; each member its own noise stream `rng.fork(member)`, so two members' mean
/// curves differ by independent sampling noise — the standard error
/// [`ModelExperiment::mean_separation`] measures against), from a zero hidden state and a zero
/// previous action, with the task's termination and the data's state bounds (`bounds`) — a
/// training rollout with the member fixed — and reads the context out per step.
pub fn model_experiment(
    agent: &ContextSac,
    ensemble: &Ensemble,
    task: Task,
    start_obs: &[f32],
    bounds: &RolloutBounds,
    settings: &ModelExperimentSettings,
    rng: &Rng,
) -> Result<ModelExperiment, ContextError> {
    let c = agent.config();
    let (s, e) = (c.obs_dim, c.embed_dim);
    let n = start_obs.len() / s.max(1);
    let bad = |field, value: String, why| Err(ContextError::Setting { field, value, why });
    if n == 0 {
        return bad("states", "0".into(), "need at least one start state");
    }
    if settings.members.len() < 2 {
        return bad("members", format!("{:?}", settings.members), "need two or more to compare");
    }
    if let Some(&m) = settings.members.iter().find(|&&m| m >= ensemble.members()) {
        return bad("members", m.to_string(), "past the ensemble's last member");
    }
    let dims = PoolDims { hidden: c.rnn_hidden, ..PoolDims::new(s, c.act_dim, settings.horizon) };
    let cfg = RolloutConfig::new(task, settings.horizon);
    cfg.validate()?;
    // The penalty does not reach the context (the GRU reads states and actions only).
    let mut model = EnsembleModel::new(ensemble, Penalty::MaxStdNorm { members: MemberSet::All });
    let mut per_member: Vec<Vec<Vec<f32>>> = Vec::with_capacity(settings.members.len());
    for &k in &settings.members {
        let mut starts = RolloutStarts::new(dims, n);
        starts.observations.copy_from_slice(&start_obs[..n * s]);
        starts.members = Some(vec![k; n]);
        let mut policy = Recorder { agent, scratch: agent.act_scratch(n), steps: Vec::new() };
        let mut out = SequenceBatch::new(dims, n);
        let mut r = rng.fork(k as u64);
        rollout(&mut policy, &mut model, &starts, &cfg, bounds, &mut r, &mut out)?;
        per_member.push(policy.steps);
    }
    let mut curves = Vec::with_capacity(per_member.len());
    for (&member, steps) in settings.members.iter().zip(&per_member) {
        let mut curve = MemberCurve { member, mean: vec![], std: vec![], rows: vec![] };
        for z in steps {
            let y: Vec<f64> = z.chunks_exact(e).map(|z| settings.statistic.of(z)).collect();
            let (m, sd) = mean_std(&y);
            curve.mean.push(m);
            curve.std.push(sd);
            curve.rows.push(y.len());
        }
        curves.push(curve);
    }
    let steps = per_member.iter().map(Vec::len).max().unwrap_or(0);
    let separability = (0..steps)
        .map(|i| {
            let groups: Vec<&[f32]> =
                per_member.iter().map(|m| m.get(i).map_or(&[][..], |z| &z[..])).collect();
            separability(&groups, e)
        })
        .collect();
    let mean_separation = (0..steps).map(|i| mean_separation_at(&curves, i)).collect();
    Ok(ModelExperiment {
        statistic: settings.statistic,
        states: n,
        horizon: settings.horizon,
        curves,
        separability,
        mean_separation,
    })
}

/// How the policy GRU's hidden state is replaced at a disturbance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbKind {
    /// By zeros (an episode start's state).
    #[default]
    Zeros,
    /// By normal noise with the std of the hidden states seen so far in the episode.
    Random,
}

/// Hidden-state disturbances of a deployment trace.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Steps (0-based) before whose action the state is replaced. Appendix F.5: 200, 400, 600.
    pub at: Vec<usize>,
    /// The replacement.
    pub kind: DisturbKind,
}

/// One deployment episode's context and reward per step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// What the episode ran in (e.g. `nominal`, `gravity×1.5`).
    pub label: String,
    /// `y` per step.
    pub y: Vec<f64>,
    /// Reward per step.
    pub rewards: Vec<f64>,
    /// `z` per step, `[T, E]` row-major.
    pub z: Vec<f32>,
    /// The disturbances applied (steps past the episode's end are dropped).
    pub disturbed_at: Vec<usize>,
    /// Whether the episode ended by termination (else by the step cap).
    pub terminated: bool,
}

/// Runs one deterministic episode of `agent` in `env` (its environment 0, reset from
/// `rng.fork(0)`; noise for [`DisturbKind::Random`] from `rng.fork(1)`), at most `steps` steps,
/// recording the context and reward per step and applying `disturb`.
pub fn deployment_trace(
    agent: &ContextSac,
    env: &mut dyn EvalEnvs,
    steps: usize,
    disturb: &Disturbance,
    statistic: Statistic,
    label: &str,
    rng: &Rng,
) -> Result<Trace, ContextError> {
    let c = agent.config();
    let (s, a, hd, e) = (c.obs_dim, c.act_dim, c.rnn_hidden, c.embed_dim);
    if env.is_empty() || env.dims() != (s, a) {
        return Err(ContextError::Setting {
            field: "env",
            value: env.label(),
            why: "needs at least one environment of the policy's observation and action widths",
        });
    }
    let mut noise = rng.fork(1);
    let mut sc = agent.act_scratch(1);
    let mut obs = env.reset(0, &mut rng.fork(0));
    let (mut last, mut h) = (vec![0.0f32; a], vec![0.0f32; hd]);
    let (mut act, mut h_next) = (vec![0.0f32; a], vec![0.0f32; hd]);
    let (mut sum_h2, mut count_h) = (0.0f64, 0usize);
    let mut trace = Trace {
        label: label.into(),
        y: vec![],
        rewards: vec![],
        z: vec![],
        disturbed_at: vec![],
        terminated: false,
    };
    let mut unused = Rng::new(0); // deterministic acting draws nothing
    for t in 0..steps {
        if disturb.at.contains(&t) {
            match disturb.kind {
                DisturbKind::Zeros => h.fill(0.0),
                DisturbKind::Random => {
                    let sd =
                        if count_h > 0 { (sum_h2 / count_h as f64).sqrt() as f32 } else { 0.0 };
                    noise.fill_normal(&mut h);
                    h.iter_mut().for_each(|v| *v *= sd);
                }
            }
            trace.disturbed_at.push(t);
        }
        agent.act_into(&obs, &last, &h, 1, true, &mut unused, &mut sc, &mut act, &mut h_next);
        let z = &sc.contexts()[..e];
        trace.y.push(statistic.of(z));
        trace.z.extend_from_slice(z);
        let r = env.step_some(&[0], &act)?.remove(0);
        trace.rewards.push(r.reward);
        sum_h2 += h_next.iter().map(|v| f64::from(*v) * f64::from(*v)).sum::<f64>();
        count_h += hd;
        std::mem::swap(&mut h, &mut h_next);
        last.copy_from_slice(&act);
        let done = r.done();
        trace.terminated = r.terminated;
        obs = r.obs;
        if done {
            break;
        }
    }
    Ok(trace)
}

/// Steps after the disturbance at `t` until `y` is back beside the **undisturbed** episode from
/// the same start — within `tol` of `reference[k]` at each step `k` — and stays there for
/// `hold` consecutive steps (the count is to the first of them; 0 = never left). `tol` is 5 %
/// of the range of `reference[t − window .. t]` plus 1 % of its mean `|y|` (the spread of the
/// context just before, with room for float noise where it is flat). Following the reference
/// rather than a fixed band keeps a context that drifts with the episode (as it does when the
/// walker slows down) from counting as never back. `None` when the trace ends, another
/// disturbance comes or the reference ends first, or there is no history before `t`.
pub fn recovery_steps(
    y: &[f64],
    reference: &[f64],
    t: usize,
    window: usize,
    hold: usize,
    next_disturbance: Option<usize>,
) -> Option<usize> {
    if t == 0 || t > y.len() || t > reference.len() {
        return None;
    }
    let before = &reference[t.saturating_sub(window)..t];
    let lo = before.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = before.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mean_abs = before.iter().map(|v| v.abs()).sum::<f64>() / before.len() as f64;
    let tol = 0.05 * (hi - lo) + 0.01 * mean_abs;
    let end = next_disturbance.unwrap_or(y.len()).min(y.len()).min(reference.len());
    let near = |k: usize| (y[k] - reference[k]).abs() <= tol;
    (t..end.saturating_sub(hold) + 1)
        .find(|&k| k + hold <= end && (k..k + hold).all(near))
        .map(|k| k - t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_statistics_of_a_known_vector() {
        let z = [0.5, -0.25, 0.0, 1.0];
        assert_eq!(Statistic::L1.of(&z), 1.75);
        assert_eq!(Statistic::MeanAbs.of(&z), 1.75 / 4.0);
    }

    #[test]
    fn separability_is_zero_for_equal_groups_and_grows_with_their_distance() {
        // Two groups of 2-d points with the same spread: (±1, 0) around their centres.
        let at = |cx: f32| vec![cx - 1.0, 0.0, cx + 1.0, 0.0];
        let (a, b) = (at(0.0), at(0.0));
        assert_eq!(separability(&[&a, &b], 2), 0.0);
        // Centres 0 and 4: between = 2·2·(2)² = 16, within = 4·1 = 4 → 4.
        let b = at(4.0);
        assert!((separability(&[&a, &b], 2) - 4.0).abs() < 1e-12);
        // An empty group is left out; one group alone is not comparable.
        assert!((separability(&[&a, &[], &b], 2) - 4.0).abs() < 1e-12);
        assert!(separability(&[&a], 2).is_nan());
        // Points at different places: infinitely separable.
        assert_eq!(separability(&[&[1.0, 1.0], &[2.0, 2.0]], 2), f64::INFINITY);
    }

    #[test]
    fn separable_after_is_the_start_of_the_last_run_above_the_threshold() {
        let mut m = ModelExperiment {
            statistic: Statistic::L1,
            states: 1,
            horizon: 6,
            curves: vec![],
            separability: vec![0.1, 1.5, 0.5, 1.2, 2.0, 3.0],
            mean_separation: vec![0.0, f64::NAN, 4.0],
        };
        assert_eq!(m.curves_apart_after(3.0), Some(2));
        assert_eq!(m.separable_after(1.0), Some(3));
        m.separability[5] = 0.2;
        assert_eq!(m.separable_after(1.0), None);
    }

    #[test]
    fn mean_separation_is_the_spread_of_the_means_in_standard_errors() {
        let c = |member, mean, std, rows| MemberCurve {
            member,
            mean: vec![mean],
            std: vec![std],
            rows: vec![rows],
        };
        // Means 1 and 3 (spread 1), std 2 over 4 rows each (s.e. 1): 1 standard error.
        assert!(
            (mean_separation_at(&[c(0, 1.0, 2.0, 4), c(1, 3.0, 2.0, 4)], 0) - 1.0).abs() < 1e-12
        );
        // A member without live rows is left out.
        assert!(mean_separation_at(&[c(0, 1.0, 2.0, 4), c(1, 3.0, 2.0, 0)], 0).is_nan());
    }

    #[test]
    fn recovery_counts_steps_back_beside_the_undisturbed_episode() {
        // tol = 0.05·(2 − 1) + 0.01·1.425 before t = 4; the disturbed trace is off at 4 and 5.
        let reference = [1.0, 2.0, 1.5, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7];
        let mut y = reference;
        (y[4], y[5]) = (5.0, 3.0);
        assert_eq!(recovery_steps(&y, &reference, 4, 4, 3, None), Some(2));
        // A hold longer than what is left: never back.
        assert_eq!(recovery_steps(&y, &reference, 4, 4, 4, None), None);
        // The next disturbance comes before the hold completes.
        assert_eq!(recovery_steps(&y, &reference, 4, 4, 3, Some(8)), None);
        // Never left: 0; no history: None; a shorter reference ends the search.
        assert_eq!(recovery_steps(&reference, &reference, 3, 3, 2, None), Some(0));
        assert_eq!(recovery_steps(&reference, &reference, 0, 3, 2, None), None);
        assert_eq!(recovery_steps(&y, &reference[..6], 4, 4, 2, None), None);
        // A drifting context: back beside the reference even though it left the level before.
        let drift: Vec<f64> = (0..12).map(|k| 10.0 - 0.5 * k as f64).collect();
        let mut d = drift.clone();
        d[6] = 0.0;
        assert_eq!(recovery_steps(&d, &drift, 6, 6, 3, None), Some(1));
    }
}

//! The model experiment: each member fixed for a whole rollout, the context per step and member,
//! and how well the members' contexts separate.

use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;
use maple_core::stats::mean_std;
use maple_data::pools::REFRESH_BATCH_TRAJECTORIES;
use maple_data::{
    EnvPool, Extractor, PoolDims, RolloutStarts, SequenceBatch, Trajectories, Transitions,
};
use maple_dynamics::{Ensemble, MemberSet, Penalty};
use maple_env::Task;
use maple_env::termination::Variant;
use serde::{Deserialize, Serialize};

use super::{ContextError, Mode, Statistic};
use crate::rollout::{
    EnsembleModel, ModelSampling, RolloutBounds, RolloutConfig, RolloutModel, RolloutPolicy,
    StepInput, rollout,
};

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
    /// The termination rule of the rollouts.
    pub termination: Variant,
    /// Whether the policy acted deterministically.
    pub deterministic: bool,
    /// A sample of each member or its mean.
    pub sampling: ModelSampling,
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
pub(super) fn mean_separation_at(curves: &[MemberCurve], i: usize) -> f64 {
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

/// A [`RolloutPolicy`] that acts on all rows at once ([`ContextSac::act_into`], sampled as in
/// training or deterministic) and keeps the context of every live row at every step.
struct Recorder<'a> {
    agent: &'a ContextSac,
    deterministic: bool,
    scratch: ContextActScratch,
    /// Per step, the live rows' `z` `[live, E]` in row order.
    steps: Vec<Vec<f32>>,
}

impl RolloutPolicy for Recorder<'_> {
    fn act_batch(
        &mut self,
        x: StepInput<'_>,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let (sc, det, n) = (&mut self.scratch, self.deterministic, x.n);
        let (o, l, lr, h) = (x.obs, x.last_action, x.last_reward, x.hidden);
        self.agent.act_into(o, l, lr, h, n, det, rng, sc, action, new_hidden);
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
    /// The termination rule: the run's own (`model.termination`, what its training rollouts
    /// used).
    pub termination: Variant,
    /// Act `tanh(μ)` instead of sampling ([`Mode::deterministic`]).
    pub deterministic: bool,
    /// A sample of each member or its mean ([`Mode::sampling`]).
    pub sampling: ModelSampling,
}

impl ModelExperimentSettings {
    /// `mode`'s settings with the run's `termination` rule.
    pub fn new(
        mode: Mode,
        horizon: usize,
        members: Vec<usize>,
        statistic: Statistic,
        termination: Variant,
    ) -> Self {
        ModelExperimentSettings {
            horizon,
            members,
            statistic,
            termination,
            deterministic: mode.deterministic(),
            sampling: mode.sampling(),
        }
    }
}

/// The pool dims of `agent`'s rollouts of `horizon` steps.
pub(super) fn agent_dims(agent: &ContextSac, horizon: usize) -> PoolDims {
    let c = agent.config();
    PoolDims { hidden: c.rnn_hidden, ..PoolDims::new(c.obs_dim, c.act_dim, horizon) }
}

/// An error unless every step of `steps` is one of the `m` dataset steps.
fn check_steps(steps: &[usize], m: usize) -> Result<(), ContextError> {
    match steps.iter().find(|&&i| i >= m) {
        None => Ok(()),
        Some(&i) => Err(ContextError::Setting {
            field: "steps",
            value: i.to_string(),
            why: "past the dataset's last transition",
        }),
    }
}

/// Rollout starts at the dataset steps `steps` of `t` from an episode start's context: `s_t`
/// with a zero hidden state and a zero previous action ([`Mode::Fresh`]).
pub fn fresh_starts(
    agent: &ContextSac,
    t: &Transitions,
    steps: &[usize],
) -> Result<RolloutStarts, ContextError> {
    check_steps(steps, t.len())?;
    let s = agent.config().obs_dim;
    let mut out = RolloutStarts::new(agent_dims(agent, 1), steps.len());
    for (r, &i) in steps.iter().enumerate() {
        out.observations[r * s..(r + 1) * s].copy_from_slice(t.observation(i));
        out.steps[r] = i;
    }
    Ok(out)
}

/// Rollout starts at the dataset steps `steps` of `traj` with the real history's context
/// ([`Mode::Reference`]): `s_t`, `a_{t−1}` (zero at a trajectory start) and the policy GRU's
/// state before step `t` — run from zeros along the trajectory on the data's
/// `(s_k, a_{k−1})`, which is what training stores in its env pool and starts its rollouts
/// from: built here by the same code ([`EnvPool::refresh_hidden`] with the policy
/// extractor's [`ContextSac::encoder`]).
pub fn dataset_starts(
    agent: &ContextSac,
    traj: &Trajectories,
    steps: &[usize],
) -> Result<RolloutStarts, ContextError> {
    check_steps(steps, traj.transitions.len())?;
    let dims = agent_dims(agent, agent.config().horizon.max(1));
    let mut pool = EnvPool::new(traj, dims)?;
    let mut encoder = agent.encoder(Extractor::Policy);
    pool.refresh_hidden(Extractor::Policy, REFRESH_BATCH_TRAJECTORIES, &mut encoder)?;
    let (s, a, d) = (dims.obs_dim, dims.act_dim, dims.hidden);
    let mut out = RolloutStarts::new(dims, steps.len());
    for (r, &i) in steps.iter().enumerate() {
        out.observations[r * s..(r + 1) * s].copy_from_slice(traj.transitions.observation(i));
        out.last_actions[r * a..(r + 1) * a]
            .copy_from_slice(&traj.last_actions[i * a..(i + 1) * a]);
        out.last_rewards[r] = traj.last_rewards[i];
        out.policy_hidden[r * d..(r + 1) * d].copy_from_slice(pool.hidden(Extractor::Policy, i));
        out.steps[r] = i;
    }
    Ok(out)
}

/// Rolls every start of `starts` out in each member of `settings.members` (the same starts;
/// each member its own noise stream `rng.fork(member)`, so two members' mean curves differ by
/// independent sampling noise — the standard error [`ModelExperiment::mean_separation`]
/// measures against — or by nothing but their dynamics when acting is deterministic and the
/// model gives its mean: then no draw is made), with the starts' hidden states and previous
/// actions ([`fresh_starts`], [`dataset_starts`]), the termination rule
/// `settings.termination` and the data's state bounds (`bounds`) — a training rollout with
/// the member fixed — and reads the context out per step.
pub fn model_experiment(
    agent: &ContextSac,
    ensemble: &Ensemble,
    task: Task,
    starts: &RolloutStarts,
    bounds: &RolloutBounds,
    settings: &ModelExperimentSettings,
    rng: &Rng,
) -> Result<ModelExperiment, ContextError> {
    if let Some(&m) = settings.members.iter().find(|&&m| m >= ensemble.members()) {
        return Err(ContextError::Setting {
            field: "members",
            value: m.to_string(),
            why: "past the ensemble's last member",
        });
    }
    // The penalty does not reach the context (the GRU reads states and actions only).
    let penalty = Penalty::MaxStdNorm { members: MemberSet::All };
    let mut model = EnsembleModel::new(ensemble, penalty).with_sampling(settings.sampling);
    experiment_in(agent, &mut model, task, starts, bounds, settings, rng)
}

/// [`model_experiment`] in any model (`settings.sampling` is the model's business).
pub(super) fn experiment_in(
    agent: &ContextSac,
    model: &mut impl RolloutModel,
    task: Task,
    starts: &RolloutStarts,
    bounds: &RolloutBounds,
    settings: &ModelExperimentSettings,
    rng: &Rng,
) -> Result<ModelExperiment, ContextError> {
    let bad = |field, value: String, why| Err(ContextError::Setting { field, value, why });
    if starts.n == 0 {
        return bad("states", "0".into(), "need at least one start state");
    }
    if settings.members.len() < 2 {
        return bad("members", format!("{:?}", settings.members), "need two or more to compare");
    }
    let per_member = member_contexts(agent, model, task, starts, bounds, settings, rng)?;
    Ok(summarise(settings, starts.n, agent.config().embed_dim, &per_member))
}

/// Per member of `settings.members`, per step, the live rows' contexts `[live, E]`.
fn member_contexts(
    agent: &ContextSac,
    model: &mut impl RolloutModel,
    task: Task,
    starts: &RolloutStarts,
    bounds: &RolloutBounds,
    settings: &ModelExperimentSettings,
    rng: &Rng,
) -> Result<Vec<Vec<Vec<f32>>>, ContextError> {
    let n = starts.n;
    let dims = agent_dims(agent, settings.horizon);
    let cfg = RolloutConfig {
        termination: settings.termination,
        ..RolloutConfig::new(task, settings.horizon)
    };
    cfg.validate()?;
    let mut per_member = Vec::with_capacity(settings.members.len());
    for &k in &settings.members {
        let starts = RolloutStarts { members: Some(vec![k; n]), ..starts.clone() };
        let mut policy = Recorder {
            agent,
            deterministic: settings.deterministic,
            scratch: agent.act_scratch(n),
            steps: Vec::new(),
        };
        let mut out = SequenceBatch::new(dims, n);
        let mut r = rng.fork(k as u64);
        rollout(&mut policy, model, &starts, &cfg, bounds, &mut r, &mut out)?;
        per_member.push(policy.steps);
    }
    Ok(per_member)
}

/// The curves, separability and mean separation of the members' contexts.
fn summarise(
    settings: &ModelExperimentSettings,
    n: usize,
    e: usize,
    per_member: &[Vec<Vec<f32>>],
) -> ModelExperiment {
    let mut curves = Vec::with_capacity(per_member.len());
    for (&member, steps) in settings.members.iter().zip(per_member) {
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
    ModelExperiment {
        statistic: settings.statistic,
        states: n,
        horizon: settings.horizon,
        termination: settings.termination,
        deterministic: settings.deterministic,
        sampling: settings.sampling,
        curves,
        separability,
        mean_separation,
    }
}

//! Appendix F.5: what the policy's context `z` knows about the dynamics.
//!
//! * [`model_experiment`] — dataset states rolled out `H` steps inside the ensemble with **each
//!   member fixed** for the whole trajectory (`RolloutStarts::members`), under the run's own
//!   termination rule ([`ModelExperimentSettings::termination`]); per step and member the
//!   statistic `y` of the context ([`Statistic`]) and, per step, how well the members' contexts
//!   separate ([`separability`]: between-member over within-member variance of `z`), so
//!   "separable after k steps" is a number ([`ModelExperiment::separable_after`]).
//! * [`deployment_trace`] — one episode in the real task (nominal or perturbed), the context
//!   and reward per step, optionally with the policy GRU's hidden state replaced at given steps
//!   ([`Disturbance`]) and the steps until `y` is back in its pre-disturbance band
//!   ([`recovery_steps`]); [`deployment_episodes`] and [`mean_trace`]: several episodes and
//!   their per-step mean.
//!
//! Two readings ([`Mode`]), because the appendix leaves the conditions open:
//!
//! | | [`Mode::Fresh`] (default) | [`Mode::Reference`] (the official code's `vis`) |
//! |---|---|---|
//! | rollout start context | zero hidden state and previous action ([`fresh_starts`]) | the dataset step's stored hidden state and previous action ([`dataset_starts`]) |
//! | acting in the models | sampled | deterministic `tanh(μ)` |
//! | model step | a Gaussian sample of the member | the member's mean ([`ModelSampling::Mean`]) |
//! | episodes per deployment curve | 1 | 20, averaged per step over the live ones |
//! | disturbance | zeros, before the action of steps 200, 400, 600 | every unit −4 and the previous action 0, after the action of steps 200, 400, 600 (before 201, 401, 601) |
//!
//! Both run the model rollouts under the termination rule they are given (`maple context`: the
//! run's own) and clip states to the data's bounds. [`Mode::Fresh`] stays the default: from a zero state any difference between the
//! members' contexts is gathered inside the rollout, under the noise of training's acting and
//! model sampling, which is the appendix's claim ("different dynamics models are
//! distinguished by z"); and the shipped `vis` cannot have made the appendix's numbers as it
//! stands — it plots mean |z| of a tanh context (at most 1, where the appendix reports ranges
//! of 4.0–7.6), feeds back `predict(…)[…, :-1]` (the reward and the first S − 1 state deltas,
//! not `s + Δs`) and never terminates (a row beyond ±50 in some dimension is replaced by the
//! data's state). [`Mode::Reference`] takes its settings where they are meaningful;
//! docs/ALGORITHM.md lists each with its source.
//!
//! The statistic: the appendix writes `y_i = |z|_i / Dim(Z)` and reports ranges of
//! [6.9, 7.6] (HalfCheetah) and [4.0, 4.2] (Walker2d), which a tanh-bounded 16-d `z` cannot give
//! divided by 16 (at most 1). The default [`Statistic::L1`] is `Σ_i |z_i|` (in `[0, Dim(Z)]`,
//! where such ranges fit); [`Statistic::MeanAbs`] is the literal `Σ_i |z_i| / Dim(Z)` (what the
//! official `vis` code plots). Separability uses the whole vector `z`, not `y`.

use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;
use maple_core::stats::mean_std;
use maple_data::pools::REFRESH_BATCH_TRAJECTORIES;
use maple_data::{
    EnvPool, Extractor, PoolDims, PoolError, RolloutStarts, SequenceBatch, Trajectories,
    Transitions,
};
use maple_dynamics::{Ensemble, MemberSet, Penalty};
use maple_env::termination::Variant;
use maple_env::{EnvError, Task};
use serde::{Deserialize, Serialize};

use crate::env::EvalEnvs;
use crate::rollout::{
    EnsembleModel, ModelSampling, RolloutBounds, RolloutConfig, RolloutError, RolloutModel,
    RolloutPolicy, StepInput, rollout,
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
    /// The dataset's env pool could not be built.
    #[error(transparent)]
    Pool(#[from] PoolError),
}

/// Episodes per deployment curve in [`Mode::Reference`] (the official `vis` loop).
pub const REFERENCE_EPISODES: usize = 20;
/// The value [`Mode::Reference`] sets every hidden unit to at a disturbance (official `vis`:
/// a zero state minus 4).
pub const REFERENCE_DISTURB_VALUE: f32 = -4.0;
/// Appendix F.5's disturbance steps.
pub const DISTURB_STEPS: [usize; 3] = [200, 400, 600];

/// Which reading of Appendix F.5 (see the module docs for each setting and why
/// [`Mode::Fresh`] is the default).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Rollouts from a zero context, acting and the model sampled; one episode per curve;
    /// disturbances zero the state.
    #[default]
    Fresh,
    /// The official code's `vis`: rollouts from the stored context, deterministic acting, each
    /// member's mean; 20 episodes per curve; disturbances set the state to −4.
    Reference,
}

impl Mode {
    /// Its name in files.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Fresh => "fresh",
            Mode::Reference => "reference",
        }
    }

    /// Whether the policy acts deterministically in the model experiment.
    pub fn deterministic(self) -> bool {
        self == Mode::Reference
    }

    /// What the model experiment reads off each member.
    pub fn sampling(self) -> ModelSampling {
        match self {
            Mode::Fresh => ModelSampling::Sample,
            Mode::Reference => ModelSampling::Mean,
        }
    }

    /// Deployment episodes per curve.
    pub fn episodes(self) -> usize {
        match self {
            Mode::Fresh => 1,
            Mode::Reference => REFERENCE_EPISODES,
        }
    }

    /// The disturbances: [`DISTURB_STEPS`] before their action (fresh), or after it — before
    /// the next one, with the previous action zeroed too — as the official loop replaces
    /// the state once step `t`'s action is taken.
    pub fn disturbance(self) -> Disturbance {
        match self {
            Mode::Fresh => Disturbance { at: DISTURB_STEPS.to_vec(), ..Disturbance::default() },
            Mode::Reference => Disturbance {
                at: DISTURB_STEPS.iter().map(|t| t + 1).collect(),
                kind: DisturbKind::Constant(REFERENCE_DISTURB_VALUE),
                zero_last_action: true,
            },
        }
    }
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
fn agent_dims(agent: &ContextSac, horizon: usize) -> PoolDims {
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
fn experiment_in(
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

/// How the policy GRU's hidden state is replaced at a disturbance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbKind {
    /// By zeros (an episode start's state).
    #[default]
    Zeros,
    /// By normal noise with the std of the hidden states seen so far in the episode.
    Random,
    /// Every unit set to this value (official `vis`: −4, [`REFERENCE_DISTURB_VALUE`]).
    Constant(f32),
}

/// Hidden-state disturbances of a deployment trace.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Steps (0-based) before whose action the state is replaced. Appendix F.5: 200, 400, 600.
    pub at: Vec<usize>,
    /// The replacement.
    pub kind: DisturbKind,
    /// Also zero the previous action the GRU reads next (official `vis` resets both with
    /// `make_init_hidden`).
    #[serde(default)]
    pub zero_last_action: bool,
}

/// The running RMS of an episode's hidden states, the scale of [`DisturbKind::Random`].
#[derive(Default)]
struct HiddenScale {
    sum_sq: f64,
    count: usize,
}

impl HiddenScale {
    fn add(&mut self, h: &[f32]) {
        self.sum_sq += h.iter().map(|v| f64::from(*v) * f64::from(*v)).sum::<f64>();
        self.count += h.len();
    }

    fn rms(&self) -> f32 {
        if self.count > 0 { (self.sum_sq / self.count as f64).sqrt() as f32 } else { 0.0 }
    }
}

/// Replaces the hidden state `h` per `kind` (noise from `noise`, scaled by `scale`).
fn replace_hidden(kind: DisturbKind, h: &mut [f32], scale: &HiddenScale, noise: &mut Rng) {
    match kind {
        DisturbKind::Zeros => h.fill(0.0),
        DisturbKind::Random => {
            let sd = scale.rms();
            noise.fill_normal(h);
            h.iter_mut().for_each(|v| *v *= sd);
        }
        DisturbKind::Constant(c) => h.fill(c),
    }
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
    let mut last_r = [0.0f32];
    let (mut act, mut h_next) = (vec![0.0f32; a], vec![0.0f32; hd]);
    let mut scale = HiddenScale::default();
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
            replace_hidden(disturb.kind, &mut h, &scale, &mut noise);
            if disturb.zero_last_action {
                last.fill(0.0);
                last_r[0] = 0.0;
            }
            trace.disturbed_at.push(t);
        }
        let lr = &last_r;
        agent.act_into(&obs, &last, lr, &h, 1, true, &mut unused, &mut sc, &mut act, &mut h_next);
        let z = &sc.contexts()[..e];
        trace.y.push(statistic.of(z));
        trace.z.extend_from_slice(z);
        let r = env.step_some(&[0], &act)?.remove(0);
        trace.rewards.push(r.reward);
        scale.add(&h_next);
        std::mem::swap(&mut h, &mut h_next);
        last.copy_from_slice(&act);
        last_r[0] = r.reward as f32;
        let done = r.done();
        trace.terminated = r.terminated;
        obs = r.obs;
        if done {
            break;
        }
    }
    Ok(trace)
}

/// `episodes` runs of [`deployment_trace`] with the same settings: episode 0 from `rng` itself
/// (so one episode is exactly [`deployment_trace`]), episode `e ≥ 1` from `rng.fork(e + 1)`
/// (streams the episodes' own `fork(0)`, `fork(1)` do not meet). Episode `e` of two calls
/// with the same `rng` starts from the same state, disturbed or not.
#[allow(clippy::too_many_arguments)]
pub fn deployment_episodes(
    agent: &ContextSac,
    env: &mut dyn EvalEnvs,
    steps: usize,
    disturb: &Disturbance,
    statistic: Statistic,
    label: &str,
    episodes: usize,
    rng: &Rng,
) -> Result<Vec<Trace>, ContextError> {
    if episodes == 0 {
        return Err(ContextError::Setting {
            field: "episodes",
            value: "0".into(),
            why: "need at least one episode",
        });
    }
    (0..episodes)
        .map(|ep| {
            let r = if ep == 0 { rng.clone() } else { rng.fork(ep as u64 + 1) };
            deployment_trace(agent, env, steps, disturb, statistic, label, &r)
        })
        .collect()
}

/// Deployment episodes averaged per step (official `vis`: the mean of 20 episodes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanTrace {
    /// What the episodes ran in.
    pub label: String,
    /// Episodes averaged.
    pub episodes: usize,
    /// Per step, the mean `y` over the episodes still running at that step.
    pub y: Vec<f64>,
    /// Per step, the mean reward over the same episodes.
    pub rewards: Vec<f64>,
    /// Per step, the mean `z` over the same episodes, `[T, E]` row-major.
    pub z: Vec<f32>,
    /// Per step, how many episodes are still running (the count behind each mean).
    pub live: Vec<usize>,
    /// Each episode's return.
    pub returns: Vec<f64>,
    /// Each episode's length.
    pub lengths: Vec<usize>,
    /// Episodes that ended by termination (the others by the step cap).
    pub terminated: usize,
    /// The disturbance steps applied in at least one episode, ascending.
    pub disturbed_at: Vec<usize>,
}

/// The per-step mean of `traces` over the episodes still running at each step (a single trace
/// is its own mean). `label` names it.
pub fn mean_trace(traces: &[Trace], label: &str) -> MeanTrace {
    let len = traces.iter().map(|t| t.y.len()).max().unwrap_or(0);
    let e = traces.iter().find(|t| !t.y.is_empty()).map_or(0, |t| t.z.len() / t.y.len());
    let mut m = MeanTrace {
        label: label.into(),
        episodes: traces.len(),
        y: vec![0.0; len],
        rewards: vec![0.0; len],
        z: vec![0.0; len * e],
        live: vec![0; len],
        returns: traces.iter().map(|t| t.rewards.iter().sum()).collect(),
        lengths: traces.iter().map(|t| t.y.len()).collect(),
        terminated: traces.iter().filter(|t| t.terminated).count(),
        disturbed_at: vec![],
    };
    let mut z_sum = vec![0.0f64; len * e];
    for t in traces {
        for k in 0..t.y.len() {
            m.y[k] += t.y[k];
            m.rewards[k] += t.rewards[k];
            m.live[k] += 1;
        }
        z_sum.iter_mut().zip(&t.z).for_each(|(s, &v)| *s += f64::from(v));
        m.disturbed_at.extend(&t.disturbed_at);
    }
    for k in 0..len {
        let n = m.live[k] as f64;
        m.y[k] /= n;
        m.rewards[k] /= n;
        for j in 0..e {
            m.z[k * e + j] = (z_sum[k * e + j] / n) as f32;
        }
    }
    m.disturbed_at.sort_unstable();
    m.disturbed_at.dedup();
    m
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
mod tests;

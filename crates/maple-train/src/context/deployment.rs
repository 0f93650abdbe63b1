//! Deployment traces: episodes in the real task, the context and reward per step, hidden-state
//! disturbances and the steps to recover from them.

use maple_agents::context_sac::ContextSac;
use maple_core::Rng;
use serde::{Deserialize, Serialize};

use super::{ContextError, Statistic};
use crate::env::EvalEnvs;

/// How the policy GRU's hidden state is replaced at a disturbance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DisturbKind {
    /// By zeros (an episode start's state).
    #[default]
    Zeros,
    /// By normal noise with the std of the hidden states seen so far in the episode.
    Random,
    /// Every unit set to this value (official `vis`: −4, [`REFERENCE_DISTURB_VALUE`](super::REFERENCE_DISTURB_VALUE)).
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
pub(super) struct HiddenScale {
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
pub(super) fn replace_hidden(
    kind: DisturbKind,
    h: &mut [f32],
    scale: &HiddenScale,
    noise: &mut Rng,
) {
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

/// What a deployment trace runs and records.
#[derive(Clone, Copy, Debug)]
pub struct TraceSettings<'a> {
    /// Steps at most.
    pub steps: usize,
    /// The hidden-state disturbances.
    pub disturb: &'a Disturbance,
    /// The statistic `y` of the context per step.
    pub statistic: Statistic,
    /// What the episode runs in ([`Trace::label`]).
    pub label: &'a str,
}

/// Runs one deterministic episode of `agent` in `env` (its environment 0, reset from
/// `rng.fork(0)`; noise for [`DisturbKind::Random`] from `rng.fork(1)`), at most
/// `settings.steps` steps, recording the context and reward per step and applying the
/// disturbances.
pub fn deployment_trace(
    agent: &ContextSac,
    env: &mut dyn EvalEnvs,
    settings: &TraceSettings,
    rng: &Rng,
) -> Result<Trace, ContextError> {
    let TraceSettings { steps, disturb, statistic, label } = *settings;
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
            disturb_at(disturb, (&mut h, &mut last, &mut last_r), &scale, &mut noise);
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

/// A disturbance: the hidden state replaced, and the previous action and reward zeroed when
/// `disturb` says so.
fn disturb_at(
    disturb: &Disturbance,
    (h, last, last_r): (&mut [f32], &mut [f32], &mut [f32]),
    scale: &HiddenScale,
    noise: &mut Rng,
) {
    replace_hidden(disturb.kind, h, scale, noise);
    if disturb.zero_last_action {
        last.fill(0.0);
        last_r[0] = 0.0;
    }
}

/// `episodes` runs of [`deployment_trace`] with the same settings: episode 0 from `rng` itself
/// (so one episode is exactly [`deployment_trace`]), episode `e ≥ 1` from `rng.fork(e + 1)`
/// (streams the episodes' own `fork(0)`, `fork(1)` do not meet). Episode `e` of two calls
/// with the same `rng` starts from the same state, disturbed or not.
pub fn deployment_episodes(
    agent: &ContextSac,
    env: &mut dyn EvalEnvs,
    settings: &TraceSettings,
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
            deployment_trace(agent, env, settings, &r)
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

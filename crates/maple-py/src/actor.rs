//! The acting state of a loaded agent over `n` environments, exactly as
//! `maple_train::eval::evaluate` acts: for MAPLE's recurrent policy, a GRU state `h` and the
//! previous action `a_{t−1}` per environment (and the previous reward `r_{t−1}`, given by the
//! caller, for extractors that read it: `varibad`), all zero at an episode start and carried
//! from step to step ([`ContextSac::act_into`]); for the memoryless policies (SAC, CQL, COMBO,
//! MOBILE, TD3+BC, IQL), nothing ([`MemorylessPolicy::act`]). The raw observations go in (a
//! policy that normalises them, TD3+BC, does so itself). Sampled actions draw their normal
//! noise from one [`Rng`], seeded explicitly.

use maple_agents::MemorylessPolicy;
use maple_agents::context_sac::{ContextActScratch, ContextSac};
use maple_core::Rng;
use maple_train::eval::{Agent, Policy};

/// A request the acting state cannot serve.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ActError {
    /// No environments.
    #[error("the number of environments must be positive, got 0")]
    NoEnvs,
    /// The observation rows differ from the environments the recurrent state is kept for.
    #[error(
        "obs has {got} rows but the policy keeps the recurrent state of {want} environments; \
         call reset({got}) first"
    )]
    Rows {
        /// Rows given.
        got: usize,
        /// Environments.
        want: usize,
    },
    /// A reward-reading policy stepped on without the rewards of its previous actions.
    #[error(
        "this policy's context extractors read the previous reward (it was trained as \
         varibad): pass reward=[the reward each environment's last step returned], one per \
         environment (not needed right after reset)"
    )]
    NeedsReward,
    /// Rewards of another count than the environments.
    #[error("reward has {got} values but the policy keeps {want} environments")]
    Rewards {
        /// Values given.
        got: usize,
        /// Environments.
        want: usize,
    },
    /// An environment index out of range.
    #[error("environment index {index} is out of range for {n} environments")]
    Index {
        /// The index.
        index: usize,
        /// Environments.
        n: usize,
    },
}

/// The recurrent part: MAPLE's per-environment state and its acting buffers.
struct Recurrent {
    /// `[n, rnn_hidden]`: the GRU state `h_{t−1}` the next step starts from.
    hidden: Vec<f32>,
    /// `[n, A]`: the previous action.
    last: Vec<f32>,
    /// `[n]`: the previous reward (read only by a reward-reading extractor).
    last_reward: Vec<f32>,
    /// `[n]`: whether the environment has stepped since its reset (then a reward-reading
    /// policy needs its reward).
    stepped: Vec<bool>,
    /// `[n, embed_dim]`: the context `z` the last step acted on.
    context: Vec<f32>,
    scratch: Box<ContextActScratch>,
}

/// The agent and, for MAPLE, its per-environment state.
enum Kind {
    Context(Box<ContextSac>, Recurrent),
    Plain(Box<dyn MemorylessPolicy>),
}

/// A loaded agent acting in `n` environments.
pub struct Actor {
    kind: Kind,
    n: usize,
    rng: Rng,
}

impl Actor {
    /// `agent` acting in `n` fresh environments, sampling from `Rng::new(seed)`.
    pub fn new(agent: Agent, n: usize, seed: u64) -> Result<Self, ActError> {
        if n == 0 {
            return Err(ActError::NoEnvs);
        }
        let kind = match agent {
            Agent::Context(p) => {
                let st = fresh(&p, n);
                Kind::Context(p, st)
            }
            Agent::Plain(p) => Kind::Plain(p),
        };
        Ok(Actor { kind, n, rng: Rng::new(seed) })
    }

    /// The agent as the evaluation's [`Policy`].
    pub fn policy(&self) -> Policy<'_> {
        match &self.kind {
            Kind::Context(p, _) => Policy::Context(p),
            Kind::Plain(p) => Policy::Plain(p.as_ref()),
        }
    }

    /// `(S, A)`.
    pub fn dims(&self) -> (usize, usize) {
        self.policy().dims()
    }

    /// Width of the recurrent state (0 for plain SAC).
    pub fn hidden_dim(&self) -> usize {
        self.policy().hidden_dim()
    }

    /// Width of the context `z` (0 for plain SAC).
    pub fn context_dim(&self) -> usize {
        match &self.kind {
            Kind::Context(p, _) => p.config().embed_dim,
            Kind::Plain(_) => 0,
        }
    }

    /// Agent updates the checkpoint was trained for.
    pub fn updates(&self) -> u64 {
        match &self.kind {
            Kind::Context(p, _) => p.updates(),
            Kind::Plain(p) => p.updates(),
        }
    }

    /// Environments.
    pub fn envs(&self) -> usize {
        self.n
    }

    /// `n` fresh environments (zero state, zero previous action); with `seed`, the sampling
    /// stream restarts from `Rng::new(seed)`, else it goes on.
    pub fn reset(&mut self, n: usize, seed: Option<u64>) -> Result<(), ActError> {
        if n == 0 {
            return Err(ActError::NoEnvs);
        }
        if let Some(s) = seed {
            self.rng = Rng::new(s);
        }
        self.n = n;
        if let Kind::Context(p, st) = &mut self.kind {
            *st = fresh(p, n);
        }
        Ok(())
    }

    /// Fresh state for environments `indices` only; the others keep theirs.
    pub fn reset_at(&mut self, indices: &[usize]) -> Result<(), ActError> {
        if let Some(&index) = indices.iter().find(|&&i| i >= self.n) {
            return Err(ActError::Index { index, n: self.n });
        }
        if let Kind::Context(p, st) = &mut self.kind {
            let c = p.config();
            let (h, a, e) = (c.rnn_hidden, c.act_dim, c.embed_dim);
            for &i in indices {
                st.hidden[i * h..(i + 1) * h].fill(0.0);
                st.last[i * a..(i + 1) * a].fill(0.0);
                st.last_reward[i] = 0.0;
                st.stepped[i] = false;
                st.context[i * e..(i + 1) * e].fill(0.0);
            }
        }
        Ok(())
    }

    /// Restarts the sampling stream from `Rng::new(seed)`.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = Rng::new(seed);
    }

    /// Actions `[rows, A]` for `obs[rows, S]` (checked by the caller to be `rows · S` values):
    /// `tanh(μ)` when `deterministic`, else a sample. MAPLE advances every environment's
    /// state, so `rows` must be the environment count; plain SAC takes any number of rows
    /// (and then counts them as its environments).
    /// `reward[rows]`, when given, is what each environment's previous step returned: a
    /// policy whose extractors read it needs it after an environment's first step (at the
    /// first step it reads 0 whatever is given); the others ignore it.
    pub fn act(
        &mut self,
        obs: &[f32],
        rows: usize,
        deterministic: bool,
        reward: Option<&[f32]>,
    ) -> Result<Vec<f32>, ActError> {
        if rows == 0 {
            return Err(ActError::NoEnvs);
        }
        match &mut self.kind {
            Kind::Context(p, st) => {
                if rows != self.n {
                    return Err(ActError::Rows { got: rows, want: self.n });
                }
                match reward {
                    Some(r) if r.len() != rows => {
                        return Err(ActError::Rewards { got: r.len(), want: rows });
                    }
                    // An environment at its episode's first step reads no previous reward,
                    // whatever the caller passes for it (the last step of the episode before).
                    Some(r) => {
                        for ((last, &x), &stepped) in
                            st.last_reward.iter_mut().zip(r).zip(&st.stepped)
                        {
                            *last = if stepped { x } else { 0.0 };
                        }
                    }
                    None if p.config().reward_input && st.stepped.iter().any(|&s| s) => {
                        return Err(ActError::NeedsReward);
                    }
                    None => {}
                }
                Ok(context_step(p, st, obs, rows, deterministic, &mut self.rng))
            }
            Kind::Plain(p) => {
                self.n = rows;
                Ok(p.act(obs, rows, deterministic, &mut self.rng))
            }
        }
    }

    /// The recurrent state, when there is one.
    fn recurrent(&self) -> Option<&Recurrent> {
        match &self.kind {
            Kind::Context(_, st) => Some(st),
            Kind::Plain(_) => None,
        }
    }

    /// `[n, rnn_hidden]`: the recurrent state the next step starts from (empty for plain SAC).
    pub fn hidden(&self) -> &[f32] {
        self.recurrent().map_or(&[], |s| &s.hidden)
    }

    /// `[n, embed_dim]`: the contexts the last step acted on (empty for plain SAC).
    pub fn context(&self) -> &[f32] {
        self.recurrent().map_or(&[], |s| &s.context)
    }

    /// `[n, A]`: the previous actions the next step reads (empty for plain SAC).
    pub fn last_action(&self) -> &[f32] {
        self.recurrent().map_or(&[], |s| &s.last)
    }

    /// Whether the policy's extractors read the previous reward (`act` then needs `reward`).
    pub fn reads_reward(&self) -> bool {
        match &self.kind {
            Kind::Context(p, _) => p.config().reward_input,
            Kind::Plain(_) => false,
        }
    }
}

/// Zero state for `n` environments of `p`.
fn fresh(p: &ContextSac, n: usize) -> Recurrent {
    let c = p.config();
    Recurrent {
        hidden: p.initial_hidden(n),
        last: vec![0.0; n * c.act_dim],
        last_reward: vec![0.0; n],
        stepped: vec![false; n],
        context: vec![0.0; n * c.embed_dim],
        scratch: Box::new(p.act_scratch(n)),
    }
}

/// One step of MAPLE's policy for all `n` environments (as the evaluation's step).
fn context_step(
    p: &ContextSac,
    st: &mut Recurrent,
    obs: &[f32],
    n: usize,
    deterministic: bool,
    rng: &mut Rng,
) -> Vec<f32> {
    let c = p.config();
    let mut action = vec![0.0f32; n * c.act_dim];
    let mut new_hidden = vec![0.0f32; n * c.rnn_hidden];
    p.act_into(
        obs,
        &st.last,
        &st.last_reward,
        &st.hidden,
        n,
        deterministic,
        rng,
        &mut st.scratch,
        &mut action,
        &mut new_hidden,
    );
    st.hidden = new_hidden;
    st.last.copy_from_slice(&action);
    st.stepped.fill(true);
    st.context.copy_from_slice(&st.scratch.contexts()[..n * c.embed_dim]);
    action
}

//! [`ActorCritic`]: a categorical actor and a scalar critic over one parameter arena, as plain
//! MLPs or with GRU context extractors.
//!
//! With [`Arch::Gru`] the actor and the critic each have **their own** GRU (as MAPLE's policy
//! and value context extractors do): the actor's MLP reads `[obs_t, h^π_t]` and the critic's
//! reads `[obs_t, h^V_t]`, where `h_t = GRU(obs_t, h_{t−1})`, `h_{−1} = 0`. Separate extractors
//! keep the value loss from shaping the policy's context and vice versa; the cost (a second
//! tiny GRU) is negligible here. With [`Arch::Mlp`] both read `obs_t` alone.

use crate::AgentError;
use maple_core::Rng;
use maple_nn::rows::concat_rows;
use maple_nn::{Activation, Categorical, Gru, GruCache, Init, Mlp, MlpCache, ParamArena};

/// Network family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Arch {
    /// Feed-forward actor and critic on the current observation.
    Mlp,
    /// A GRU context extractor (one for the actor, one for the critic) before each MLP.
    Gru {
        /// GRU hidden units.
        hidden: usize,
    },
}

/// Shapes and initialisation of an [`ActorCritic`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActorCriticConfig {
    /// Observation features.
    pub obs_dim: usize,
    /// Number of discrete actions.
    pub n_actions: usize,
    /// MLP or GRU + MLP.
    pub arch: Arch,
    /// Hidden layer widths of both MLP heads. Default `[64, 64]`.
    pub hidden: Vec<usize>,
    /// Hidden activation of both MLP heads. Default tanh (PPO's usual choice).
    pub activation: Activation,
    /// Initialisation of the MLP layers. Default PyTorch's `nn.Linear` default.
    pub init: Init,
    /// Factor applied to the actor's last-layer weights and bias after init, so the initial
    /// policy is close to uniform (the role of CleanRL's 0.01-gain orthogonal head). Default 0.01.
    pub actor_head_scale: f32,
}

impl ActorCriticConfig {
    /// Defaults (`Arch::Mlp`, `[64, 64]`, tanh, torch init, head scale 0.01) for the given sizes.
    pub fn new(obs_dim: usize, n_actions: usize) -> Self {
        ActorCriticConfig {
            obs_dim,
            n_actions,
            arch: Arch::Mlp,
            hidden: vec![64, 64],
            activation: Activation::Tanh,
            init: Init::TorchLinear,
            actor_head_scale: 0.01,
        }
    }

    /// Errors on an empty dimension.
    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field, value: usize| AgentError::Config {
            field,
            value: value.to_string(),
            why: "must be at least 1",
        };
        if self.obs_dim == 0 {
            return Err(bad("policy.obs_dim", 0));
        }
        if self.n_actions < 2 {
            return Err(AgentError::Config {
                field: "policy.n_actions",
                value: self.n_actions.to_string(),
                why: "a categorical policy needs at least 2 actions",
            });
        }
        if let Arch::Gru { hidden: 0 } = self.arch {
            return Err(bad("policy.arch.hidden", 0));
        }
        if self.hidden.contains(&0) {
            return Err(bad("policy.hidden", 0));
        }
        Ok(())
    }

    fn gru_hidden(&self) -> usize {
        match self.arch {
            Arch::Mlp => 0,
            Arch::Gru { hidden } => hidden,
        }
    }
}

/// The recurrent state of a batch of episodes (empty for [`Arch::Mlp`]), owned by the caller.
#[derive(Clone, Debug, PartialEq)]
pub struct RecurrentState {
    /// Actor GRU state `[batch, H]`.
    pub actor: Vec<f32>,
    /// Critic GRU state `[batch, H]`.
    pub critic: Vec<f32>,
}

impl RecurrentState {
    /// Zeroes every row (start of new episodes).
    pub fn reset(&mut self) {
        self.actor.fill(0.0);
        self.critic.fill(0.0);
    }
}

/// Buffers for [`ActorCritic::act`]; after a call, `head` holds the action distribution.
#[derive(Clone, Debug)]
pub struct ActScratch {
    gru: Option<GruCache>,
    h_out: Vec<f32>,
    x_in: Vec<f32>,
    actor: MlpCache,
    critic: MlpCache,
    values: Vec<f32>,
    /// The action distribution of the last [`ActorCritic::act`], `[batch, n_actions]`.
    pub head: Categorical,
}

impl ActScratch {
    /// The critic's values `[batch]` from the last [`ActorCritic::act`].
    pub fn values(&self) -> &[f32] {
        &self.values
    }
}

/// Buffers for [`ActorCritic::forward_seq`] / [`ActorCritic::backward_seq`] over
/// `[batch, steps]` windows; after a forward, `head` holds the per-step distributions.
#[derive(Clone, Debug)]
pub struct SeqWorkspace {
    max_rows: usize,
    batch: usize,
    steps: usize,
    gru_a: Option<GruCache>,
    gru_c: Option<GruCache>,
    ya: Vec<f32>,
    yc: Vec<f32>,
    xa: Vec<f32>,
    xc: Vec<f32>,
    actor: MlpCache,
    critic: MlpCache,
    values: Vec<f32>,
    dlogits: Vec<f32>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    /// Per-step action distributions of the last forward, `[batch·steps, n_actions]`.
    pub head: Categorical,
}

impl SeqWorkspace {
    /// The critic's values `[batch·steps]` of the last forward.
    pub fn values(&self) -> &[f32] {
        &self.values[..self.batch * self.steps]
    }
}

/// A categorical actor and a value critic sharing one [`ParamArena`].
#[derive(Clone, Debug)]
pub struct ActorCritic {
    /// The configuration it was built from.
    pub cfg: ActorCriticConfig,
    /// Every parameter (actor GRU, critic GRU, actor MLP, critic MLP) and its gradient.
    pub arena: ParamArena,
    actor_gru: Option<Gru>,
    critic_gru: Option<Gru>,
    actor: Mlp,
    critic: Mlp,
}

impl ActorCritic {
    /// Builds and initialises the networks (GRUs with PyTorch's default, MLPs with
    /// `cfg.init`, then the actor's last layer scaled by `cfg.actor_head_scale`). Draws, in
    /// order: actor GRU, critic GRU, actor MLP, critic MLP.
    pub fn new(cfg: ActorCriticConfig, rng: &mut Rng) -> Result<Self, AgentError> {
        cfg.validate()?;
        let mut arena = ParamArena::new();
        let h = cfg.gru_hidden();
        let (actor_gru, critic_gru) = match cfg.arch {
            Arch::Mlp => (None, None),
            Arch::Gru { hidden } => (
                Some(Gru::new(&mut arena, "actor_gru", cfg.obs_dim, hidden)),
                Some(Gru::new(&mut arena, "critic_gru", cfg.obs_dim, hidden)),
            ),
        };
        let mut sizes = cfg.hidden.clone();
        sizes.push(cfg.n_actions);
        let actor = Mlp::new(
            &mut arena,
            "actor",
            cfg.obs_dim + h,
            &sizes,
            cfg.activation,
            Activation::Identity,
        );
        *sizes.last_mut().expect("sizes has the output layer") = 1;
        let critic = Mlp::new(
            &mut arena,
            "critic",
            cfg.obs_dim + h,
            &sizes,
            cfg.activation,
            Activation::Identity,
        );
        for g in [&actor_gru, &critic_gru].into_iter().flatten() {
            g.init_torch_default(&mut arena.data, rng);
        }
        actor.init(&mut arena.data, cfg.init, rng);
        critic.init(&mut arena.data, cfg.init, rng);
        let last = actor.layers.last().expect("actor has layers");
        for s in [last.weight, last.bias] {
            arena.view_mut(s).iter_mut().for_each(|w| *w *= cfg.actor_head_scale);
        }
        Ok(ActorCritic { cfg, arena, actor_gru, critic_gru, actor, critic })
    }

    fn h(&self) -> usize {
        self.cfg.gru_hidden()
    }

    fn in_dim(&self) -> usize {
        self.cfg.obs_dim + self.h()
    }

    /// Whether the networks are recurrent.
    pub fn is_recurrent(&self) -> bool {
        self.actor_gru.is_some()
    }

    /// Zero recurrent state for `batch` episodes.
    pub fn initial_state(&self, batch: usize) -> RecurrentState {
        RecurrentState { actor: vec![0.0; batch * self.h()], critic: vec![0.0; batch * self.h()] }
    }

    /// Buffers for acting on up to `max_batch` episodes at once.
    pub fn act_scratch(&self, max_batch: usize) -> ActScratch {
        ActScratch {
            gru: self.actor_gru.map(|g| g.cache(max_batch, 1)),
            h_out: vec![0.0; max_batch * self.h()],
            x_in: vec![0.0; max_batch * self.in_dim()],
            actor: self.actor.cache(max_batch),
            critic: self.critic.cache(max_batch),
            values: vec![0.0; max_batch],
            head: Categorical::new(max_batch, self.cfg.n_actions),
        }
    }

    /// Buffers for sequence forward/backward over up to `max_batch × max_steps`.
    pub fn seq_workspace(&self, max_batch: usize, max_steps: usize) -> SeqWorkspace {
        let rows = max_batch * max_steps;
        let (h, d) = (self.h(), self.in_dim());
        SeqWorkspace {
            max_rows: rows,
            batch: 0,
            steps: 0,
            gru_a: self.actor_gru.map(|g| g.cache(max_batch, max_steps)),
            gru_c: self.critic_gru.map(|g| g.cache(max_batch, max_steps)),
            ya: vec![0.0; rows * h],
            yc: vec![0.0; rows * h],
            xa: vec![0.0; rows * d],
            xc: vec![0.0; rows * d],
            actor: self.actor.cache(rows),
            critic: self.critic.cache(rows),
            values: vec![0.0; rows],
            dlogits: vec![0.0; rows * self.cfg.n_actions],
            dx: vec![0.0; rows * d],
            dy: vec![0.0; rows * h],
            head: Categorical::new(rows, self.cfg.n_actions),
        }
    }

    /// One step for `batch` episodes: advances `state` with `obs[batch, obs_dim]`, leaves the
    /// action distribution in `scratch.head` and the values in `scratch.values()`.
    pub fn act(
        &self,
        obs: &[f32],
        batch: usize,
        state: &mut RecurrentState,
        scratch: &mut ActScratch,
    ) {
        let (o, h, d) = (self.cfg.obs_dim, self.h(), self.in_dim());
        let p = &self.arena.data;
        assert_eq!(obs.len(), batch * o, "ActorCritic::act: obs must be [batch, obs_dim]");
        let nets = [(&self.actor_gru, &mut state.actor), (&self.critic_gru, &mut state.critic)];
        let mut inputs: [Vec<f32>; 2] = [Vec::new(), Vec::new()];
        for (k, (gru, hstate)) in nets.into_iter().enumerate() {
            match gru {
                Some(g) => {
                    let cache = scratch.gru.as_mut().expect("recurrent scratch has a GRU cache");
                    g.step(p, obs, hstate, batch, &mut scratch.h_out[..batch * h], cache);
                    hstate.copy_from_slice(&scratch.h_out[..batch * h]);
                    concat_rows(obs, o, hstate, h, batch, &mut scratch.x_in[..batch * d]);
                    inputs[k] = scratch.x_in[..batch * d].to_vec();
                }
                None => inputs[k] = obs.to_vec(),
            }
        }
        let logits = self.actor.forward(p, &inputs[0], batch, &mut scratch.actor);
        scratch.head.forward(logits, batch);
        let v = self.critic.forward(p, &inputs[1], batch, &mut scratch.critic);
        scratch.values.clear();
        scratch.values.extend_from_slice(v);
    }

    /// Runs both networks over whole windows `obs[batch, steps, obs_dim]` from zero recurrent
    /// state, with validity `mask[batch, steps]` (padding carries the GRU state). Leaves the
    /// per-step distributions in `ws.head` and the values in `ws.values()`.
    pub fn forward_seq(
        &self,
        obs: &[f32],
        mask: Option<&[f32]>,
        batch: usize,
        steps: usize,
        ws: &mut SeqWorkspace,
    ) {
        let rows = batch * steps;
        assert!(rows <= ws.max_rows, "forward_seq: workspace too small");
        let (o, h, d) = (self.cfg.obs_dim, self.h(), self.in_dim());
        assert_eq!(obs.len(), rows * o, "forward_seq: obs must be [batch, steps, obs_dim]");
        ws.batch = batch;
        ws.steps = steps;
        let p = &self.arena.data;
        if let (Some(g), Some(c)) = (&self.actor_gru, ws.gru_a.as_mut()) {
            g.forward(p, obs, None, mask, batch, steps, &mut ws.ya[..rows * h], c);
            concat_rows(obs, o, &ws.ya, h, rows, &mut ws.xa[..rows * d]);
        } else {
            ws.xa[..rows * d].copy_from_slice(obs);
        }
        if let (Some(g), Some(c)) = (&self.critic_gru, ws.gru_c.as_mut()) {
            g.forward(p, obs, None, mask, batch, steps, &mut ws.yc[..rows * h], c);
            concat_rows(obs, o, &ws.yc, h, rows, &mut ws.xc[..rows * d]);
        } else {
            ws.xc[..rows * d].copy_from_slice(obs);
        }
        let logits = self.actor.forward(p, &ws.xa[..rows * d], rows, &mut ws.actor);
        ws.head.forward(logits, rows);
        let v = self.critic.forward(p, &ws.xc[..rows * d], rows, &mut ws.critic);
        ws.values[..rows].copy_from_slice(v);
    }

    /// Backpropagates through the last [`ActorCritic::forward_seq`] (same `obs`) the loss whose
    /// gradient is `dlogp[r]` on `log π(actions[r])`, `dent[r]` on the entropy and `dvalue[r]`
    /// on the value of each row `r` of `[batch·steps]`, accumulating into `self.arena.grad`.
    pub fn backward_seq(
        &mut self,
        obs: &[f32],
        actions: &[usize],
        dlogp: &[f32],
        dent: &[f32],
        dvalue: &[f32],
        ws: &mut SeqWorkspace,
    ) {
        let rows = ws.batch * ws.steps;
        let (o, h, d, k) = (self.cfg.obs_dim, self.h(), self.in_dim(), self.cfg.n_actions);
        let ActorCritic { arena, actor_gru, critic_gru, actor, critic, .. } = self;
        let (p, g) = arena.split();
        ws.head.backward(&actions[..rows], dlogp, Some(dent), &mut ws.dlogits[..rows * k]);
        let nets = [
            (actor, actor_gru, &ws.xa, &mut ws.actor, &mut ws.gru_a, &ws.dlogits[..]),
            (critic, critic_gru, &ws.xc, &mut ws.critic, &mut ws.gru_c, dvalue),
        ];
        for (mlp, gru, x, cache, gcache, dout) in nets {
            let want_dx = gru.is_some();
            let dx = if want_dx { Some(&mut ws.dx[..rows * d]) } else { None };
            mlp.backward(p, g, &x[..rows * d], &dout[..rows * mlp.out_dim()], cache, dx);
            if let (Some(gru), Some(gc)) = (gru.as_ref(), gcache.as_mut()) {
                for r in 0..rows {
                    ws.dy[r * h..(r + 1) * h].copy_from_slice(&ws.dx[r * d + o..(r + 1) * d]);
                }
                gru.backward(p, g, obs, &ws.dy[..rows * h], None, gc, None, None);
            }
        }
    }
}

#[cfg(test)]
mod tests;

#!/usr/bin/env python3
"""PyTorch (CPU) reference timings for the four fixed MAPLE engine workloads.

The Rust engine is benchmarked against these numbers; see bench/README.md for
the measured table and the exact commands. Everything here is plain PyTorch:
nn.Linear / nn.GRU / batched parameter tensors with torch.baddbmm, and
torch.optim.Adam(betas=(0.9, 0.999), eps=1e-8). float32, fixed seeds.

Workloads (default set):
  sac_update       one full SAC update (critic, actor, alpha, Polyak)
  gru_bptt         GRU(40->128) over T=10 + MLP head, full BPTT, Adam
  ensemble_train   7-member probabilistic ensemble, one train step
  ensemble_infer   7-member ensemble forward on 50,000 rows (inference_mode)
Extra workloads (only with --only NAME):
  ensemble20_infer 20-member Hopper-sized ensemble forward on 50,000 rows
  ensemble20_epoch 20-member Hopper-sized ensemble, one epoch over 200,000 rows
  context_sac_update one context-SAC update (Hopper dims, GRU 128, 256 windows x 10,
                   every entry valid, Q-target clip +-1000) on a fixed batch
  maple_rollout    one MAPLE epoch's model rollouts: 50,000 starts x H=10, policy
                   GRU step + embedding + actor, then all 20 members every step
  maple_updates    context-SAC updates (GRU extractors over 256 windows x 10),
                   N timed, extrapolated to the epoch's 1,000
  maple_refresh    both extractors' hidden states over the whole env pool
  maple_epoch      the three above in one process
Offline baselines (only with --only NAME), at sac_update's shapes (obs 17, act 6,
batch 256, [256, 256] unless noted), the formulas of docs' baselines spec (section):
  td3bc_update     TD3+BC (2): TWO updates per step, one policy_freq cycle (critics
                   only, then critics + actor + all targets)
  iql_update       IQL (3): value, AWR actor, critics on V(s'), Polyak
  cql_update       CQL(H) (4): SAC without the entropy backup + the importance-
                   sampled conservative term, N = 10 (3N = 30 candidates per state)
  combo_update     COMBO (5): the same on 128 real + 128 model rows, push-down over
                   the model rows, push-up over the real rows, 3 x 256 networks
  mobile_update    MOBILE (6): the penalty Std_i(mean_j min_k Q_t(s'_ij, a'_ij)) on
                   the 244 model rows (5 elites of a 4 x 200 ensemble, N = 10), then
                   SAC without the entropy backup, target clamped at 0, alpha <= 1

Timing: W warm-up steps, then K steps each timed with time.perf_counter; the
median (and min) milliseconds per step are reported.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

DTYPE = torch.float32
LOG2 = math.log(2.0)
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)

# Per-workload defaults for (steps, warmup); --steps / --warmup override them.
DEFAULT_STEPS = {
    "sac_update": (200, 20),
    "gru_bptt": (200, 20),
    "ensemble_train": (200, 20),
    "ensemble_infer": (20, 3),
    "ensemble20_infer": (10, 2),
    "ensemble20_epoch": (100, 10),
    "context_sac_update": (50, 5),
    "maple_rollout": (1, 0),
    "maple_updates": (1, 0),
    "maple_refresh": (1, 0),
    "maple_epoch": (1, 0),
    "td3bc_update": (100, 10),
    "iql_update": (200, 20),
    "cql_update": (50, 5),
    "combo_update": (50, 5),
    "mobile_update": (50, 5),
}
MAIN_WORKLOADS = ["sac_update", "gru_bptt", "ensemble_train", "ensemble_infer"]
EXTRA_WORKLOADS = ["ensemble20_infer", "ensemble20_epoch", "context_sac_update"]
MAPLE_WORKLOADS = ["maple_rollout", "maple_updates", "maple_refresh", "maple_epoch"]
BASELINE_WORKLOADS = ["td3bc_update", "iql_update", "cql_update", "combo_update",
                      "mobile_update"]
ALL_WORKLOADS = MAIN_WORKLOADS + EXTRA_WORKLOADS + MAPLE_WORKLOADS + BASELINE_WORKLOADS


def make_adam(params, lr, impl):
    kw = dict(lr=lr, betas=(0.9, 0.999), eps=1e-8)
    if impl == "foreach":
        kw["foreach"] = True
    elif impl == "fused":
        kw["fused"] = True
    # impl == "default": let torch pick (on CPU that is the per-tensor loop).
    return torch.optim.Adam(params, **kw)


# ---------------------------------------------------------------------------
# 1. SAC update
# ---------------------------------------------------------------------------
def _relu_trunk(inp, hidden, layers):
    """`layers` x (Linear(., hidden), ReLU)."""
    mods = []
    for i in range(layers):
        mods += [nn.Linear(inp if i == 0 else hidden, hidden), nn.ReLU()]
    return mods


def _tanh_gaussian(mean, log_std):
    """Reparameterised tanh-Gaussian sample and its log-prob (last dim summed, kept)."""
    std = log_std.exp()
    eps = torch.randn_like(mean)
    u = mean + std * eps
    a = torch.tanh(u)
    # Normal(mean, std).log_prob(u) with (u - mean) / std == eps.
    logp_u = -0.5 * eps.pow(2) - log_std - HALF_LOG_2PI
    # log |d tanh(u)/du| = 2 * (log 2 - u - softplus(-2u)).
    corr = 2.0 * (LOG2 - u - F.softplus(-2.0 * u))
    logp = (logp_u - corr).sum(-1, keepdim=True)
    return a, logp


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden=256, layers=2):
        super().__init__()
        self.trunk = nn.Sequential(*_relu_trunk(obs_dim, hidden, layers))
        self.mean = nn.Linear(hidden, act_dim)
        self.log_std = nn.Linear(hidden, act_dim)

    def _head(self, obs):
        h = self.trunk(obs)
        return self.mean(h), self.log_std(h).clamp(-5.0, 2.0)

    def sample(self, obs):
        """Reparameterised tanh-Gaussian sample and its log-prob ([B,1])."""
        mean, log_std = self._head(obs)
        return _tanh_gaussian(mean, log_std)

    def sample_n(self, obs, n):
        """n samples per row ([B,n,A]) and their log-probs ([B,n]): one network pass on
        the B rows, the Gaussian head repeated n times."""
        mean, log_std = self._head(obs)
        rep = (obs.shape[0], n, mean.shape[-1])
        a, logp = _tanh_gaussian(mean.unsqueeze(1).expand(rep), log_std.unsqueeze(1).expand(rep))
        return a, logp.squeeze(-1)


def make_critic(obs_dim, act_dim, hidden=256, layers=2):
    return nn.Sequential(*_relu_trunk(obs_dim + act_dim, hidden, layers), nn.Linear(hidden, 1))


def fixed_batch(seed, obs_dim=17, act_dim=6, batch=256):
    """The fixed random batch (s, a, r, d, s') every update workload reuses."""
    g = torch.Generator().manual_seed(seed + 1)
    obs = torch.randn(batch, obs_dim, generator=g)
    act = torch.rand(batch, act_dim, generator=g) * 2.0 - 1.0
    rew = torch.randn(batch, 1, generator=g)
    done = (torch.rand(batch, 1, generator=g) < 0.05).to(DTYPE)
    next_obs = torch.randn(batch, obs_dim, generator=g)
    return obs, act, rew, done, next_obs


def polyak_(targets, sources, tau):
    """targets <- (1 - tau) targets + tau sources (foreach, no grad)."""
    with torch.no_grad():
        torch._foreach_mul_(targets, 1.0 - tau)
        torch._foreach_add_(targets, sources, alpha=tau)


class SacWorkload:
    """One update = (a) target, (b) critic step, (c) actor step, (d) alpha step,
    (e) Polyak update.

    actor_critic_grads:
      "freeze": critic params get requires_grad_(False) during the actor pass,
                so autograd skips critic weight gradients (SpinningUp style).
      "zero":   the actor pass also fills critic .grad, which the next
                critic zero_grad(set_to_none=True) discards.
    polyak: "foreach" (torch._foreach_mul_/_foreach_add_) or "loop"
            (per-tensor mul_/add_), both under no_grad.
    """

    def __init__(self, adam_impl="default", actor_critic_grads="freeze",
                 polyak="foreach", seed=0, layers=2):
        torch.manual_seed(seed)
        obs_dim, act_dim = 17, 6
        self.gamma, self.tau = 0.99, 0.005
        self.target_entropy = -float(act_dim)
        self.actor = Actor(obs_dim, act_dim, layers=layers)
        self.q1 = make_critic(obs_dim, act_dim, layers=layers)
        self.q2 = make_critic(obs_dim, act_dim, layers=layers)
        self.q1_t = make_critic(obs_dim, act_dim, layers=layers)
        self.q2_t = make_critic(obs_dim, act_dim, layers=layers)
        self.q1_t.load_state_dict(self.q1.state_dict())
        self.q2_t.load_state_dict(self.q2.state_dict())
        for p in list(self.q1_t.parameters()) + list(self.q2_t.parameters()):
            p.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros((), dtype=DTYPE))
        self.critic_params = list(self.q1.parameters()) + list(self.q2.parameters())
        self.target_params = list(self.q1_t.parameters()) + list(self.q2_t.parameters())
        self.critic_opt = make_adam(self.critic_params, 3e-4, adam_impl)
        self.actor_opt = make_adam(self.actor.parameters(), 3e-4, adam_impl)
        self.alpha_opt = make_adam([self.log_alpha], 3e-4, adam_impl)
        self.actor_critic_grads = actor_critic_grads
        self.polyak_mode = polyak

        self.obs, self.act, self.rew, self.done, self.next_obs = fixed_batch(seed)
        self.obs_act = torch.cat([self.obs, self.act], dim=-1)

    def _set_critic_requires_grad(self, flag):
        for p in self.critic_params:
            p.requires_grad_(flag)

    def _polyak(self):
        tau = self.tau
        with torch.no_grad():
            if self.polyak_mode == "foreach":
                torch._foreach_mul_(self.target_params, 1.0 - tau)
                torch._foreach_add_(self.target_params, self.critic_params, alpha=tau)
            else:
                for pt, p in zip(self.target_params, self.critic_params):
                    pt.mul_(1.0 - tau).add_(p, alpha=tau)

    def step(self):
        alpha = self.log_alpha.detach().exp()
        # (a) target
        with torch.no_grad():
            a2, logp2 = self.actor.sample(self.next_obs)
            sa2 = torch.cat([self.next_obs, a2], dim=-1)
            q_t = torch.min(self.q1_t(sa2), self.q2_t(sa2)) - alpha * logp2
            y = self.rew + self.gamma * (1.0 - self.done) * q_t
        # (b) critics
        critic_loss = F.mse_loss(self.q1(self.obs_act), y) + F.mse_loss(self.q2(self.obs_act), y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        actor_loss = self._actor_alpha_polyak(alpha)
        return {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "alpha": alpha.item(),
        } if self._want_losses else None

    def _actor_alpha_polyak(self, alpha):
        """Steps (c)-(e); returns the actor loss."""
        # (c) actor
        freeze = self.actor_critic_grads == "freeze"
        if freeze:
            self._set_critic_requires_grad(False)
        a_new, logp = self.actor.sample(self.obs)
        sa = torch.cat([self.obs, a_new], dim=-1)
        q_new = torch.min(self.q1(sa), self.q2(sa))
        actor_loss = (alpha * logp - q_new).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        if freeze:
            self._set_critic_requires_grad(True)
        # "zero" mode: critic .grad from this pass is dropped by the next
        # critic_opt.zero_grad(set_to_none=True) before the critic backward.
        # (d) alpha
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        if self.log_alpha_max is not None:  # MOBILE: alpha <= 1
            with torch.no_grad():
                self.log_alpha.clamp_(max=self.log_alpha_max)
        # (e) Polyak
        self._polyak()
        return actor_loss

    _want_losses = False
    log_alpha_max = None


# ---------------------------------------------------------------------------
# 2. GRU BPTT
# ---------------------------------------------------------------------------
class GruModel(nn.Module):
    def __init__(self, inp=40, hidden=128, ctx=16, head=256):
        super().__init__()
        self.gru = nn.GRU(inp, hidden, batch_first=True)
        self.proj = nn.Sequential(nn.Linear(hidden, ctx), nn.Tanh())
        self.head = nn.Sequential(
            nn.Linear(ctx, head), nn.ReLU(),
            nn.Linear(head, head), nn.ReLU(),
            nn.Linear(head, 1),
        )

    def forward(self, x, h0):
        out, _ = self.gru(x, h0)          # [B,T,H]
        return self.head(self.proj(out))  # [B,T,1]


class GruWorkload:
    def __init__(self, adam_impl="default", seed=0):
        torch.manual_seed(seed)
        batch, t, inp, hidden = 256, 10, 40, 128
        self.model = GruModel(inp, hidden)
        self.opt = make_adam(self.model.parameters(), 3e-4, adam_impl)
        g = torch.Generator().manual_seed(seed + 1)
        self.x = torch.randn(batch, t, inp, generator=g)
        self.y = torch.randn(batch, t, 1, generator=g)
        self.h0 = torch.zeros(1, batch, hidden)

    def step(self):
        self.opt.zero_grad(set_to_none=True)
        loss = F.mse_loss(self.model(self.x, self.h0), self.y)
        loss.backward()
        self.opt.step()
        return {"loss": loss.item()} if self._want_losses else None

    _want_losses = False


# ---------------------------------------------------------------------------
# 3/4. Probabilistic ensemble (batched weights, baddbmm)
# ---------------------------------------------------------------------------
class Ensemble(nn.Module):
    """E members, 4 hidden layers (swish), mean head and log-variance head,
    weights [E,in,out] and biases [E,1,out]. Init: truncated normal with
    std 1/(2*sqrt(in)) (MBPO/MOPO style), zero biases."""

    HIDDEN_WD = (2.5e-5, 5e-5, 7.5e-5, 7.5e-5)
    HEAD_WD = 1e-4

    def __init__(self, members, inp, out, hidden=200, n_hidden=4):
        super().__init__()
        dims = [inp] + [hidden] * n_hidden
        self.hidden_w = nn.ParameterList()
        self.hidden_b = nn.ParameterList()
        for i in range(n_hidden):
            self.hidden_w.append(nn.Parameter(self._init_w(members, dims[i], dims[i + 1])))
            self.hidden_b.append(nn.Parameter(torch.zeros(members, 1, dims[i + 1])))
        self.mean_w = nn.Parameter(self._init_w(members, hidden, out))
        self.mean_b = nn.Parameter(torch.zeros(members, 1, out))
        self.lv_w = nn.Parameter(self._init_w(members, hidden, out))
        self.lv_b = nn.Parameter(torch.zeros(members, 1, out))
        self.max_logvar = nn.Parameter(torch.full((1, out), 0.5))
        self.min_logvar = nn.Parameter(torch.full((1, out), -10.0))

    @staticmethod
    def _init_w(e, fan_in, fan_out):
        w = torch.empty(e, fan_in, fan_out)
        std = 1.0 / (2.0 * math.sqrt(fan_in))
        nn.init.trunc_normal_(w, std=std, a=-2.0 * std, b=2.0 * std)
        return w

    def forward(self, x, inplace_act=False):
        """x: [E,N,in] -> (mean [E,N,out], bounded logvar [E,N,out]).
        inplace_act=True applies swish in place (inference only: saves one
        [E,N,200] temporary per layer; identical results)."""
        h = x
        for w, b in zip(self.hidden_w, self.hidden_b):
            # silu(x) == x * sigmoid(x) (swish)
            h = F.silu(torch.baddbmm(b, h, w), inplace=inplace_act)
        mu = torch.baddbmm(self.mean_b, h, self.mean_w)
        raw = torch.baddbmm(self.lv_b, h, self.lv_w)
        lv = self.max_logvar - F.softplus(self.max_logvar - raw)
        lv = self.min_logvar + F.softplus(lv - self.min_logvar)
        return mu, lv

    def decay_loss(self):
        loss = 0.0
        for wd, w in zip(self.HIDDEN_WD, self.hidden_w):
            loss = loss + wd * 0.5 * w.pow(2).sum()
        loss = loss + self.HEAD_WD * 0.5 * self.mean_w.pow(2).sum()
        loss = loss + self.HEAD_WD * 0.5 * self.lv_w.pow(2).sum()
        return loss

    def loss(self, x, y):
        mu, lv = self(x)
        inv_var = torch.exp(-lv)
        # per member: mean over (rows, dims); summed over members
        mse_term = ((mu - y).pow(2) * inv_var).mean(dim=(1, 2)).sum()
        var_term = lv.mean(dim=(1, 2)).sum()
        loss = mse_term + var_term
        loss = loss + 0.01 * self.max_logvar.sum() - 0.01 * self.min_logvar.sum()
        return loss + self.decay_loss()


class EnsembleTrainWorkload:
    def __init__(self, adam_impl="default", seed=0, members=7, inp=23, out=18, batch=256):
        torch.manual_seed(seed)
        self.model = Ensemble(members, inp, out)
        self.opt = make_adam(self.model.parameters(), 1e-3, adam_impl)
        g = torch.Generator().manual_seed(seed + 1)
        self.x = torch.randn(members, batch, inp, generator=g)
        self.y = torch.randn(members, batch, out, generator=g)

    def step(self):
        self.opt.zero_grad(set_to_none=True)
        loss = self.model.loss(self.x, self.y)
        loss.backward()
        self.opt.step()
        return {"loss": loss.item()} if self._want_losses else None

    _want_losses = False


class EnsembleInferWorkload:
    def __init__(self, seed=0, members=7, inp=23, out=18, rows=50_000):
        torch.manual_seed(seed)
        self.model = Ensemble(members, inp, out)
        for p in self.model.parameters():
            p.requires_grad_(False)
        g = torch.Generator().manual_seed(seed + 1)
        base = torch.randn(rows, inp, generator=g)
        # Every member sees the same rows: a stride-0 expand, no copy.
        self.x = base.unsqueeze(0).expand(members, rows, inp)
        self.members, self.rows, self.out = members, rows, out

    def step(self):
        with torch.inference_mode():
            mu, lv = self.model(self.x, inplace_act=True)
        assert mu.shape == (self.members, self.rows, self.out)
        return None


class EnsembleEpochWorkload:
    """20-member Hopper ensemble (14 -> 12), 200,000 training rows, batch 256
    per member. Each member draws its own random permutation of the rows per
    epoch; a step gathers [E,256,14] / [E,256,12] and does one train step.
    The gather is part of the timed step."""

    def __init__(self, adam_impl="default", seed=0, members=20, inp=14, out=12,
                 rows=200_000, batch=256):
        torch.manual_seed(seed)
        self.model = Ensemble(members, inp, out)
        self.opt = make_adam(self.model.parameters(), 1e-3, adam_impl)
        g = torch.Generator().manual_seed(seed + 1)
        self.x_all = torch.randn(rows, inp, generator=g)
        self.y_all = torch.randn(rows, out, generator=g)
        self.members, self.rows, self.batch = members, rows, batch
        self.steps_per_epoch = math.ceil(rows / batch)
        self._new_epoch()

    def _new_epoch(self):
        self.perm = torch.argsort(torch.rand(self.members, self.rows), dim=1)
        self.cursor = 0

    def step(self):
        if self.cursor >= self.rows:
            self._new_epoch()
        idx = self.perm[:, self.cursor:self.cursor + self.batch]  # [E,b] (last batch shorter)
        self.cursor += self.batch
        x = self.x_all[idx]
        y = self.y_all[idx]
        self.opt.zero_grad(set_to_none=True)
        loss = self.model.loss(x, y)
        loss.backward()
        self.opt.step()
        return None


# ---------------------------------------------------------------------------
# MAPLE epoch: rollouts, context-SAC updates, hidden refresh
# ---------------------------------------------------------------------------
# Hopper dims and the paper's defaults (maple_train::maple::MapleConfig::paper()):
# GRU 128 extractors over (s_t, a_{t-1}), tanh embedding 128 -> 16, skip connection,
# actor and twin critics [256, 256] ReLU, 20-member 4x200 swish ensemble (14 elites),
# 50,000 rollouts x H = 10, penalty max_k ||sigma_k|| over all members clipped to 40,
# lambda 0.25, batch 256 windows (5 % real), 1,000 updates per epoch.
M_S, M_A, M_H, M_HID, M_EMB = 11, 3, 10, 128, 16
M_MEMBERS, M_ELITES = 20, 14
M_LAMBDA, M_CLIP, M_GAMMA, M_TAU = 0.25, 40.0, 0.99, 0.005
M_POOL_ROWS, M_BATCH, M_REAL = 250_000, 256, 0.05
M_TARGET_ENTROPY = -3.0


def _peak_rss_mb():
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def hopper_like(n, seed=0):
    """n Hopper-shaped transitions in trajectories of 100-1000 steps (consecutive within a
    trajectory): obs [n,11], act [n,3], rew [n], next_obs [n,11], last_act [n,3], starts."""
    g = torch.Generator().manual_seed(seed)
    lens = []
    while sum(lens) < n:
        lens.append(int(torch.randint(100, 1001, (1,), generator=g)))
    lens[-1] -= sum(lens) - n
    obs = torch.empty(n, M_S)
    nxt = torch.empty(n, M_S)
    scale = torch.tensor([0.002, 0.002] + [0.05] * (M_S - 2))
    i = 0
    for L in lens:
        s0 = torch.cat([1.25 + 0.05 * torch.randn(1, generator=g),
                        0.05 * torch.randn(1, generator=g),
                        0.5 * torch.randn(M_S - 2, generator=g)])
        walk = s0 + torch.cumsum(torch.randn(L, M_S, generator=g) * scale, 0)
        obs[i] = s0
        obs[i + 1:i + L] = walk[:-1]
        nxt[i:i + L] = walk
        i += L
    act = torch.rand(n, M_A, generator=g) * 2 - 1
    rew = 3.0 + 0.5 * torch.randn(n, generator=g)
    starts = torch.tensor([0] + list(torch.cumsum(torch.tensor(lens), 0)[:-1]))
    last = torch.zeros(n, M_A)
    first = torch.zeros(n, dtype=torch.bool)
    first[starts] = True
    last[1:] = act[:-1]
    last[first] = 0.0
    return dict(obs=obs, act=act, rew=rew, next_obs=nxt, last=last,
                lens=lens, starts=starts.tolist())


def _mlp(sizes):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def _hopper_terminal(s):
    """Official MAPLE hopper termination on the unclipped next state [N, 11]."""
    ok = torch.isfinite(s).all(-1) & (s < 100).all(-1) & (s[:, 0] > 0.7) & (s[:, 1].abs() < 0.2)
    return ~ok


class ContextSacTorch:
    """MAPLE's context-aware SAC in PyTorch, the same update as
    maple_agents::context_sac::ContextSac::update (critic -> alpha -> actor, polixir order)."""

    def __init__(self, q_bounds, seed=0):
        torch.manual_seed(seed)
        S, A = M_S, M_A
        self.p_gru = nn.GRU(S + A, M_HID, batch_first=True)
        self.p_emb = nn.Linear(M_HID, M_EMB)
        self.actor = _mlp([M_EMB + S, 256, 256, 2 * A])
        self.v_gru = nn.GRU(S + A, M_HID, batch_first=True)
        self.v_emb = nn.Linear(M_HID, M_EMB)
        self.q = [_mlp([M_EMB + S + A, 256, 256, 1]) for _ in range(2)]
        self.q_t = [_mlp([M_EMB + S + A, 256, 256, 1]) for _ in range(2)]
        for qt, q in zip(self.q_t, self.q):
            qt.load_state_dict(q.state_dict())
            for p in qt.parameters():
                p.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros(()))
        self.policy_params = (list(self.p_gru.parameters()) + list(self.p_emb.parameters())
                              + list(self.actor.parameters()))
        self.critic_params = list(self.q[0].parameters()) + list(self.q[1].parameters())
        self.value_params = (list(self.v_gru.parameters()) + list(self.v_emb.parameters())
                             + self.critic_params)
        self.target_params = list(self.q_t[0].parameters()) + list(self.q_t[1].parameters())
        self.policy_opt = make_adam(self.policy_params, 3e-4, "default")
        self.value_opt = make_adam(self.value_params, 3e-4, "default")
        self.alpha_opt = make_adam([self.log_alpha], 3e-4, "default")
        self.q_lo, self.q_hi = q_bounds

    def head(self, z, s, eps):
        out = self.actor(torch.cat([z, s], -1))
        mean, log_std = out.chunk(2, -1)
        mean = mean.clamp(-9.0, 9.0)
        log_std = log_std.clamp(-5.0, 2.0)
        u = mean + log_std.exp() * eps
        a = torch.tanh(u)
        logp_u = -0.5 * eps.pow(2) - log_std - HALF_LOG_2PI
        corr = 2.0 * (LOG2 - u - F.softplus(-2.0 * u))
        return a, (logp_u - corr).sum(-1)

    def act(self, obs, last, h, eps):
        """One rollout step for [N] rows: new hidden, sampled action."""
        _, hn = self.p_gru(torch.cat([obs, last], -1)[:, None], h[None])
        hn = hn[0]
        z = torch.tanh(self.p_emb(hn))
        a, _ = self.head(z, obs, eps)
        return a, hn

    def _extract(self, gru, emb, x, h0, x_extra, last_idx, use_shift):
        B = x.shape[0]
        ar = torch.arange(B)
        y, _ = gru(x, h0[None].contiguous())                 # [B, T, Hd]
        h_last = y[ar, last_idx]                               # state after the last valid step
        _, h_ex = gru(x_extra, h_last[None].contiguous())      # the extra step (s_{t+1}, a_t)
        h_ex = h_ex[0]
        y_shift = torch.cat([y[:, 1:], h_ex[:, None]], 1)
        hn = torch.where(use_shift, y_shift, h_ex[:, None].expand_as(y))
        return torch.tanh(emb(y)), torch.tanh(emb(hn))

    def update(self, b):
        obs, act, last, rew = b["obs"], b["act"], b["last"], b["rew"]
        term, nxt, valid = b["term"], b["next_obs"], b["valid"]
        B, T = valid.shape
        m = (valid > 0).to(DTYPE)
        nv = m.sum()
        lens = m.sum(1).long()
        last_idx = (lens - 1).clamp(min=0)
        ar = torch.arange(B)
        x = torch.cat([obs, last], -1)
        x_extra = torch.cat([nxt[ar, last_idx], act[ar, last_idx]], -1)[:, None]
        use_shift = (torch.arange(T)[None] + 1 < lens[:, None])[..., None]
        zp, zpn = self._extract(self.p_gru, self.p_emb, x, b["hp"], x_extra, last_idx, use_shift)
        zv, zvn = self._extract(self.v_gru, self.v_emb, x, b["hv"], x_extra, last_idx, use_shift)
        alpha = self.log_alpha.detach().exp()
        # target
        with torch.no_grad():
            a2, logp2 = self.head(zpn.detach(), nxt, torch.randn(B, T, M_A))
            ca2 = torch.cat([zvn.detach(), nxt, a2], -1)
            v = torch.min(self.q_t[0](ca2), self.q_t[1](ca2))[..., 0] - alpha * logp2
            y = (rew + M_GAMMA * (1.0 - term) * v).clamp(self.q_lo, self.q_hi) * m
        # critics + value extractor
        ca = torch.cat([zv, obs, act], -1)
        l1 = ((self.q[0](ca)[..., 0] - y).pow(2) * m).sum() / nv
        l2 = ((self.q[1](ca)[..., 0] - y).pow(2) * m).sum() / nv
        self.value_opt.zero_grad(set_to_none=True)
        (0.5 * (l1 + l2)).backward()
        self.value_opt.step()
        # alpha
        a_pi, logp = self.head(zp, obs, torch.randn(B, T, M_A))
        mean_logp = (logp.detach() * m).sum() / nv
        alpha_loss = -self.log_alpha * (mean_logp + M_TARGET_ENTROPY)
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        alpha = self.log_alpha.detach().exp()
        # actor + policy extractor (critics frozen)
        for p in self.critic_params:
            p.requires_grad_(False)
        cp = torch.cat([zv.detach(), obs, a_pi], -1)
        qpi = torch.min(self.q[0](cp), self.q[1](cp))[..., 0]
        actor_loss = ((alpha * logp - qpi) * m).sum() / nv
        self.policy_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.policy_opt.step()
        for p in self.critic_params:
            p.requires_grad_(True)
        with torch.no_grad():
            torch._foreach_mul_(self.target_params, 1.0 - M_TAU)
            torch._foreach_add_(self.target_params, self.critic_params, alpha=M_TAU)
        return l1.item()


class ContextSacUpdateWorkload:
    """One ContextSacTorch.update on a fixed random batch: the Rust side is
    maple_cli::bench::ContextSacUpdate (the shipped ContextSac::update)."""

    def __init__(self, seed=0):
        self.agent = ContextSacTorch((-1000.0, 1000.0), seed)
        g = torch.Generator().manual_seed(seed + 1)
        B, T, S, A = M_BATCH, M_H, M_S, M_A
        self.batch = {
            "obs": torch.randn(B, T, S, generator=g),
            "act": torch.rand(B, T, A, generator=g) * 2.0 - 1.0,
            "last": torch.rand(B, T, A, generator=g) * 2.0 - 1.0,
            "rew": torch.randn(B, T, generator=g),
            "term": torch.zeros(B, T),
            "next_obs": torch.randn(B, T, S, generator=g),
            "valid": torch.ones(B, T),
            "hp": torch.randn(B, M_HID, generator=g) * 0.5,
            "hv": torch.randn(B, M_HID, generator=g) * 0.5,
        }

    def step(self):
        self.agent.update(self.batch)


class MapleEpochWorkload:
    """The data, ensemble, agent and pools of one MAPLE epoch (see maple_epoch.rs)."""

    def __init__(self, args, seed=0):
        torch.manual_seed(seed)
        d = hopper_like(args.transitions, seed)
        self.d = d
        n = d["obs"].shape[0]
        self.n = n
        inp = torch.cat([d["obs"], d["act"]], -1)
        self.in_mu, self.in_sd = inp.mean(0), inp.std(0).clamp(min=1e-12)
        self.ens = Ensemble(M_MEMBERS, M_S + M_A, 1 + M_S)
        for p in self.ens.parameters():
            p.requires_grad_(False)
        allobs = torch.cat([d["obs"], d["next_obs"]])
        lo, hi = allobs.min(0).values, allobs.max(0).values
        w = hi - lo
        self.s_lo = (lo - 0.05 * w).clamp(max=-100.0)
        self.s_hi = (hi + 0.05 * w).clamp(min=100.0)
        self.r_lo = float(d["rew"].min()) - M_CLIP * M_LAMBDA
        self.r_hi = float(d["rew"].max())
        self.agent = ContextSacTorch((self.r_lo / (1 - M_GAMMA), self.r_hi / (1 - M_GAMMA)), seed)
        self.hp = torch.zeros(n, M_HID)
        self.hv = torch.zeros(n, M_HID)
        # env pool: chunks of H steps of every trajectory, padded
        chunk_of, col_of = [], []
        rows = 0
        for st, L in zip(d["starts"], d["lens"]):
            k = torch.arange(L)
            chunk_of.append(rows + k // M_H)
            col_of.append(k % M_H)
            rows += (L + M_H - 1) // M_H
        chunk_of, col_of = torch.cat(chunk_of), torch.cat(col_of)
        self.chunk_step0 = torch.zeros(rows, dtype=torch.long)
        self.chunk_step0[chunk_of[col_of == 0]] = torch.nonzero(col_of == 0)[:, 0]
        self.env = self._empty_pool(rows)
        e = self.env
        e["obs"][chunk_of, col_of] = d["obs"]
        e["act"][chunk_of, col_of] = d["act"]
        e["last"][chunk_of, col_of] = d["last"]
        e["next_obs"][chunk_of, col_of] = d["next_obs"]
        e["rew"][chunk_of, col_of] = d["rew"]
        e["valid"][chunk_of, col_of] = 1.0
        self.env_rows = rows
        self.pool = self._empty_pool(M_POOL_ROWS)
        self.pool_len, self.pool_head = 0, 0
        self.g = torch.Generator().manual_seed(seed + 3)

    @staticmethod
    def _empty_pool(rows):
        z = lambda *shape: torch.zeros(*shape)
        return dict(obs=z(rows, M_H, M_S), act=z(rows, M_H, M_A), last=z(rows, M_H, M_A),
                    next_obs=z(rows, M_H, M_S), rew=z(rows, M_H), term=z(rows, M_H),
                    valid=z(rows, M_H), hp=z(rows, M_HID), hv=z(rows, M_HID))

    def refresh(self):
        """Both extractors from zero over every whole trajectory, padded batches of 400."""
        d = self.d
        x_all = torch.cat([d["obs"], d["last"]], -1)
        with torch.inference_mode():
            for gru, store in ((self.agent.p_gru, self.hp), (self.agent.v_gru, self.hv)):
                for g0 in range(0, len(d["lens"]), 400):
                    starts = d["starts"][g0:g0 + 400]
                    lens = d["lens"][g0:g0 + 400]
                    tmax = max(lens)
                    x = torch.zeros(len(lens), tmax, M_S + M_A)
                    for r, (st, L) in enumerate(zip(starts, lens)):
                        x[r, :L] = x_all[st:st + L]
                    y, _ = gru(x)
                    for r, (st, L) in enumerate(zip(starts, lens)):
                        store[st] = 0.0
                        store[st + 1:st + L] = y[r, :L - 1]
            self.env["hp"][:] = self.hp[self.chunk_step0]
            self.env["hv"][:] = self.hv[self.chunk_step0]

    def ens_forward(self, obs, a):
        x = (torch.cat([obs, a], -1) - self.in_mu) / self.in_sd
        mu, lv = self.ens(x.unsqueeze(0).expand(M_MEMBERS, *x.shape), inplace_act=True)
        mu[..., 1:] += obs
        return mu, lv

    def rollout(self, n):
        """n starts uniform over real steps, H steps; returns the windows (dict) and the
        valid fraction."""
        g = self.g
        with torch.inference_mode():
            idx = torch.randint(0, self.n, (n,), generator=g)
            obs, last = self.d["obs"][idx].clone(), self.d["last"][idx].clone()
            h = self.hp[idx].clone()
            w = self._empty_pool(n)
            w["hp"][:] = h
            w["hv"][:] = self.hv[idx]
            alive = torch.ones(n, dtype=torch.bool)
            ar = torch.arange(n)
            members = None
            for i in range(M_H):
                a, h = self.agent.act(obs, last, h, torch.randn(n, M_A, generator=g))
                if i == 0:
                    members = torch.randint(0, M_ELITES, (n,), generator=g)
                mu, lv = self.ens_forward(obs, a)
                sel_mu, sel_lv = mu[members, ar], lv[members, ar]
                sample = sel_mu + (0.5 * sel_lv).exp() * torch.randn(n, 1 + M_S, generator=g)
                pen = lv.exp().sum(-1).sqrt().max(0).values.clamp(0.0, M_CLIP)
                pen = torch.nan_to_num(pen, nan=M_CLIP)
                r, s2 = sample[:, 0], sample[:, 1:]
                done = _hopper_terminal(s2)
                rt = (r - M_LAMBDA * pen).clamp(self.r_lo, self.r_hi)
                s2 = torch.nan_to_num(s2, nan=0.0).clamp(self.s_lo, self.s_hi)
                w["obs"][:, i] = obs
                w["act"][:, i] = a
                w["last"][:, i] = last
                w["next_obs"][:, i] = s2
                w["rew"][:, i] = rt
                w["term"][:, i] = (alive & done).to(DTYPE)
                w["valid"][:, i] = alive.to(DTYPE)
                alive = alive & ~done
                obs, last = s2, a
        return w, float(w["valid"].mean())

    def push(self, w):
        n = w["obs"].shape[0]
        idx = (torch.arange(n) + self.pool_head) % M_POOL_ROWS
        for k, v in w.items():
            self.pool[k][idx] = v
        self.pool_head = (self.pool_head + n) % M_POOL_ROWS
        self.pool_len = min(M_POOL_ROWS, self.pool_len + n)

    def sample_mixed(self):
        g = self.g
        n_real = int(M_BATCH * M_REAL)
        ie = torch.randint(0, self.env_rows, (n_real,), generator=g)
        im = torch.randint(0, self.pool_len, (M_BATCH - n_real,), generator=g)
        return {k: torch.cat([self.env[k][ie], self.pool[k][im]]) for k in self.env}

    def step_parts(self, n):
        """One policy step and one ensemble forward on n rows, alone (seconds)."""
        g = self.g
        idx = torch.randint(0, self.n, (n,), generator=g)
        obs, last, h = self.d["obs"][idx], self.d["last"][idx], self.hp[idx]
        with torch.inference_mode():
            t0 = time.perf_counter()
            a, _ = self.agent.act(obs, last, h, torch.randn(n, M_A, generator=g))
            t1 = time.perf_counter()
            self.ens_forward(obs, a)
            t2 = time.perf_counter()
        return t1 - t0, t2 - t1


def run_maple(name, args):
    """Runs one MAPLE-epoch phase (or all for maple_epoch); returns {phase: {...}} and the
    foreign load per phase."""
    wl = MapleEpochWorkload(args, args.seed)
    phases = ["maple_refresh", "maple_rollout", "maple_updates"] if name == "maple_epoch" else [name]
    if phases[0] != "maple_refresh":
        wl.refresh()  # the loop refreshes before epoch 0
    out, foreign = {}, {}
    for ph in phases:
        with ForeignLoad() as fl:
            if ph == "maple_refresh":
                t0 = time.perf_counter()
                wl.refresh()
                r = {"refresh_s": time.perf_counter() - t0}
            elif ph == "maple_rollout":
                t0 = time.perf_counter()
                w, frac = wl.rollout(args.rollout_rows)
                t1 = time.perf_counter()
                wl.push(w)
                t2 = time.perf_counter()
                pol, ens = wl.step_parts(args.rollout_rows)
                r = {"rollout_s": t1 - t0, "starts_push_s": t2 - t1, "policy_step_s": pol,
                     "ensemble_step_s": ens, "valid_frac": frac}
                del w
            else:
                if wl.pool_len == 0:
                    w, _ = wl.rollout(min(2000, args.rollout_rows))
                    wl.push(w)
                times, samp, q = [], 0.0, 0.0
                for k in range(args.epoch_warmup + args.epoch_updates):
                    t0 = time.perf_counter()
                    b = wl.sample_mixed()
                    t1 = time.perf_counter()
                    loss = wl.agent.update(b)
                    if k >= args.epoch_warmup:
                        times.append((time.perf_counter() - t0) * 1e3)
                        samp += (t1 - t0) * 1e3
                        q += loss
                mean = sum(times) / len(times)
                r = {"update_mean_ms": mean, "update_median_ms": statistics.median(times),
                     "sample_mean_ms": samp / len(times), "timed_updates": len(times),
                     "updates_s": mean * 1000 / 1e3, "qf1_loss_mean": q / len(times)}
        r["peak_rss_mb"] = _peak_rss_mb()
        out[ph] = {k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items()}
        foreign[ph] = None if fl.cores is None else round(fl.cores, 3)
        if not args.json:
            print(f"{ph:15s} " + "  ".join(f"{k} {v}" for k, v in out[ph].items()), flush=True)
    return out, foreign


# ---------------------------------------------------------------------------
# Offline baselines at sac_update's shapes (/work/shared/spec/baselines.md
# sections 2-6), each doing the same network passes as the shipped Rust update
# (maple_agents::td3bc / iql / sac with the conservative term,
# maple_train::algos::mobile::BellmanPenalty).
# ---------------------------------------------------------------------------
B_S, B_A = 17, 6


class Td3BcWorkload:
    """TD3+BC (section 2). One step = one policy_freq cycle = TWO updates: each
    normalises s and s' ((s - mu)/sigma over the batch, sigma + 1e-3), target
    policy smoothing (sigma 0.2, clip 0.5), y = r + 0.99(1-d) min Q_t(s', a~'),
    both critics' MSEs summed, one Adam; the second update also steps the actor,
    L = -lambda mean Q_1(s, pi(s)) + mse(pi(s), a), lambda = 2.5 / mean|Q_1|
    detached, through critic 1 frozen, then Polyak 0.005 on both target critics
    and the target actor."""

    def __init__(self, adam_impl="default", seed=0):
        torch.manual_seed(seed)
        self.gamma, self.tau, self.alpha = 0.99, 0.005, 2.5
        self.policy_noise, self.noise_clip, self.policy_freq = 0.2, 0.5, 2
        self.actor = nn.Sequential(*_relu_trunk(B_S, 256, 2), nn.Linear(256, B_A), nn.Tanh())
        self.actor_t = nn.Sequential(*_relu_trunk(B_S, 256, 2), nn.Linear(256, B_A), nn.Tanh())
        self.actor_t.load_state_dict(self.actor.state_dict())
        self.q1, self.q2 = make_critic(B_S, B_A), make_critic(B_S, B_A)
        self.q1_t, self.q2_t = make_critic(B_S, B_A), make_critic(B_S, B_A)
        self.q1_t.load_state_dict(self.q1.state_dict())
        self.q2_t.load_state_dict(self.q2.state_dict())
        for p in list(self.q1_t.parameters()) + list(self.q2_t.parameters()) + \
                list(self.actor_t.parameters()):
            p.requires_grad_(False)
        self.critic_params = list(self.q1.parameters()) + list(self.q2.parameters())
        self.target_params = list(self.q1_t.parameters()) + list(self.q2_t.parameters()) + \
            list(self.actor_t.parameters())
        self.source_params = self.critic_params + list(self.actor.parameters())
        self.critic_opt = make_adam(self.critic_params, 3e-4, adam_impl)
        self.actor_opt = make_adam(self.actor.parameters(), 3e-4, adam_impl)
        self.obs, self.act, self.rew, self.done, self.next_obs = fixed_batch(seed)
        self.mu = self.obs.mean(0, keepdim=True)
        self.sigma = self.obs.std(0, keepdim=True) + 1e-3
        self.total_it = 0

    def _update(self):
        self.total_it += 1
        s = (self.obs - self.mu) / self.sigma
        s2 = (self.next_obs - self.mu) / self.sigma
        with torch.no_grad():
            noise = (torch.randn_like(self.act) * self.policy_noise).clamp(
                -self.noise_clip, self.noise_clip)
            a2 = (self.actor_t(s2) + noise).clamp(-1.0, 1.0)
            sa2 = torch.cat([s2, a2], dim=-1)
            y = self.rew + self.gamma * (1.0 - self.done) * torch.min(self.q1_t(sa2), self.q2_t(sa2))
        sa = torch.cat([s, self.act], dim=-1)
        critic_loss = F.mse_loss(self.q1(sa), y) + F.mse_loss(self.q2(sa), y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        if self.total_it % self.policy_freq == 0:
            for p in self.q1.parameters():
                p.requires_grad_(False)
            pi = self.actor(s)
            q = self.q1(torch.cat([s, pi], dim=-1))
            lmbda = self.alpha / q.abs().mean().detach()
            actor_loss = -lmbda * q.mean() + F.mse_loss(pi, self.act)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
            for p in self.q1.parameters():
                p.requires_grad_(True)
            polyak_(self.target_params, self.source_params, self.tau)

    def step(self):
        for _ in range(self.policy_freq):
            self._update()
        return None


class IqlWorkload:
    """IQL (section 3), in the reference order: (1) V towards the 0.7-expectile of
    min Q_t(s, a), one Adam; (2) the actor by advantage-weighted regression with the
    new V, w = min(exp(3 (min Q_t - V)), 100), Gaussian N(tanh(mu(s)), sigma^2) with a
    state-independent log sigma clamped to [-5, 2], Adam at the cosine-decayed rate
    (1e6 updates); (3) critics on y = r + 0.99(1-d) V(s') (new V), MSEs summed, one
    Adam; (4) Polyak 0.005 on the target critics."""

    def __init__(self, adam_impl="default", seed=0):
        torch.manual_seed(seed)
        self.gamma, self.tau, self.expectile, self.beta = 0.99, 0.005, 0.7, 3.0
        self.lr, self.decay_updates, self.t = 3e-4, 1_000_000, 0
        self.actor = nn.Sequential(*_relu_trunk(B_S, 256, 2), nn.Linear(256, B_A))
        self.log_std = nn.Parameter(torch.zeros(B_A))
        self.value = nn.Sequential(*_relu_trunk(B_S, 256, 2), nn.Linear(256, 1))
        self.q1, self.q2 = make_critic(B_S, B_A), make_critic(B_S, B_A)
        self.q1_t, self.q2_t = make_critic(B_S, B_A), make_critic(B_S, B_A)
        self.q1_t.load_state_dict(self.q1.state_dict())
        self.q2_t.load_state_dict(self.q2.state_dict())
        for p in list(self.q1_t.parameters()) + list(self.q2_t.parameters()):
            p.requires_grad_(False)
        self.critic_params = list(self.q1.parameters()) + list(self.q2.parameters())
        self.target_params = list(self.q1_t.parameters()) + list(self.q2_t.parameters())
        self.value_opt = make_adam(self.value.parameters(), 3e-4, adam_impl)
        self.actor_opt = make_adam(list(self.actor.parameters()) + [self.log_std], self.lr,
                                   adam_impl)
        self.critic_opt = make_adam(self.critic_params, 3e-4, adam_impl)
        self.obs, self.act, self.rew, self.done, self.next_obs = fixed_batch(seed)
        self.obs_act = torch.cat([self.obs, self.act], dim=-1)

    def step(self):
        with torch.no_grad():
            q_t = torch.min(self.q1_t(self.obs_act), self.q2_t(self.obs_act))
        # (1) value
        u = q_t - self.value(self.obs)
        value_loss = ((self.expectile - (u < 0).to(DTYPE)).abs() * u.pow(2)).mean()
        self.value_opt.zero_grad(set_to_none=True)
        value_loss.backward()
        self.value_opt.step()
        # (2) actor, with the new V
        with torch.no_grad():
            w = torch.exp(self.beta * (q_t - self.value(self.obs))).clamp(max=100.0)
        mean = torch.tanh(self.actor(self.obs))
        log_std = self.log_std.clamp(-5.0, 2.0)
        z = (self.act - mean) * torch.exp(-log_std)
        logp = (-0.5 * z.pow(2) - log_std - HALF_LOG_2PI).sum(-1, keepdim=True)
        actor_loss = -(w * logp).mean()
        frac = min(self.t, self.decay_updates) / self.decay_updates
        self.actor_opt.param_groups[0]["lr"] = self.lr * 0.5 * (1.0 + math.cos(math.pi * frac))
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        # (3) critics on the new V(s')
        with torch.no_grad():
            y = self.rew + self.gamma * (1.0 - self.done) * self.value(self.next_obs)
        critic_loss = F.mse_loss(self.q1(self.obs_act), y) + F.mse_loss(self.q2(self.obs_act), y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        # (4) Polyak
        polyak_(self.target_params, self.critic_params, self.tau)
        self.t += 1
        return None


class ConservativeSacWorkload(SacWorkload):
    """CQL(H) with importance sampling (section 4) and COMBO (section 5) in the
    shipped order: (a) y = r + 0.99(1-d) min Q_t(s', a'), no entropy term; (b) for
    each push-down state s (all rows, or COMBO's model rows) 3N candidates at s:
    N uniform (minus log 0.5^|A|), N from pi(.|s), N from pi(.|s') (minus their
    detached log-probs; one actor pass per state set, the head sampled N times);
    per critic L_TD + w (mean_s logsumexp(candidates) - mean_real Q(s, a)), one
    Adam over both; then (c)-(e) as sac_update."""

    def __init__(self, adam_impl="default", seed=0, layers=2, n_real=256,
                 push_down="all", weight=5.0, samples=10):
        super().__init__(adam_impl, "freeze", "foreach", seed, layers=layers)
        self.n_real, self.push_down = n_real, push_down
        self.weight, self.samples = weight, samples

    def _candidates(self):
        """The push-down rows' (s, candidate) inputs [m*3N, S+A] and log-densities [m, 3N]."""
        b, n = self.obs.shape[0], self.samples
        lo = self.n_real if self.push_down == "model" and self.n_real < b else 0
        s, s2 = self.obs[lo:], self.next_obs[lo:]
        m = b - lo
        uniform = torch.rand(m, n, B_A) * 2.0 - 1.0
        a_here, logp_here = self.actor.sample_n(s, n)
        a_next, logp_next = self.actor.sample_n(s2, n)
        cand = torch.cat([uniform, a_here, a_next], dim=1)
        log_w = torch.cat([torch.full((m, n), -B_A * LOG2), logp_here, logp_next], dim=1)
        sa = torch.cat([s.unsqueeze(1).expand(m, 3 * n, B_S), cand], dim=-1)
        return sa.reshape(m * 3 * n, B_S + B_A), log_w

    def _conservative_critic_step(self, y):
        with torch.no_grad():
            cand_sa, log_w = self._candidates()
        up = self.n_real if self.n_real > 0 else self.obs.shape[0]
        loss = 0.0
        for q in (self.q1, self.q2):
            q_data = q(self.obs_act)
            q_cand = q(cand_sa).view(log_w.shape) - log_w
            diff = torch.logsumexp(q_cand, dim=1).mean() - q_data[:up].mean()
            loss = loss + F.mse_loss(q_data, y) + self.weight * diff
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return loss

    def _deterministic_backup(self, rew):
        with torch.no_grad():
            a2, _ = self.actor.sample(self.next_obs)
            sa2 = torch.cat([self.next_obs, a2], dim=-1)
            return rew + self.gamma * (1.0 - self.done) * torch.min(self.q1_t(sa2), self.q2_t(sa2))

    def step(self):
        alpha = self.log_alpha.detach().exp()
        y = self._deterministic_backup(self.rew)
        self._conservative_critic_step(y)
        self._actor_alpha_polyak(alpha)
        return None


class MobileWorkload(SacWorkload):
    """MOBILE (section 6): the penalty on the 244 model rows of a 256 batch (real
    ratio 0.05, 12 real rows): the 5 elites of a 4 x 200 swish ensemble (a 5-member
    `Ensemble`; the Rust side predicts only the elites of its 7) predict each row's
    next state, N = 10 samples s'_ij = mu_i + sigma_i eps each, a'_ij ~ pi(.|s'_ij),
    q_ij = min_k Q_t(s'_ij, a'_ij), u = Std_i(mean_j q_ij) (Bessel), r <- r - 1.0 u;
    then SAC without the entropy backup, target clamped at 0, alpha clamped to <= 1,
    critics' MSEs summed, one Adam."""

    def __init__(self, adam_impl="default", seed=0, elites=5, samples=10, beta=1.0):
        super().__init__(adam_impl, "freeze", "foreach", seed)
        self.ensemble = Ensemble(elites, B_S + B_A, 1 + B_S)
        for p in self.ensemble.parameters():
            p.requires_grad_(False)
        self.n_real = int(self.obs.shape[0] * 0.05)
        self.elites, self.samples, self.beta = elites, samples, beta
        self.log_alpha_max = 0.0

    def _penalised_rewards(self):
        e, n, lo = self.elites, self.samples, self.n_real
        m = self.obs.shape[0] - lo
        with torch.no_grad():
            x = self.obs_act[lo:].unsqueeze(0).expand(e, m, B_S + B_A)
            mu, lv = self.ensemble(x)
            mu, std = mu[..., 1:].unsqueeze(2), (0.5 * lv[..., 1:]).exp().unsqueeze(2)
            s2 = (mu + std * torch.randn(e, m, n, B_S)).reshape(e * m * n, B_S)
            a2, _ = self.actor.sample(s2)
            sa2 = torch.cat([s2, a2], dim=-1)
            q = torch.min(self.q1_t(sa2), self.q2_t(sa2)).view(e, m, n).mean(2)
            rew = self.rew.clone()
            rew[lo:] -= self.beta * q.std(0).unsqueeze(1)
        return rew

    def step(self):
        rew = self._penalised_rewards()
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            a2, _ = self.actor.sample(self.next_obs)
            sa2 = torch.cat([self.next_obs, a2], dim=-1)
            q_t = torch.min(self.q1_t(sa2), self.q2_t(sa2))
            y = (rew + self.gamma * (1.0 - self.done) * q_t).clamp(min=0.0)
        critic_loss = F.mse_loss(self.q1(self.obs_act), y) + F.mse_loss(self.q2(self.obs_act), y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self._actor_alpha_polyak(alpha)
        return None


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------
def build(name, args):
    if name == "sac_update":
        return SacWorkload(args.adam, args.sac_actor_critic_grads, args.polyak, args.seed)
    if name == "gru_bptt":
        return GruWorkload(args.adam, args.seed)
    if name == "ensemble_train":
        return EnsembleTrainWorkload(args.adam, args.seed)
    if name == "ensemble_infer":
        return EnsembleInferWorkload(args.seed)
    if name == "ensemble20_infer":
        return EnsembleInferWorkload(args.seed, members=20, inp=14, out=12, rows=50_000)
    if name == "ensemble20_epoch":
        return EnsembleEpochWorkload(args.adam, args.seed)
    if name == "context_sac_update":
        return ContextSacUpdateWorkload(args.seed)
    if name == "td3bc_update":
        return Td3BcWorkload(args.adam, args.seed)
    if name == "iql_update":
        return IqlWorkload(args.adam, args.seed)
    if name == "cql_update":
        return ConservativeSacWorkload(args.adam, args.seed)
    if name == "combo_update":
        return ConservativeSacWorkload(args.adam, args.seed, layers=3, n_real=128,
                                       push_down="model")
    if name == "mobile_update":
        return MobileWorkload(args.adam, args.seed)
    raise ValueError(name)


def _system_busy_seconds():
    """Busy CPU seconds of the whole machine (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()[1:]
        vals = [int(v) for v in fields[:8]]
        busy = sum(vals) - vals[3] - vals[4]  # minus idle, iowait
        return busy / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


class ForeignLoad:
    """Measures how many CPU cores *other* processes kept busy while timing
    (system busy time minus this process's own CPU time, per wall second).
    Anything well above ~0.05 means the numbers are contaminated."""

    def __enter__(self):
        self.sys0 = _system_busy_seconds()
        t = os.times()
        self.own0 = t.user + t.system
        self.wall0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        sys1 = _system_busy_seconds()
        t = os.times()
        wall = time.perf_counter() - self.wall0
        if self.sys0 is None or sys1 is None or wall <= 0:
            self.cores = None
        else:
            own = t.user + t.system - self.own0
            self.cores = max(0.0, (sys1 - self.sys0 - own) / wall)
        return False


def time_workload(wl, steps, warmup):
    for _ in range(warmup):
        wl.step()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        wl.step()
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def selfcheck(args):
    """Train workloads 1-3 for N steps; print first/last losses (mean of the
    first and last 10 steps) and fail if they did not decrease."""
    n = args.selfcheck_steps
    ok = True
    checks = [
        ("sac_update", "critic_loss"),
        ("sac_update", "actor_loss"),
        ("gru_bptt", "loss"),
        ("ensemble_train", "loss"),
    ]
    histories = {}
    for name in ["sac_update", "gru_bptt", "ensemble_train"]:
        wl = build(name, args)
        wl._want_losses = True
        histories[name] = [wl.step() for _ in range(n)]
    k = min(10, max(1, n // 10))
    for name, key in checks:
        vals = [h[key] for h in histories[name]]
        first = sum(vals[:k]) / k
        last = sum(vals[-k:]) / k
        good = last < first and all(math.isfinite(v) for v in vals)
        ok &= good
        print(f"selfcheck {name:15s} {key:12s} step0={vals[0]:+.5f} "
              f"first{k}={first:+.5f} last{k}={last:+.5f} "
              f"final={vals[-1]:+.5f} {'OK' if good else 'FAIL'}")
    alphas = [h["alpha"] for h in histories["sac_update"]]
    print(f"selfcheck sac_update      alpha        start={alphas[0]:.5f} end={alphas[-1]:.5f}")
    print("selfcheck", "PASSED" if ok else "FAILED", f"({n} steps each)")
    return 0 if ok else 1


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--steps", type=int, default=None,
                   help="timed steps per workload (default: per workload, see DEFAULT_STEPS)")
    p.add_argument("--warmup", type=int, default=None,
                   help="warm-up steps per workload (default: per workload)")
    p.add_argument("--only", action="append", choices=ALL_WORKLOADS, default=None,
                   help="run only this workload (repeatable); the ensemble20_* "
                        "workloads run only when named here")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.add_argument("--selfcheck", action="store_true",
                   help="train workloads 1-3 and check that the loss decreases")
    p.add_argument("--selfcheck-steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--adam", choices=["default", "foreach", "fused"], default="default",
                   help="Adam implementation (default: torch's choice, the per-tensor "
                        "loop on CPU)")
    p.add_argument("--sac-actor-critic-grads", choices=["freeze", "zero"], default="freeze",
                   help="how the actor pass avoids critic grads (default freeze)")
    p.add_argument("--polyak", choices=["foreach", "loop"], default="foreach",
                   help="Polyak update implementation (default foreach)")
    p.add_argument("--epoch-steps", type=int, default=None,
                   help="ensemble20_epoch: timed steps to extrapolate from "
                        "(default 100; 0 = one full epoch of 782 steps)")
    p.add_argument("--epoch-updates", type=int, default=50,
                   help="maple_updates: timed updates (extrapolated to 1,000)")
    p.add_argument("--epoch-warmup", type=int, default=3,
                   help="maple_updates: untimed updates before them")
    p.add_argument("--rollout-rows", type=int, default=50_000,
                   help="maple_rollout: rollout starts")
    p.add_argument("--transitions", type=int, default=200_000,
                   help="maple_*: transitions of the synthetic Hopper dataset")
    args = p.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    torch.set_default_dtype(DTYPE)

    if args.selfcheck:
        return selfcheck(args)

    names = args.only if args.only else list(MAIN_WORKLOADS)
    result = {}
    min_ms = {}
    foreign = {}
    info = {}
    for name in names:
        steps, warmup = DEFAULT_STEPS[name]
        if args.steps is not None:
            steps = args.steps
        if args.warmup is not None:
            warmup = args.warmup
        if name in MAPLE_WORKLOADS:
            phases, fl = run_maple(name, args)
            result.update(phases)
            foreign.update(fl)
            continue
        wl = build(name, args)
        if name == "ensemble20_epoch":
            spe = wl.steps_per_epoch
            if args.epoch_steps is not None:
                steps = spe if args.epoch_steps == 0 else args.epoch_steps
            t0 = time.perf_counter()
            wl._new_epoch()  # per-epoch cost: one permutation per member
            perm_s = time.perf_counter() - t0
            with ForeignLoad() as fl:
                times = time_workload(wl, steps, warmup)
            extrapolated = len(times) != spe
            if extrapolated:
                epoch_s = sum(times) / 1e3 * spe / len(times) + perm_s
            else:
                # a full epoch's worth of steps; because of the warm-up it
                # crosses an epoch boundary and so includes one permutation
                epoch_s = sum(times) / 1e3
            result["ensemble20_epoch_s_per_epoch"] = round(epoch_s, 4)
            info[name] = {"steps_per_epoch": spe, "timed_steps": len(times),
                          "extrapolated": extrapolated,
                          "permutation_s": round(perm_s, 4)}
            if not args.json:
                how = (f"EXTRAPOLATED from {len(times)} of {spe} steps: mean step x {spe}"
                       f" + one permutation {perm_s:.3f} s"
                       if extrapolated else f"measured over a full epoch of {spe} steps")
                print(f"{name:18s} {epoch_s:10.3f} s/epoch  ({how})")
        else:
            with ForeignLoad() as fl:
                times = time_workload(wl, steps, warmup)
        foreign[name] = None if fl.cores is None else round(fl.cores, 3)
        med = statistics.median(times)
        result[name] = round(med, 4)
        min_ms[name] = round(min(times), 4)
        if not args.json:
            unit = "ms/step" if name != "ensemble20_epoch" else "ms/train step"
            fstr = "n/a" if foreign[name] is None else f"{foreign[name]:.2f}"
            print(f"{name:18s} median {med:10.3f} {unit}   min {min(times):10.3f}   "
                  f"(steps {steps}, warmup {warmup}, other-process load {fstr} cores)",
                  flush=True)
        del wl

    result["torch_version"] = torch.__version__
    result["threads"] = args.threads
    result["min_ms"] = min_ms
    result["foreign_load_cores"] = foreign
    if info:
        result["info"] = info
    if args.json:
        print(json.dumps(result))
    else:
        print(f"torch {torch.__version__}, threads {args.threads} "
              f"(interop 1), python {platform.python_version()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

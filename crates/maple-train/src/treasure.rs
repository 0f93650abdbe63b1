//! Appendix B: PPO on Treasure Explorer, the adaptable (GRU) policy against the conservative
//! (MLP, penalised) policy, with the exact references and Theorem 1.
//!
//! The loop per policy and seed ([`train_policy`]), in the paper's order:
//! 1. collect `episodes_per_iter` whole episodes with the current stochastic policy, the
//!    dynamics drawn uniformly at each reset (App. B.2; docs/REFERENCES.md R1.3); the conservative policy's environment adds
//!    `conservative_penalty` to every move up ("large penalties when the agent reaches the
//!    inaccessible space");
//! 2. GAE advantages per episode (rewards × `reward_scale`);
//! 3. [`maple_agents::ppo::update`] (epochs × minibatches of whole episodes, full BPTT);
//! 4. every `eval_every` iterations, the exact expected return of the sampling policy,
//!    averaged uniformly over the three dynamics, *without* penalty (Figure 3).
//!
//! [`run`] trains every (seed, policy) pair in parallel with rayon, then evaluates the greedy
//! trajectories (Figures 4, 5), the match with probe-reduce and Theorem 1 per dynamics.
//!
//! Seed split: the run seed `s` gives `root = Rng::new(cfg.seed).fork(s)`; the adaptable policy
//! uses `root.fork(0)`, the conservative `root.fork(1)`; inside each, `fork(0)` initialises the
//! networks, `fork(1)` draws dynamics and actions, `fork(2)` shuffles minibatches.

pub mod eval;
pub mod exact;
pub mod theorem;

use crate::TrainError;
use eval::{Trajectory, expected_return, greedy_trajectory};
use maple_agents::ppo::{self, EpisodeBatch, PpoConfig, UpdateStats};
use maple_agents::{ActorCritic, ActorCriticConfig, Arch};
use maple_core::Rng;
use maple_env::treasure::{
    Dynamics, DynamicsDraw, Move, N_ACTIONS, OBS_DIM, TreasureConfig, TreasureExplorer,
};
use maple_env::{Action, Env};
use maple_nn::Adam;
use rayon::prelude::*;
use theorem::{Theorem1, theorem1};

/// Which of the two learned policies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PolicyKind {
    /// GRU context extractor + MLP, trained on the uniform mixture of dynamics.
    Adaptable,
    /// MLP, trained on the same mixture with a penalty for going up.
    Conservative,
}

impl PolicyKind {
    /// `"adaptable"` / `"conservative"`.
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Adaptable => "adaptable",
            PolicyKind::Conservative => "conservative",
        }
    }
}

/// The whole experiment's configuration (written into `results.json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TreasureRunConfig {
    /// The environment's rewards and horizon (defaults: App. B.1, ghost −1; docs/REFERENCES.md R1.2).
    pub env: TreasureConfig,
    /// PPO hyper-parameters (see [`PpoConfig`] for each default).
    pub ppo: PpoConfig,
    /// The adaptable policy's networks. Default: GRU with 32 hidden units for the actor and
    /// another for the critic, then `[64, 64]` tanh MLPs on `[obs, h]`.
    pub adaptable: ActorCriticConfig,
    /// The conservative policy's networks. Default: `[64, 64]` tanh MLPs on `obs`.
    pub conservative: ActorCriticConfig,
    /// Added to the reward of every move up while training the conservative policy. Default 20:
    /// it must exceed `treasure − apple = 9` for right to be better in every dynamics.
    pub conservative_penalty: f64,
    /// PPO iterations per policy and seed. Default 300.
    pub iterations: usize,
    /// Episodes collected per iteration (each `horizon` steps). Default 64.
    pub episodes_per_iter: usize,
    /// Training rewards are multiplied by this (returns stay O(1) for the value loss and its
    /// clip). Default 0.1. Evaluation always uses the raw rewards.
    pub reward_scale: f32,
    /// Anneal the learning rate linearly to 0 over the run (CleanRL's `anneal_lr`). Default true.
    pub anneal_lr: bool,
    /// Evaluate the exact expected return every this many iterations. Default 5.
    pub eval_every: usize,
    /// Base seed of the run; seed `s` of the sweep forks stream `s` of it. Default 0.
    pub seed: u64,
    /// How the adaptable policy's training episodes draw their dynamics. Default uniform (App.
    /// B.2); App. B.3's variant favours the treasure dynamics
    /// ([`DynamicsDraw::TreasureFavoured`]). The conservative policy and every evaluation use
    /// the uniform draw.
    #[serde(default = "uniform_draw")]
    pub adaptable_draw: DynamicsDraw,
}

fn uniform_draw() -> DynamicsDraw {
    DynamicsDraw::Uniform
}

impl Default for TreasureRunConfig {
    fn default() -> Self {
        let base = ActorCriticConfig::new(OBS_DIM, N_ACTIONS);
        TreasureRunConfig {
            env: TreasureConfig::default(),
            ppo: PpoConfig::default(),
            adaptable: ActorCriticConfig { arch: Arch::Gru { hidden: 32 }, ..base.clone() },
            conservative: base,
            conservative_penalty: 20.0,
            iterations: 300,
            episodes_per_iter: 64,
            reward_scale: 0.1,
            anneal_lr: true,
            eval_every: 5,
            seed: 0,
            adaptable_draw: DynamicsDraw::Uniform,
        }
    }
}

impl TreasureRunConfig {
    /// Errors on any value that cannot work, naming the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        self.ppo.validate()?;
        self.adaptable.validate()?;
        self.conservative.validate()?;
        let err = |field, value: String, why| Err(TrainError::Config { field, value, why });
        if self.iterations == 0 {
            return err("treasure.iterations", "0".into(), "must be at least 1");
        }
        if let DynamicsDraw::TreasureFavoured { percent } = self.adaptable_draw
            && percent > 100
        {
            return err("treasure.adaptable_draw", percent.to_string(), "a percentage: 0 to 100");
        }
        if self.episodes_per_iter < self.ppo.minibatches {
            return err(
                "treasure.episodes_per_iter",
                self.episodes_per_iter.to_string(),
                "must be at least ppo.minibatches",
            );
        }
        if self.env.horizon == 0 || self.env.horizon > 16 {
            return err(
                "env.horizon",
                self.env.horizon.to_string(),
                "must be in 1..=16 (exact evaluation enumerates 2^horizon sequences)",
            );
        }
        if self.eval_every == 0 {
            return err("treasure.eval_every", "0".into(), "must be at least 1");
        }
        if self.adaptable.obs_dim != OBS_DIM || self.conservative.obs_dim != OBS_DIM {
            return err(
                "policy.obs_dim",
                format!("{}/{}", self.adaptable.obs_dim, self.conservative.obs_dim),
                "must be 9 (Treasure Explorer's observation)",
            );
        }
        if self.env.up_penalty != 0.0 {
            return err(
                "env.up_penalty",
                self.env.up_penalty.to_string(),
                "must be 0; the conservative policy's penalty is conservative_penalty",
            );
        }
        Ok(())
    }

    /// The networks of `kind`.
    pub fn policy(&self, kind: PolicyKind) -> &ActorCriticConfig {
        match kind {
            PolicyKind::Adaptable => &self.adaptable,
            PolicyKind::Conservative => &self.conservative,
        }
    }

    /// The training environment of `kind` (penalty for the conservative policy).
    pub fn train_env(&self, kind: PolicyKind) -> TreasureConfig {
        match kind {
            PolicyKind::Adaptable => self.env,
            PolicyKind::Conservative => {
                TreasureConfig { up_penalty: self.conservative_penalty, ..self.env }
            }
        }
    }
}

/// One point of a learning curve.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CurvePoint {
    /// Iterations done.
    pub iteration: usize,
    /// Environment steps collected so far.
    pub env_steps: usize,
    /// Exact expected return of the sampling policy, uniform over the dynamics, no penalty.
    pub expected_return: f64,
    /// Mean return of the episodes collected in this iteration (sampled; penalty included
    /// for the conservative policy).
    pub train_return: f64,
    /// PPO statistics of this iteration's update.
    pub stats: UpdateStats,
}

/// A trained policy and its learning curve.
#[derive(Clone, Debug)]
pub struct TrainedPolicy {
    /// Which policy.
    pub kind: PolicyKind,
    /// The networks after training.
    pub ac: ActorCritic,
    /// Learning curve (iteration 0 = before training, then every `eval_every`).
    pub curve: Vec<CurvePoint>,
}

/// The exact expected return uniform over the three dynamics.
pub fn mean_expected_return(ac: &ActorCritic, env: &TreasureConfig) -> f64 {
    Dynamics::ALL.iter().map(|&d| expected_return(ac, env, d)).sum::<f64>() / 3.0
}

/// Collects `n` whole episodes with the sampling policy, dynamics drawn by `draw`, with their
/// advantages and returns; and the mean undiscounted return.
fn collect(
    ac: &ActorCritic,
    env_cfg: &TreasureConfig,
    draw: DynamicsDraw,
    n: usize,
    reward_scale: f32,
    ppo_cfg: &PpoConfig,
    rng: &mut Rng,
) -> Result<(EpisodeBatch, f64), TrainError> {
    let (mut b, rewards, total) = roll_episodes(ac, env_cfg, draw, n, reward_scale, rng)?;
    fill_advantages(&mut b, &rewards, ppo_cfg)?;
    Ok((b, total / n as f64))
}

/// The episodes' steps (observations, actions, log-probabilities, values), the scaled rewards
/// `[n, H]` and the sum of the unscaled ones.
fn roll_episodes(
    ac: &ActorCritic,
    env_cfg: &TreasureConfig,
    draw: DynamicsDraw,
    n: usize,
    reward_scale: f32,
    rng: &mut Rng,
) -> Result<(EpisodeBatch, Vec<f32>, f64), TrainError> {
    let (h, o) = (env_cfg.horizon, OBS_DIM);
    let mut envs: Vec<TreasureExplorer> =
        (0..n).map(|_| TreasureExplorer::new(*env_cfg, draw)).collect();
    let mut obs: Vec<f32> = envs.iter_mut().flat_map(|e| e.reset(rng)).collect();
    let mut b = EpisodeBatch {
        batch: n,
        steps: h,
        obs: vec![0.0; n * h * o],
        actions: vec![0; n * h],
        mask: vec![1.0; n * h],
        logp: vec![0.0; n * h],
        values: vec![0.0; n * h],
        advantages: vec![0.0; n * h],
        returns: vec![0.0; n * h],
    };
    let mut rewards = vec![0.0f32; n * h];
    let mut total = 0.0f64;
    let mut state = ac.initial_state(n);
    let mut scratch = ac.act_scratch(n);
    for t in 0..h {
        ac.act(&obs, n, &mut state, &mut scratch);
        for (i, env) in envs.iter_mut().enumerate() {
            let r = i * h + t;
            let a = scratch.head.sample(i, rng);
            b.obs[r * o..(r + 1) * o].copy_from_slice(&obs[i * o..(i + 1) * o]);
            b.actions[r] = a;
            b.logp[r] = scratch.head.log_prob(i, a);
            b.values[r] = scratch.values()[i];
            let s = env.step(Action::Discrete(a))?;
            rewards[r] = s.reward as f32 * reward_scale;
            total += s.reward;
            obs[i * o..(i + 1) * o].copy_from_slice(&s.obs);
        }
    }
    Ok((b, rewards, total))
}

/// GAE per episode of `b` from its values and `rewards`.
fn fill_advantages(
    b: &mut EpisodeBatch,
    rewards: &[f32],
    ppo_cfg: &PpoConfig,
) -> Result<(), TrainError> {
    let (n, h) = (b.batch, b.steps);
    // GAE per episode: V' is the next step's value; the horizon's end is terminal.
    for i in 0..n {
        let rows = i * h..(i + 1) * h;
        let v = &b.values[rows.clone()];
        let next: Vec<f32> = (0..h).map(|t| if t + 1 < h { v[t + 1] } else { 0.0 }).collect();
        let term: Vec<bool> = (0..h).map(|t| t + 1 == h).collect();
        let (adv, ret) = ppo::gae(
            &rewards[rows.clone()],
            v,
            &next,
            &term,
            &vec![false; h],
            ppo_cfg.gamma,
            ppo_cfg.gae_lambda,
        )?;
        b.advantages[rows.clone()].copy_from_slice(&adv);
        b.returns[rows].copy_from_slice(&ret);
    }
    Ok(())
}

/// Trains one policy with PPO. `on_iteration` is called after every iteration (progress bars).
pub fn train_policy(
    cfg: &TreasureRunConfig,
    kind: PolicyKind,
    rng: &Rng,
    on_iteration: &(dyn Fn() + Sync),
) -> Result<TrainedPolicy, TrainError> {
    cfg.validate()?;
    let mut init_rng = rng.fork(0);
    let mut collect_rng = rng.fork(1);
    let mut shuffle_rng = rng.fork(2);
    let mut ac = ActorCritic::new(cfg.policy(kind).clone(), &mut init_rng)?;
    let mut opt = Adam::new(cfg.ppo.adam, ac.arena.len());
    let train_env = cfg.train_env(kind);
    let mut curve = vec![CurvePoint {
        iteration: 0,
        env_steps: 0,
        expected_return: mean_expected_return(&ac, &cfg.env),
        train_return: f64::NAN,
        stats: UpdateStats::default(),
    }];
    for it in 0..cfg.iterations {
        if cfg.anneal_lr {
            let frac = 1.0 - it as f32 / cfg.iterations as f32;
            opt.cfg.lr = cfg.ppo.adam.lr * frac;
        }
        let draw = match kind {
            PolicyKind::Adaptable => cfg.adaptable_draw,
            PolicyKind::Conservative => DynamicsDraw::Uniform,
        };
        let (batch, train_return) = collect(
            &ac,
            &train_env,
            draw,
            cfg.episodes_per_iter,
            cfg.reward_scale,
            &cfg.ppo,
            &mut collect_rng,
        )?;
        let stats = ppo::update(&mut ac, &mut opt, &batch, &cfg.ppo, &mut shuffle_rng)?;
        let done = it + 1;
        if done % cfg.eval_every == 0 || done == cfg.iterations {
            curve.push(CurvePoint {
                iteration: done,
                env_steps: done * cfg.episodes_per_iter * cfg.env.horizon,
                expected_return: mean_expected_return(&ac, &cfg.env),
                train_return,
                stats,
            });
        }
        on_iteration();
    }
    Ok(TrainedPolicy { kind, ac, curve })
}

/// A learned policy evaluated after training.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PolicyEval {
    /// Which policy.
    pub kind: PolicyKind,
    /// Learning curve.
    pub curve: Vec<CurvePoint>,
    /// Greedy trajectory in ghost, nothing, treasure.
    pub greedy: [Trajectory; 3],
    /// Uniform mean of the greedy returns.
    pub greedy_mean_return: f64,
    /// Exact expected return of the sampling policy per dynamics.
    pub expected_by_dynamics: [f64; 3],
    /// Their uniform mean.
    pub expected_mean_return: f64,
    /// Greedy actions equal probe-reduce's in all three dynamics.
    pub matches_probe_reduce: bool,
    /// Greedy actions are all "right" in all three dynamics.
    pub always_right: bool,
}

impl PolicyEval {
    /// Evaluates a trained policy on `env` (no penalty).
    pub fn of(t: &TrainedPolicy, env: &TreasureConfig) -> Self {
        let greedy = Dynamics::ALL.map(|d| greedy_trajectory(&t.ac, env, d));
        let expected = Dynamics::ALL.map(|d| expected_return(&t.ac, env, d));
        let matches = Dynamics::ALL
            .iter()
            .zip(&greedy)
            .all(|(&d, g)| g.moves() == exact::probe_reduce_actions(env, d));
        let always_right = greedy.iter().all(|g| g.moves().iter().all(|&m| m == Move::Right));
        PolicyEval {
            kind: t.kind,
            curve: t.curve.clone(),
            greedy_mean_return: greedy.iter().map(|g| g.total).sum::<f64>() / 3.0,
            greedy,
            expected_mean_return: expected.iter().sum::<f64>() / 3.0,
            expected_by_dynamics: expected,
            matches_probe_reduce: matches,
            always_right,
        }
    }
}

/// Both policies of one seed and Theorem 1 for them.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SeedResult {
    /// The sweep seed.
    pub seed: u64,
    /// The adaptable policy.
    pub adaptable: PolicyEval,
    /// The conservative policy.
    pub conservative: PolicyEval,
    /// Theorem 1 in ghost, nothing, treasure for this seed's pair (greedy, γ = 1).
    pub theorem1: [Theorem1; 3],
}

/// Aggregates over seeds.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Mean over seeds of the adaptable policy's greedy return (uniform over dynamics).
    pub adaptable_greedy_mean: f64,
    /// Standard error of the same.
    pub adaptable_greedy_se: f64,
    /// Mean over seeds of the adaptable policy's exact expected return (sampling policy).
    pub adaptable_expected_mean: f64,
    /// Mean over seeds of the conservative policy's greedy return.
    pub conservative_greedy_mean: f64,
    /// Mean over seeds of the conservative policy's exact expected return.
    pub conservative_expected_mean: f64,
    /// Per dynamics (ghost, nothing, treasure): mean greedy return of the adaptable policy.
    pub adaptable_by_dynamics: [f64; 3],
    /// Per dynamics: mean greedy return of the conservative policy.
    pub conservative_by_dynamics: [f64; 3],
    /// `|adaptable_greedy_mean − probe_reduce| / probe_reduce`.
    pub relative_gap_to_probe_reduce: f64,
    /// Seeds whose adaptable greedy trajectories equal probe-reduce in all three dynamics.
    pub seeds_matching_probe_reduce: usize,
    /// Seeds whose conservative policy always goes right.
    pub seeds_conservative_always_right: usize,
    /// Per dynamics: Theorem 1 holds for every seed.
    pub theorem1_holds_all_seeds: [bool; 3],
    /// Per dynamics: the mean over seeds of each term.
    pub theorem1_mean: [Theorem1Mean; 3],
    /// Theorem 1 for the exact probe-reduce vs always-right references.
    pub theorem1_reference: [Theorem1; 3],
}

/// Theorem 1's terms averaged over seeds.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Theorem1Mean {
    /// The target dynamics.
    pub dynamics: String,
    /// Mean J_ρ(π_a).
    pub j_adaptable: f64,
    /// Mean J_ρ(π_c).
    pub j_conservative: f64,
    /// Mean Δ_c.
    pub delta_c: f64,
    /// Mean Δ_p.
    pub delta_p: f64,
    /// Largest N_m over seeds.
    pub n_m_max: i64,
    /// Mean γ^{N_m+1}·J_ρΔ(π*).
    pub discounted_j_rho_delta: f64,
    /// Mean lhs.
    pub lhs: f64,
    /// Mean rhs.
    pub rhs: f64,
    /// Smallest slack over seeds.
    pub min_slack: f64,
}

/// Everything a run produces.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TreasureResults {
    /// The resolved configuration.
    pub config: TreasureRunConfig,
    /// The sweep seeds.
    pub seeds: Vec<u64>,
    /// Exact references for `config.env`.
    pub references: exact::References,
    /// Per seed.
    pub per_seed: Vec<SeedResult>,
    /// Aggregates.
    pub summary: Summary,
}

/// The mean and its standard error ([`maple_core::stats::mean_se`]).
fn mean(xs: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = xs.collect();
    maple_core::stats::mean_se(&v)
}

/// Trains both policies for every seed in `seeds` (in parallel on rayon's pool), evaluates
/// them and computes Theorem 1. `on_iteration` is called once per PPO iteration of any job.
pub fn run(
    cfg: &TreasureRunConfig,
    seeds: &[u64],
    on_iteration: &(dyn Fn() + Sync),
) -> Result<TreasureResults, TrainError> {
    cfg.validate()?;
    let root = Rng::new(cfg.seed);
    let jobs: Vec<(u64, PolicyKind)> = seeds
        .iter()
        .flat_map(|&s| [(s, PolicyKind::Adaptable), (s, PolicyKind::Conservative)])
        .collect();
    let trained: Vec<TrainedPolicy> = jobs
        .par_iter()
        .map(|&(s, kind)| {
            let stream = match kind {
                PolicyKind::Adaptable => 0,
                PolicyKind::Conservative => 1,
            };
            train_policy(cfg, kind, &root.fork(s).fork(stream), on_iteration)
        })
        .collect::<Result<_, _>>()?;
    let env = cfg.env;
    let per_seed: Vec<SeedResult> = seeds
        .iter()
        .zip(trained.chunks(2))
        .map(|(&seed, pair)| {
            let a = PolicyEval::of(&pair[0], &env);
            let c = PolicyEval::of(&pair[1], &env);
            let th = [0, 1, 2]
                .map(|i| theorem1(&env, Dynamics::ALL[i], &a.greedy[i], &c.greedy[i], 1.0));
            SeedResult { seed, adaptable: a, conservative: c, theorem1: th }
        })
        .collect();
    let references = exact::References::compute(&env);
    let summary = summarise(&env, &references, &per_seed);
    Ok(TreasureResults {
        config: cfg.clone(),
        seeds: seeds.to_vec(),
        references,
        per_seed,
        summary,
    })
}

fn summarise(env: &TreasureConfig, refs: &exact::References, per_seed: &[SeedResult]) -> Summary {
    let (ag, ag_se) = mean(per_seed.iter().map(|s| s.adaptable.greedy_mean_return));
    let by = |f: &dyn Fn(&SeedResult) -> &PolicyEval| {
        [0, 1, 2].map(|i| mean(per_seed.iter().map(|s| f(s).greedy[i].total)).0)
    };
    let theorem1_mean = [0, 1, 2].map(|i| {
        let ts: Vec<&Theorem1> = per_seed.iter().map(|s| &s.theorem1[i]).collect();
        let m = |f: &dyn Fn(&Theorem1) -> f64| mean(ts.iter().map(|t| f(t))).0;
        Theorem1Mean {
            dynamics: Dynamics::ALL[i].name().to_string(),
            j_adaptable: m(&|t| t.j_adaptable),
            j_conservative: m(&|t| t.j_conservative),
            delta_c: m(&|t| t.delta_c),
            delta_p: m(&|t| t.delta_p),
            n_m_max: ts.iter().map(|t| t.n_m).max().unwrap_or(-1),
            discounted_j_rho_delta: m(&|t| t.discounted_j_rho_delta),
            lhs: m(&|t| t.lhs),
            rhs: m(&|t| t.rhs),
            min_slack: ts.iter().map(|t| t.slack).fold(f64::INFINITY, f64::min),
        }
    });
    let pr = refs.probe_reduce.mean;
    let reference = [0, 1, 2].map(|i| {
        let d = Dynamics::ALL[i];
        let a = Trajectory::of(env, d, &exact::probe_reduce_actions(env, d));
        let c = Trajectory::of(env, d, &exact::conservative_actions(env));
        theorem1(env, d, &a, &c, 1.0)
    });
    Summary {
        adaptable_greedy_mean: ag,
        adaptable_greedy_se: ag_se,
        adaptable_expected_mean: mean(per_seed.iter().map(|s| s.adaptable.expected_mean_return)).0,
        conservative_greedy_mean: mean(per_seed.iter().map(|s| s.conservative.greedy_mean_return))
            .0,
        conservative_expected_mean: mean(
            per_seed.iter().map(|s| s.conservative.expected_mean_return),
        )
        .0,
        adaptable_by_dynamics: by(&|s| &s.adaptable),
        conservative_by_dynamics: by(&|s| &s.conservative),
        relative_gap_to_probe_reduce: if pr != 0.0 { (ag - pr).abs() / pr.abs() } else { f64::NAN },
        seeds_matching_probe_reduce: per_seed
            .iter()
            .filter(|s| s.adaptable.matches_probe_reduce)
            .count(),
        seeds_conservative_always_right: per_seed
            .iter()
            .filter(|s| s.conservative.always_right)
            .count(),
        theorem1_holds_all_seeds: [0, 1, 2].map(|i| per_seed.iter().all(|s| s.theorem1[i].holds)),
        theorem1_mean,
        theorem1_reference: reference,
    }
}

#[cfg(test)]
mod tests;

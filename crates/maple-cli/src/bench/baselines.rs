//! The offline baselines' update workloads at `sac_update`'s shapes (obs 17, act 6, batch 256 on
//! a fixed random batch), each running the shipped update: TD3+BC ([`Td3Bc::update`]), IQL
//! ([`Iql::update`]), CQL and COMBO ([`Sac::update_mixed`] with the conservative term) and
//! MOBILE (the shipped [`BellmanPenalty`] on the model rows, then [`Sac::update_mixed`]).
//! `bench/pytorch_reference.py` runs the same steps in PyTorch under the same names.

use maple_agents::iql::{Iql, IqlConfig};
use maple_agents::sac::{Batch, ConservativeConfig, ConservativeStates, Sac, SacConfig};
use maple_agents::td3bc::{ObsNormalizer, Td3Bc, Td3BcConfig};
use maple_core::Rng;
use maple_dynamics::{DynamicsConfig, Ensemble};
use maple_train::algos::mobile::BellmanPenalty;

use super::{Workload, random_batch};

/// `sac_update`'s observation and action dimensions and batch rows.
const OBS: usize = 17;
const ACT: usize = 6;
const ROWS: usize = 256;

/// The SAC settings every SAC-based baseline here starts from: `sac_update`'s (log σ clamped to
/// [−5, 2] as in `bench/pytorch_reference.py`) without the entropy in the backup (CQL, COMBO
/// and MOBILE alike: baselines.md §4–§6).
fn deterministic_backup_sac() -> SacConfig {
    let mut cfg = SacConfig::new(OBS, ACT);
    cfg.log_std_min = -5.0;
    cfg.backup_entropy = false;
    cfg
}

// ---------------------------------------------------------------------------------------------
// TD3+BC (baselines.md §2).

/// One `policy_freq` cycle of the shipped TD3+BC: two [`Td3Bc::update`] calls on the same batch,
/// the first critics only, the second critics, actor and all three targets (policy_freq 2). The
/// time reported is per cycle, i.e. per two updates.
pub struct Td3BcUpdate {
    agent: Td3Bc,
    batch: Batch,
    rng: Rng,
}

impl Td3BcUpdate {
    /// The reference config ([256, 256], policy_freq 2, α 2.5) with the state normaliser of the
    /// batch's own observations (ε 1e-3, as TD3+BC normalises over the dataset).
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let batch = random_batch(&mut rng, ROWS, OBS, ACT);
        let norm = ObsNormalizer::from_observations(&batch.obs, OBS, 1e-3);
        let agent = Td3Bc::new(Td3BcConfig::new(OBS, ACT), norm, &mut rng)
            .expect("the reference TD3+BC config is valid");
        Td3BcUpdate { agent, batch, rng }
    }
}

impl Workload for Td3BcUpdate {
    fn name(&self) -> &'static str {
        "td3bc_update"
    }

    fn step(&mut self) -> f32 {
        let mut check = 0.0;
        for _ in 0..self.agent.config().policy_freq {
            let m = self.agent.update(&self.batch, &mut self.rng);
            check += m.critic_loss + m.actor_loss;
        }
        check
    }
}

// ---------------------------------------------------------------------------------------------
// IQL (baselines.md §3).

/// One shipped [`Iql::update`] (value, actor, critics, Polyak) at the reference config
/// (expectile 0.7, β 3, [256, 256], the actor's rate cosine-decayed).
pub struct IqlUpdate {
    agent: Iql,
    batch: Batch,
    rng: Rng,
}

impl IqlUpdate {
    /// Builds the agent and a fixed random batch.
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let batch = random_batch(&mut rng, ROWS, OBS, ACT);
        let agent = Iql::new(IqlConfig::new(OBS, ACT), &mut rng)
            .expect("the reference IQL config is valid");
        IqlUpdate { agent, batch, rng }
    }
}

impl Workload for IqlUpdate {
    fn name(&self) -> &'static str {
        "iql_update"
    }

    fn step(&mut self) -> f32 {
        let m = self.agent.update(&self.batch, &mut self.rng);
        m.value_loss + m.critic_loss
    }
}

// ---------------------------------------------------------------------------------------------
// CQL and COMBO (baselines.md §4, §5): SAC with the conservative critic term.

/// One shipped [`Sac::update_mixed`] with the conservative term: CQL (every row real, the
/// push-down over all 256 states) or COMBO (128 real rows, the push-down over the 128 model
/// rows, 3 × 256 networks). Either way N = 10, so 3N = 30 candidate actions per push-down
/// state through both critics, forward and backward.
pub struct ConservativeUpdate {
    name: &'static str,
    agent: Sac,
    batch: Batch,
    n_real: usize,
    rng: Rng,
}

impl ConservativeUpdate {
    /// CQL at JCQL's defaults (baselines.md §4): [256, 256], α_cql 5, N 10, T 1, no Lagrange.
    pub fn cql(seed: u64) -> Self {
        let mut cfg = deterministic_backup_sac();
        cfg.conservative = Some(ConservativeConfig::cql());
        Self::build("cql_update", cfg, ROWS, seed)
    }

    /// COMBO as KIT runs it (baselines.md §5): [256, 256, 256], β 5, N 10, the push-down over
    /// the model rows, real ratio 0.5.
    pub fn combo(seed: u64) -> Self {
        let mut cfg = deterministic_backup_sac();
        cfg.hidden = vec![256; 3];
        let cons = ConservativeConfig::combo(5.0);
        debug_assert_eq!(cons.states, ConservativeStates::Model);
        cfg.conservative = Some(cons);
        Self::build("combo_update", cfg, ROWS / 2, seed)
    }

    fn build(name: &'static str, cfg: SacConfig, n_real: usize, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let agent = Sac::new(cfg, &mut rng).expect("the bench's conservative SAC config is valid");
        let batch = random_batch(&mut rng, ROWS, OBS, ACT);
        ConservativeUpdate { name, agent, batch, n_real, rng }
    }
}

impl Workload for ConservativeUpdate {
    fn name(&self) -> &'static str {
        self.name
    }

    fn step(&mut self) -> f32 {
        let m = self.agent.update_mixed(&self.batch, self.n_real, &mut self.rng);
        m.qf1_loss + m.qf2_loss + m.cql_diff
    }
}

// ---------------------------------------------------------------------------------------------
// MOBILE (baselines.md §6).

/// One MOBILE update as the run driver does it: the batch's rewards restored (a fresh batch),
/// the shipped [`BellmanPenalty`] on its model rows (5 elites × N = 10 next states each, the
/// actor and both target critics on every one), then [`Sac::update_mixed`] with the target
/// clamped at 0, no entropy backup and α ≤ 1.
pub struct MobileUpdate {
    agent: Sac,
    ensemble: Ensemble,
    penalty: BellmanPenalty,
    batch: Batch,
    rew: Vec<f32>,
    n_real: usize,
    rng: Rng,
}

impl MobileUpdate {
    /// MOB's defaults: [256, 256], real ratio 0.05 (12 real rows of 256, as
    /// `maple_data::pools::real_rows` truncates), β 1, N 10; a 7-member 4 × 200 ensemble with
    /// 5 elites (S + A → 1 + S), initialised as the fit initialises it.
    pub fn new(seed: u64) -> Self {
        let mut cfg = deterministic_backup_sac();
        cfg.q_target_bounds = Some((0.0, f32::MAX));
        cfg.alpha_max = Some(1.0);
        let mut rng = Rng::new(seed);
        let agent = Sac::new(cfg, &mut rng).expect("the bench's MOBILE SAC config is valid");
        let dyn_cfg = DynamicsConfig { members: 7, elites: 5, seed, ..DynamicsConfig::default() };
        let ensemble = maple_dynamics::testing::initialised(&dyn_cfg, OBS, ACT)
            .expect("the bench's ensemble shape is valid");
        let penalty = BellmanPenalty::new(&agent, 1.0, 10, ensemble.elites().len(), ROWS);
        let batch = random_batch(&mut rng, ROWS, OBS, ACT);
        let rew = batch.rew.clone();
        let n_real = maple_data::pools::real_rows(ROWS, 0.05);
        MobileUpdate { agent, ensemble, penalty, batch, rew, n_real, rng }
    }
}

impl Workload for MobileUpdate {
    fn name(&self) -> &'static str {
        "mobile_update"
    }

    fn step(&mut self) -> f32 {
        self.batch.rew.copy_from_slice(&self.rew);
        let (agent, n_real) = (&self.agent, self.n_real);
        let u = self
            .penalty
            .apply(agent, &self.ensemble, &mut self.batch, n_real, &mut self.rng)
            .expect("the bench's batch fits the ensemble");
        let m = self.agent.update_mixed(&self.batch, n_real, &mut self.rng);
        m.qf1_loss + m.qf2_loss + u
    }
}

#[cfg(test)]
mod tests;

//! `iql` on the run driver: [`maple_agents::iql::Iql`] on the real transitions
//! ([`crate::algos::model_free::ModelFree`]), rewards scaled by `1000 / (R_max − R_min)` over
//! the data's trajectory returns and actions clipped to `±(1 − ε)` (IQLo `train_offline.py`,
//! `D4RLDataset`). Settings read from [`RunConfig`]: the schedule, `mlp_hidden`, `lr` (actor:
//! `actor_lr` when set, annealed over the run's updates with `actor_lr_cosine`), `batch_rows`,
//! and `[settings.iql]`.

use maple_agents::iql::{Iql, IqlConfig};
use maple_agents::sac::Batch;
use maple_core::Rng;
use maple_data::Trajectories;
use maple_env::Task;

use crate::algos::model_free::{BatchLearner, ModelFree, agent_files, real_buffer, required_table};
use crate::config::{IqlSettings, RunConfig};
use crate::error::RunError;
use crate::run::UpdateMeans;
use crate::run::metrics::{PartialMean, SuiteTerms};

/// The `[settings.iql]` table, or an error saying it is missing.
fn settings(cfg: &RunConfig) -> Result<&IqlSettings, RunError> {
    required_table(
        &cfg.baselines.iql,
        "iql",
        "iql needs its [settings.iql] table (config::resolve_loop adds the defaults)",
    )
}

/// IQL's agent settings for `task`.
pub fn agent_config(cfg: &RunConfig, task: Task) -> Result<IqlConfig, RunError> {
    let t = settings(cfg)?;
    let mut c = IqlConfig::new(task.obs_dim(), task.act_dim());
    c.hidden = cfg.sac.mlp_hidden.clone();
    c.batch_size = cfg.sac.batch_rows;
    (c.actor_lr, c.critic_lr, c.value_lr) = (cfg.sac.actor_rate(), cfg.sac.lr, cfg.sac.lr);
    (c.expectile, c.beta, c.max_weight) = (t.expectile, t.beta, t.max_weight);
    c.actor_lr_decay_updates = cfg.sac.actor_decay(&cfg.schedule);
    c.init = t.init.init();
    Ok(c)
}

/// `1000 / (R_max − R_min)` over the undiscounted returns of `traj`'s trajectories (1 when
/// they all have the same return).
pub fn reward_scale(traj: &Trajectories) -> f32 {
    let r = &traj.transitions.rewards;
    let returns: Vec<f64> =
        traj.ranges().map(|range| r[range].iter().map(|&x| x as f64).sum()).collect();
    let hi = returns.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo = returns.iter().copied().fold(f64::INFINITY, f64::min);
    if hi > lo { (1000.0 / (hi - lo)) as f32 } else { 1.0 }
}

/// The algorithm: the agent from `rng_init`, the real transitions with IQL's reward scale and
/// action clip.
pub fn build(
    cfg: &RunConfig,
    acfg: IqlConfig,
    traj: &Trajectories,
    rng_init: &mut Rng,
) -> Result<ModelFree<Iql>, RunError> {
    let t = settings(cfg)?;
    let (s, a) = (acfg.obs_dim, acfg.act_dim);
    let scale = if t.normalize_rewards { reward_scale(traj) } else { 1.0 };
    let clip = Some(1.0 - t.action_clip_eps);
    let real = real_buffer(&traj.transitions, (s, a), |r| r * scale, clip);
    let agent = Iql::new(acfg, rng_init)?;
    Ok(ModelFree::new(agent, real, cfg.sac.batch_rows))
}

impl BatchLearner for Iql {
    fn learn(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateMeans {
        let m = self.update(batch, rng);
        UpdateMeans {
            qf1_loss: m.critic_loss as f64,
            qf2_loss: m.critic_loss as f64,
            q1_mean: m.q_mean as f64,
            actor_loss: m.actor_loss as f64,
            terms: SuiteTerms {
                value_loss: PartialMean::of(m.value_loss as f64),
                v_mean: PartialMean::of(m.v_mean as f64),
                adv_weight_mean: PartialMean::of(m.weight_mean as f64),
                ..SuiteTerms::default()
            },
            ..UpdateMeans::default()
        }
    }

    agent_files!(Iql);
}

//! `td3bc` on the run driver: [`maple_agents::td3bc::Td3Bc`] on the real transitions
//! ([`crate::algos::model_free::ModelFree`]). Settings read from [`RunConfig`]: the schedule,
//! `mlp_hidden`, `lr` (actor: `actor_lr` when set), `batch_rows`, and `[settings.td3bc]`.

use maple_agents::sac::Batch;
use maple_agents::td3bc::{ObsNormalizer, Td3Bc, Td3BcConfig};
use maple_core::Rng;
use maple_data::Trajectories;
use maple_env::Task;

use crate::algos::model_free::{BatchLearner, ModelFree, agent_files, real_buffer, required_table};
use crate::config::{RunConfig, Td3BcSettings};
use crate::error::RunError;
use crate::run::UpdateMeans;
use crate::run::metrics::{PartialMean, SuiteTerms};

/// The `[settings.td3bc]` table, or an error saying it is missing.
fn settings(cfg: &RunConfig) -> Result<&Td3BcSettings, RunError> {
    required_table(
        &cfg.baselines.td3bc,
        "td3bc",
        "td3bc needs its [settings.td3bc] table (config::resolve_loop adds the defaults)",
    )
}

/// TD3+BC's agent settings for `task`.
pub fn agent_config(cfg: &RunConfig, task: Task) -> Result<Td3BcConfig, RunError> {
    let t = settings(cfg)?;
    let mut c = Td3BcConfig::new(task.obs_dim(), task.act_dim());
    c.hidden = cfg.sac.mlp_hidden.clone();
    c.batch_size = cfg.sac.batch_rows;
    (c.actor_lr, c.critic_lr) = (cfg.sac.actor_rate(), cfg.sac.lr);
    (c.alpha, c.policy_noise, c.noise_clip, c.policy_freq) =
        (t.alpha, t.policy_noise, t.noise_clip, t.policy_freq);
    Ok(c)
}

/// The algorithm: the agent from `rng_init`, its observation normaliser from the data (when
/// `normalize_states`), the real transitions as they are.
pub fn build(
    cfg: &RunConfig,
    acfg: Td3BcConfig,
    traj: &Trajectories,
    rng_init: &mut Rng,
) -> Result<ModelFree<Td3Bc>, RunError> {
    let (s, a) = (acfg.obs_dim, acfg.act_dim);
    let t = &traj.transitions;
    let normalizer = if settings(cfg)?.normalize_states {
        ObsNormalizer::from_observations(&t.observations, s, 1e-3)
    } else {
        ObsNormalizer::identity(s)
    };
    let agent = Td3Bc::new(acfg, normalizer, rng_init)?;
    Ok(ModelFree::new(agent, real_buffer(t, (s, a), |r| r, None), cfg.sac.batch_rows))
}

impl BatchLearner for Td3Bc {
    fn learn(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateMeans {
        let m = self.update(batch, rng);
        UpdateMeans {
            qf1_loss: m.critic_loss as f64,
            qf2_loss: m.critic_loss as f64,
            q1_mean: m.q1_mean as f64,
            actor_loss: m.actor_loss as f64,
            terms: if m.actor_updated {
                SuiteTerms {
                    bc_lambda: PartialMean::of(m.lambda as f64),
                    bc_loss: PartialMean::of(m.bc_loss as f64),
                    ..SuiteTerms::default()
                }
            } else {
                SuiteTerms::default()
            },
            ..UpdateMeans::default()
        }
    }

    agent_files!(Td3Bc);
}

//! The comparison suite's own settings and per-task tables: TD3+BC, IQL, CQL, COMBO and MOBILE
//! (facts and sources: docs/ALGORITHM.md, "Comparison suite"). Each algorithm's table is present
//! in [`RunConfig`] only for that algorithm (`[settings.td3bc]`, `[settings.iql]`,
//! `[settings.cql]` for CQL and COMBO, `[settings.mobile]`), so the run ids of the other
//! algorithms do not change; [`baseline_config`] is the layer [`crate::config::resolve_loop`]
//! applies after the preset.

use maple_agents::sac::ConservativeStates;
use maple_env::Task;
use serde::{Deserialize, Serialize};

use crate::config::{Algo, DatasetKind, RunConfig};
use crate::rollout::{ModelChoice, RewardClip};

/// The comparison algorithms' tables; each is `Some` only for its own algorithm.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BaselineSettings {
    /// TD3+BC's settings (`td3bc`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub td3bc: Option<Td3BcSettings>,
    /// IQL's settings (`iql`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iql: Option<IqlSettings>,
    /// The conservative term (`cql`, `combo`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cql: Option<CqlSettings>,
    /// MOBILE's penalty (`mobile`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mobile: Option<MobileSettings>,
}

/// TD3+BC's settings (TD3BC `main.py` argparse; the networks, learning rate and batch are
/// [`crate::config::SacSettings`]'s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Td3BcSettings {
    /// BC weight α in `λ = α / mean|Q|`. Reference: 2.5 on every task.
    pub alpha: f32,
    /// Std σ of the target policy smoothing noise. Reference: 0.2.
    pub policy_noise: f32,
    /// Clip c of that noise. Reference: 0.5.
    pub noise_clip: f32,
    /// Critic updates per actor update. Reference: 2.
    pub policy_freq: u32,
    /// Normalise observations by the data's mean and std (+1e-3). Reference: on.
    pub normalize_states: bool,
}

impl Default for Td3BcSettings {
    fn default() -> Self {
        Td3BcSettings {
            alpha: 2.5,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_freq: 2,
            normalize_states: true,
        }
    }
}

/// IQL's settings (IQLo `configs/mujoco_config.py`, `train_offline.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IqlSettings {
    /// Expectile τ of the value regression. Reference: 0.7 on the locomotion tasks.
    pub expectile: f32,
    /// Inverse temperature β of the advantage weights. Reference: 3.0.
    pub beta: f32,
    /// Clip of the weights `exp(β·A)`. Reference: 100.
    pub max_weight: f32,
    /// Scale rewards by `1000 / (R_max − R_min)` over the data's trajectory returns.
    /// Reference: on (locomotion).
    pub normalize_rewards: bool,
    /// Clip the data's actions to `±(1 − ε)`; ε. Reference: 1e-5.
    pub action_clip_eps: f32,
    /// The networks' initialiser. Reference: `orthogonal` (gain √2, zero biases; IQLo
    /// `common.py::default_init`); `torch_linear` is PyTorch's `nn.Linear` default (CORL). A
    /// table written before the setting reads as `torch_linear`, what it was trained with.
    #[serde(default = "IqlInit::before_the_setting")]
    pub init: IqlInit,
}

impl Default for IqlSettings {
    fn default() -> Self {
        IqlSettings {
            expectile: 0.7,
            beta: 3.0,
            max_weight: 100.0,
            normalize_rewards: true,
            action_clip_eps: 1e-5,
            init: IqlInit::Orthogonal,
        }
    }
}

/// IQL's network initialiser (`[settings.iql] init`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IqlInit {
    /// Orthogonal matrices with gain √2, zero biases (IQLo; [`maple_nn::Init::Orthogonal`]).
    Orthogonal,
    /// PyTorch's `nn.Linear` default ([`maple_nn::Init::TorchLinear`]; CORL).
    TorchLinear,
}

impl IqlInit {
    /// What a `[settings.iql]` table without `init` was trained with.
    fn before_the_setting() -> Self {
        IqlInit::TorchLinear
    }

    /// The initialiser of every network.
    pub fn init(self) -> maple_nn::Init {
        match self {
            IqlInit::Orthogonal => maple_agents::iql::REFERENCE_INIT,
            IqlInit::TorchLinear => maple_nn::Init::TorchLinear,
        }
    }
}

/// The conservative term of CQL(H) and COMBO (JCQL `get_default_config`; KIT `run_combo.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CqlSettings {
    /// Weight α_cql (CQL, JCQL: 5.0) or β (COMBO, per task: [`combo_row`]).
    pub weight: f32,
    /// Actions sampled per state and source (uniform, π(·|s), π(·|s′)). Reference: 10.
    pub samples: usize,
    /// Temperature T of the logsumexp. Reference: 1.0.
    pub temperature: f32,
    /// The Lagrangian variant: the weight α′·α_cql with α′ tuned towards `target_gap`. Default
    /// off (JCQL, CORL, KIT: a fixed weight).
    pub lagrange: bool,
    /// The Lagrangian variant's target gap τ. Reference: 5.0 (CQLo's script).
    pub target_gap: f32,
    /// The states the push-down term runs over: every row (CQL) or the model rows (COMBO).
    pub states: ConservativeStates,
}

impl CqlSettings {
    /// CQL's defaults (JCQL): weight 5, 10 samples, T = 1, no Lagrange (gap 5 when switched on),
    /// every row.
    pub fn cql() -> Self {
        CqlSettings {
            weight: 5.0,
            samples: 10,
            temperature: 1.0,
            lagrange: false,
            target_gap: 5.0,
            states: ConservativeStates::All,
        }
    }
}

/// MOBILE's penalty (MOB `configs/gym/*.py`, `policies/mobile.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MobileSettings {
    /// Penalty coefficient β (per task: [`mobile_row`]).
    pub beta: f32,
    /// Next states sampled per elite for each model row. Reference: 10.
    pub samples: usize,
    /// Tune the temperature (clamped to at most 1), or keep `alpha` fixed (MOB: fixed on
    /// hopper-medium and hopper-medium-replay).
    pub auto_alpha: bool,
    /// The initial (or fixed) temperature α. Reference: 1 when tuned (log α = 0), 0.2 fixed.
    pub alpha: f32,
}

/// COMBO's per-task rollout horizon `H` and weight β (KIT `run_combo.py` "suggested hypers";
/// f = 0.5 everywhere). KIT lists no random datasets; they take the medium row.
pub fn combo_row(task: Task, kind: DatasetKind) -> (usize, f32) {
    use DatasetKind::*;
    use Task::*;
    match (task, kind) {
        (HalfCheetah, Random | Medium | MediumReplay) => (5, 0.5),
        (HalfCheetah, MediumExpert) => (5, 5.0),
        (Hopper, Random | Medium | MediumExpert) => (5, 5.0),
        (Hopper, MediumReplay) => (5, 0.5),
        (Walker2d, Random | Medium | MediumExpert) => (1, 5.0),
        (Walker2d, MediumReplay) => (1, 0.5),
    }
}

/// MOBILE's per-task rollout horizon `H`, penalty β and fixed α (MOB `configs/gym/<task>.py`
/// at `4882dce`).
pub fn mobile_row(task: Task, kind: DatasetKind) -> (usize, f32, Option<f32>) {
    use DatasetKind::*;
    use Task::*;
    match (task, kind) {
        (HalfCheetah, Random) => (5, 0.5, None),
        (HalfCheetah, Medium) => (5, 0.5, None),
        (HalfCheetah, MediumReplay) => (5, 0.1, None),
        (HalfCheetah, MediumExpert) => (5, 1.0, None),
        (Hopper, Random) => (5, 5.0, None),
        (Hopper, Medium) => (5, 1.5, Some(0.2)),
        (Hopper, MediumReplay) => (5, 0.1, Some(0.2)),
        (Hopper, MediumExpert) => (5, 1.5, None),
        (Walker2d, Random) => (5, 2.0, None),
        (Walker2d, Medium) => (5, 0.5, None),
        (Walker2d, MediumReplay) => (1, 0.5, None),
        (Walker2d, MediumExpert) => (1, 1.5, None),
    }
}

/// The comparison algorithm `algo`'s settings on `base` (the schedule and evaluation are
/// kept): its table, its networks and learning rates, the target entropy `−|A|`, and for
/// COMBO and MOBILE the rollouts of KIT's trainer (`H` from the table, no reward penalty, no
/// clips, MOPO's termination functions, a random elite per sample and step, a buffer of five
/// epochs of rollouts). `kind` picks COMBO's and MOBILE's rows (`None` for the others).
/// Other algorithms get `base` unchanged.
pub fn baseline_config(
    algo: Algo,
    base: &RunConfig,
    task: Task,
    kind: Option<DatasetKind>,
) -> RunConfig {
    let mut c = base.clone();
    c.sac.target_entropy = -(task.act_dim() as f32);
    match (algo, kind) {
        (Algo::Td3Bc, _) => {
            c.sac.real_ratio = 1.0;
            c.baselines.td3bc = Some(Td3BcSettings::default());
        }
        (Algo::Iql, _) => {
            c.sac.real_ratio = 1.0;
            c.sac.actor_lr_cosine = true;
            c.baselines.iql = Some(IqlSettings::default());
        }
        (Algo::Cql, _) => {
            c.sac.real_ratio = 1.0;
            c.baselines.cql = Some(CqlSettings::cql());
        }
        (Algo::Combo, Some(kind)) => {
            let (horizon, beta) = combo_row(task, kind);
            with_kit_rollouts(&mut c, horizon);
            c.sac.mlp_hidden = vec![256, 256, 256];
            c.sac.real_ratio = 0.5;
            c.baselines.cql = Some(CqlSettings {
                weight: beta,
                states: ConservativeStates::Model,
                ..CqlSettings::cql()
            });
        }
        (Algo::Mobile, Some(kind)) => {
            let (horizon, beta, fixed_alpha) = mobile_row(task, kind);
            with_kit_rollouts(&mut c, horizon);
            c.sac.real_ratio = 0.05;
            c.baselines.mobile = Some(MobileSettings {
                beta,
                samples: 10,
                auto_alpha: fixed_alpha.is_none(),
                alpha: fixed_alpha.unwrap_or(1.0),
            });
        }
        _ => return base.clone(),
    }
    c
}

/// COMBO's and MOBILE's rollouts and learning rates (KIT `mb_policy_trainer.py`, `run_*.py`):
/// `horizon` steps, λ = 0, no clips, MOPO's termination functions, a random elite per sample
/// and step, a model buffer of five epochs' rollouts; actor lr 1e-4 annealed to 0, α lr 1e-4.
fn with_kit_rollouts(c: &mut RunConfig, horizon: usize) {
    let m = &mut c.model;
    m.horizon = horizon;
    m.bptt_window = None;
    m.lambda = 0.0;
    m.reward_clip = RewardClip::None;
    m.state_clip = false;
    m.termination = maple_env::termination::Variant::Mopo;
    m.model_choice = ModelChoice::PerStep;
    m.model_pool_rows = 5 * m.rollout_batch;
    c.sac.actor_lr = Some(1e-4);
    c.sac.alpha_lr = Some(1e-4);
    c.sac.actor_lr_cosine = true;
}

#[cfg(test)]
mod tests;

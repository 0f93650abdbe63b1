use maple_agents::sac::ConservativeStates;
use maple_env::Task;

use super::*;
use crate::config::{Layers, resolve_loop};

fn resolved(algo: Algo, task: Task, kind: DatasetKind) -> RunConfig {
    let layers = Layers { kind: Some(kind), ..Layers::default() };
    resolve_loop(algo, task, &layers).unwrap()
}

#[test]
fn the_tables_hold_the_references_rows() {
    use DatasetKind::*;
    // KIT run_combo.py "suggested hypers".
    assert_eq!(combo_row(Task::Walker2d, MediumReplay), (1, 0.5));
    assert_eq!(combo_row(Task::Hopper, Medium), (5, 5.0));
    assert_eq!(combo_row(Task::HalfCheetah, MediumExpert), (5, 5.0));
    // MOB configs/gym/<task>.py at 4882dce.
    assert_eq!(mobile_row(Task::Walker2d, MediumReplay), (1, 0.5, None));
    assert_eq!(mobile_row(Task::Hopper, MediumReplay), (5, 0.1, Some(0.2)));
    assert_eq!(mobile_row(Task::HalfCheetah, MediumReplay), (5, 0.1, None));
}

#[test]
fn each_comparison_algorithm_gets_its_own_table_and_constants() {
    let kind = DatasetKind::MediumReplay;
    let td3 = resolved(Algo::Td3Bc, Task::Walker2d, kind);
    assert_eq!(td3.baselines.td3bc, Some(Td3BcSettings::default()));
    assert_eq!((td3.baselines.iql.is_some(), td3.baselines.cql.is_some()), (false, false));
    assert_eq!(td3.sac.mlp_hidden, vec![256, 256]);
    let iql = resolved(Algo::Iql, Task::Walker2d, kind);
    let i = iql.baselines.iql.clone().unwrap();
    assert_eq!((i.expectile, i.beta, i.max_weight), (0.7, 3.0, 100.0));
    assert!(iql.sac.actor_lr_cosine);
    let cql = resolved(Algo::Cql, Task::Walker2d, kind);
    assert_eq!(cql.baselines.cql, Some(CqlSettings::cql()));
    assert_eq!(cql.sac.target_entropy, -6.0);
    let combo = resolved(Algo::Combo, Task::Walker2d, kind);
    let c = combo.baselines.cql.clone().unwrap();
    assert_eq!((c.weight, c.states), (0.5, ConservativeStates::Model));
    assert_eq!((combo.model.horizon, combo.model.lambda, combo.sac.real_ratio), (1, 0.0, 0.5));
    assert_eq!(combo.sac.mlp_hidden, vec![256, 256, 256]);
    assert_eq!((combo.sac.actor_lr, combo.sac.alpha_lr), (Some(1e-4), Some(1e-4)));
    assert_eq!(combo.model.model_pool_rows, 5 * combo.model.rollout_batch);
    let mobile = resolved(Algo::Mobile, Task::Walker2d, kind);
    let m = mobile.baselines.mobile.clone().unwrap();
    assert_eq!((m.beta, m.samples, m.auto_alpha, m.alpha), (0.5, 10, true, 1.0));
    let hopper = resolved(Algo::Mobile, Task::Hopper, kind).baselines.mobile.unwrap();
    assert_eq!((hopper.beta, hopper.auto_alpha, hopper.alpha), (0.1, false, 0.2));
    assert_eq!((mobile.model.horizon, mobile.sac.real_ratio), (1, 0.05));
    assert!(mobile.baselines.cql.is_none());
}

#[test]
fn combo_and_mobile_need_the_dataset_kind() {
    for algo in [Algo::Combo, Algo::Mobile] {
        let e = resolve_loop(algo, Task::Hopper, &Layers::default()).unwrap_err();
        assert!(e.to_string().contains("dataset kind"), "{e}");
    }
    // The model-free ones do not.
    for algo in [Algo::Td3Bc, Algo::Iql, Algo::Cql] {
        resolve_loop(algo, Task::Hopper, &Layers::default()).unwrap();
    }
}

#[test]
fn the_other_algorithms_settings_text_is_unchanged() {
    // The tables are written only for their own algorithm, so the config.toml (and run id) of
    // every earlier algorithm stays as before the suite existed.
    for algo in [Algo::Maple, Algo::Mopo, Algo::SacOffline] {
        let cfg = resolved(algo, Task::Hopper, DatasetKind::Medium);
        assert_eq!(cfg.baselines, BaselineSettings::default());
        let text = toml::to_string(&cfg).unwrap();
        for key in ["td3bc", "iql", "cql", "mobile", "actor_lr", "alpha_lr", "actor_lr_cosine"] {
            assert!(!text.contains(key), "{}: {key} in\n{text}", algo.name());
        }
    }
    // A table can be set through the same keys as any setting.
    let layers = Layers {
        overrides: vec![("td3bc.alpha".into(), toml::Value::Float(4.0))],
        ..Layers::default()
    };
    let cfg = resolve_loop(Algo::Td3Bc, Task::Hopper, &layers).unwrap();
    assert_eq!(cfg.baselines.td3bc.unwrap().alpha, 4.0);
    let layers = Layers {
        overrides: vec![("cql.lagrange".into(), toml::Value::Boolean(true))],
        ..Layers::default()
    };
    let cfg = resolve_loop(Algo::Cql, Task::Hopper, &layers).unwrap();
    assert!(cfg.baselines.cql.unwrap().lagrange);
    // A round trip through TOML keeps every table.
    let combo = resolved(Algo::Combo, Task::Hopper, DatasetKind::Medium);
    let back: RunConfig = toml::from_str(&toml::to_string(&combo).unwrap()).unwrap();
    assert_eq!(back, combo);
}

/// IQL's initialiser: orthogonal by default and written out; a table without the key (written
/// before the setting) reads as `torch_linear`, what those runs were trained with; `--set`
/// chooses either.
#[test]
fn iql_init_defaults_to_orthogonal_and_older_tables_read_torch_linear() {
    let cfg = resolved(Algo::Iql, Task::Hopper, DatasetKind::Medium);
    assert_eq!(cfg.baselines.iql.as_ref().unwrap().init, IqlInit::Orthogonal);
    let text = toml::to_string(&cfg).unwrap();
    assert!(text.contains("init = \"orthogonal\""), "{text}");
    let older: RunConfig = toml::from_str(&text.replace("init = \"orthogonal\"\n", "")).unwrap();
    assert_eq!(older.baselines.iql.unwrap().init, IqlInit::TorchLinear);
    let layers = Layers {
        overrides: vec![("iql.init".into(), toml::Value::String("torch_linear".into()))],
        ..Layers::default()
    };
    let cfg = resolve_loop(Algo::Iql, Task::Hopper, &layers).unwrap();
    assert_eq!(cfg.baselines.iql.unwrap().init, IqlInit::TorchLinear);
    assert_eq!(IqlInit::TorchLinear.init(), maple_nn::Init::TorchLinear);
    let reference = maple_nn::Init::Orthogonal { gain: std::f32::consts::SQRT_2 };
    assert_eq!(IqlInit::Orthogonal.init(), reference);
}

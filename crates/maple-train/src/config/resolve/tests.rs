use super::*;
use maple_agents::context_sac::{PolicyInput, VaeGradient, VaeScaling};

/// The VariBAD pair: MAPLE's row plus the auxiliary task (settable by dotted key);
/// `varibad` without the penalty and with whole-episode rollouts in 50-step windows, as many
/// model steps per epoch and pool steps as MAPLE.
#[test]
fn the_varibad_pair_resolve_from_maples_row() {
    let l = Layers::default();
    let maple = resolve_loop(Algo::Maple, Task::Hopper, &l).unwrap();
    assert_eq!(maple.context.vae, None);
    let vm = resolve_loop(Algo::VaribadMaple, Task::Hopper, &l).unwrap();
    assert_eq!(vm.context.vae, Some(VaeConfig::default()));
    assert_eq!((vm.model.lambda, vm.model.horizon), (maple.model.lambda, maple.model.horizon));
    let vb = resolve_loop(Algo::Varibad, Task::Hopper, &l).unwrap();
    assert_eq!((vb.model.lambda, vb.model.horizon), (0.0, 1000));
    assert_eq!((vb.model.bptt_window, vb.model.window()), (Some(50), 50));
    // VariBAD's encoder reads the previous reward; MAPLE's and VariBAD-MAPLE's do not.
    assert!(vb.context.reward_input && !maple.context.reward_input);
    assert!(!vm.context.reward_input);
    assert_eq!((maple.model.bptt_window, maple.model.window()), (None, maple.model.horizon));
    assert_eq!(
        vb.model.rollout_batch * vb.model.horizon,
        maple.model.rollout_batch * maple.model.horizon
    );
    assert_eq!(
        vb.model.model_pool_rows * vb.model.window(),
        maple.model.model_pool_rows * maple.model.horizon
    );
    vb.validate().unwrap();
    // VariBAD keeps none of MAPLE's conservatism: its model rewards are not clipped to the
    // data's range; MAPLE's and VariBAD-MAPLE's are.
    assert_eq!(vb.model.reward_clip, crate::rollout::RewardClip::None);
    // ... and its auxiliary task is VariBAD's own: raw targets, the belief's mean and
    // log-variance as the policy's input, the RL loss kept out of the encoder.
    let vae = vb.context.vae.clone().unwrap();
    assert_eq!(
        (vae.scaling, vae.policy_input, vae.gradient),
        (VaeScaling::VariBad, PolicyInput::MeanLogvar, VaeGradient::VaeOnly)
    );
    assert_ne!(maple.model.reward_clip, crate::rollout::RewardClip::None);
    assert_eq!(vm.model.reward_clip, maple.model.reward_clip);
    let set = Layers {
        overrides: vec![
            setting_from_assignment("vae.kl_weight=1").unwrap(),
            setting_from_assignment("horizon=20").unwrap(),
        ],
        reduced: true,
        ..Layers::default()
    };
    let c = resolve_loop(Algo::Varibad, Task::Hopper, &set).unwrap();
    assert_eq!((c.context.vae.clone().unwrap().kl_weight, c.model.horizon), (1.0, 20));
    // The reduced budget's 1000 rollouts of 10 steps become 10 of 1000.
    assert_eq!(c.model.rollout_batch, 10);
    // A horizon below VariBAD's BPTT window needs a window of its own.
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("bptt_window") && e.contains("1..=horizon"), "{e}");
    // MAPLE has no auxiliary task to set.
    assert!(resolve_loop(Algo::Maple, Task::Hopper, &set).is_err());
    let text = toml::to_string(&vm).unwrap();
    assert!(text.contains("[vae]") && text.contains("kl_weight = 0.1"), "{text}");
    assert!(!toml::to_string(&maple).unwrap().contains("vae"));
}

/// The layers in order: the task row, then the file, then a flag, then the override; a
/// library caller gets the per-task constants without the CLI.
#[test]
fn layers_apply_in_order() {
    let hc = Layers { kind: Some(DatasetKind::MediumExpert), ..Layers::default() };
    let official = Layers { preset: Preset::Official, ..hc.clone() };
    let c = resolve_loop(Algo::Maple, Task::HalfCheetah, &official).unwrap();
    assert_eq!((c.model.lambda, c.schedule.epochs, c.model.penalty_clip), (5.0, 2000, 20.0));
    let file = settings_from_toml("epochs = 7\nlambda = 1\n[penalty]\nmembers = \"all\"\n");
    let l = Layers {
        file: file.unwrap(),
        flags: LoopFlags { epochs: Some(9), rollout_batch: Some(300_000), ..LoopFlags::default() },
        overrides: vec![setting_from_assignment("lambda=0.5").unwrap()],
        seed: 3,
        ..hc.clone()
    };
    let c = resolve_loop(Algo::Maple, Task::HalfCheetah, &l).unwrap();
    assert_eq!((c.schedule.epochs, c.model.lambda, c.schedule.seed), (9, 0.5, 3));
    assert_eq!(
        c.model.penalty,
        maple_dynamics::Penalty::MaxStdNorm { members: maple_dynamics::MemberSet::All }
    );
    assert_eq!((c.model.rollout_batch, c.model.model_pool_rows), (300_000, 300_000));
    // MOPO takes its own row and needs the kind.
    let m = resolve_loop(
        Algo::Mopo,
        Task::Walker2d,
        &Layers { kind: Some(DatasetKind::MediumReplay), ..Layers::default() },
    )
    .unwrap();
    assert_eq!((m.model.horizon, m.model.lambda), (1, 1.0));
    assert!(resolve_loop(Algo::Mopo, Task::Walker2d, &Layers::default()).is_err());
    // Unknown keys and wrong types name the key.
    let bad = Layers { overrides: vec![setting_from_assignment("lamda=1").unwrap()], ..hc };
    let e = resolve_loop(Algo::Maple, Task::HalfCheetah, &bad).unwrap_err();
    assert!(e.to_string().contains("lamda"), "{e}");
    let bad = Layers {
        overrides: vec![setting_from_assignment("epochs=\"many\"").unwrap()],
        ..Layers::default()
    };
    let e = resolve_loop(Algo::Maple, Task::Hopper, &bad).unwrap_err();
    assert!(e.to_string().contains("epochs"), "{e}");
    assert!(setting_from_assignment("epochs").is_err());
}

use super::*;

#[test]
fn env_configs_round_trip_untagged_and_old_env_tables_read() {
    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    struct Holder {
        env: EnvConfig,
    }
    for env in [
        EnvConfig::mujoco(Task::Walker2d),
        EnvConfig::drift_like(Task::Hopper),
        EnvConfig::mujoco(Task::Hopper).capped(15),
    ] {
        let text = toml::to_string(&Holder { env: env.clone() }).unwrap();
        assert_eq!(toml::from_str::<Holder>(&text).unwrap().env, env, "{text}");
    }
    // A MuJoCo `[env]` table is the plain MujocoConfig, as written before the enum.
    #[derive(Serialize)]
    struct Old {
        env: MujocoConfig,
    }
    let old = toml::to_string(&Old { env: MujocoConfig::new(Task::HalfCheetah) }).unwrap();
    let back: Holder = toml::from_str(&old).unwrap();
    assert_eq!(back.env, EnvConfig::mujoco(Task::HalfCheetah));
    let probe = toml::to_string(&Holder { env: EnvConfig::drift_like(Task::Hopper) }).unwrap();
    assert!(probe.contains("obs_dim = 11") && !probe.contains("task"), "{probe}");
}

#[test]
fn env_config_caps_perturbs_and_names() {
    let d = EnvConfig::drift_like(Task::Walker2d);
    assert_eq!((d.dims(), d.label(), d.task()), ((17, 6), "drift(17, 6)".into(), None));
    let EnvConfig::Drift(c) = d.capped(20) else { unreachable!() };
    assert_eq!(c.max_episode_steps, 20);
    let heavy = Perturbation { gravity: 1.5, ..Perturbation::default() };
    let e = d.perturbed(heavy).unwrap_err().to_string();
    assert!(e.contains("needs a MuJoCo environment"), "{e}");
    assert_eq!(d.perturbed(Perturbation::default()).unwrap(), d);
    let EnvConfig::Mujoco(m) = EnvConfig::mujoco(Task::Hopper).perturbed(heavy).unwrap() else {
        unreachable!()
    };
    assert_eq!(m.perturbation, heavy);
}

#[test]
fn serial_envs_step_the_rows_in_order_and_pass_errors_on() {
    let cfg = EnvConfig::drift_like(Task::Hopper);
    let mut envs = cfg.build(3).unwrap();
    assert_eq!((envs.len(), envs.dims()), (3, (11, 3)));
    let mut single = Drift::new(DriftConfig::new(11, 3)).unwrap();
    let s0 = single.reset(&mut Rng::new(5));
    for i in 0..3 {
        assert_eq!(envs.reset(i, &mut Rng::new(5)), s0);
    }
    let actions = [0.1f32, 0.2, 0.3, -0.5, -0.5, -0.5];
    let r = envs.step_some(&[2, 0], &actions).unwrap();
    assert_eq!(r[0], single.step(Action::Continuous(&actions[..3])).unwrap());
    assert_ne!(r[1].obs, r[0].obs);
    // Environment 1 was never stepped: its first step equals environment 2's.
    assert_eq!(envs.step_some(&[1], &actions[..3]).unwrap()[0], r[0]);
    // Action rows that do not fit the environments are an error, not a panic.
    let e = envs.step_some(&[0, 1], &actions[..4]).unwrap_err();
    assert!(matches!(e, EnvError::InvalidAction { .. }), "{e}");
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn mujoco_without_the_feature_is_a_clear_error() {
    let e = EnvConfig::mujoco(Task::Hopper).build(1).err().unwrap().to_string();
    assert!(e.contains("no MuJoCo") && e.contains("hopper"), "{e}");
}

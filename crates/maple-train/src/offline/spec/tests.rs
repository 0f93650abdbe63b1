use super::*;

#[test]
fn spec_defaults_kinds_members_and_requests() {
    let mut s = TrainSpec::new(Algo::Maple, Task::Hopper, "data/hopper-medium-v2.hdf5");
    assert_eq!(s.dataset_kind(), Some(DatasetKind::Medium));
    assert_eq!(s.members(), 20);
    s.scale = Scale::Maple200;
    assert_eq!(s.members(), 200);
    s.models = Some(5);
    assert_eq!(s.members(), 5);
    s.flags.epochs = Some(3);
    s.overrides.push(("eval_max_steps".into(), toml::Value::Integer(7)));
    let r = s.request().unwrap();
    assert_eq!((r.settings.schedule.epochs, r.settings.schedule.eval_max_steps), (3, 7));
    assert_eq!(r.settings.schedule.seed, DEFAULT_SEED);
    let d = r.dynamics.unwrap();
    assert_eq!((d.members, d.seed, d.max_epochs), (5, DEFAULT_SEED, None));
    // The reduced budget includes a small, capped ensemble unless the caller names one.
    let mut small = TrainSpec::new(Algo::Maple, Task::Hopper, "hopper-random.hdf5");
    small.reduced = true;
    let d = small.request().unwrap().dynamics.unwrap();
    assert_eq!((d.members, d.elites, d.max_epochs), (5, 3, Some(8)));
    small.models = Some(9);
    small.dynamics_max_epochs = Some(2);
    let d = small.request().unwrap().dynamics.unwrap();
    assert_eq!((d.members, d.max_epochs), (9, Some(2)));
    assert_eq!(r.mopo_kind, None);
    // MOPO: 7 members and the kind recorded; a name without a kind is refused.
    let mut m = TrainSpec::new(Algo::Mopo, Task::Hopper, "hopper-random-v2.hdf5");
    m.dynamics_seed = Some(3);
    let r = m.request().unwrap();
    assert_eq!((r.mopo_kind, r.dynamics.unwrap().seed), (Some(DatasetKind::Random), 3));
    assert_eq!(m.members(), MOPO_MEMBERS);
    let e = TrainSpec::new(Algo::Mopo, Task::Hopper, "custom.hdf5").request().unwrap_err();
    assert!(e.to_string().contains("kind"), "{e}");
    // Offline SAC fits no model; an unknown setting is an error naming it.
    let mut o = TrainSpec::new(Algo::SacOffline, Task::Hopper, "x.hdf5");
    assert!(o.request().unwrap().dynamics.is_none());
    o.overrides.push(("no_such_key".into(), toml::Value::Integer(1)));
    let e = o.request().unwrap_err().to_string();
    assert!(e.contains("no_such_key"), "{e}");
}

use super::*;

fn request(seed: u64) -> RunRequest {
    let mut settings = RunConfig::paper();
    settings.schedule.seed = seed;
    RunRequest {
        algo: Algo::Maple,
        task: Task::Hopper,
        dataset: "/data/hopper-medium-v2.hdf5".into(),
        mopo_kind: None,
        dynamics: Some(DynamicsConfig::default()),
        settings,
    }
}

#[test]
fn run_id_is_stable_readable_and_changes_with_any_setting() {
    let a = request(3);
    let id = run_id(&a);
    assert_eq!(id, run_id(&a.clone()));
    assert!(id.starts_with("maple-hopper-medium-v2-s3-"), "{id}");
    assert_eq!(id.len(), "maple-hopper-medium-v2-s3-".len() + 8);
    assert_ne!(id, run_id(&request(4)));
    let mut b = a.clone();
    b.settings.model.lambda += 0.5;
    assert_ne!(id, run_id(&b));
    assert_eq!(b.differences(&a), vec!["settings.lambda".to_string()]);
    let mut c = a.clone();
    c.algo = Algo::MopoLoose;
    assert!(run_id(&c).starts_with("mopo-loose-"));
    assert_eq!(c.differences(&a), vec!["algo".to_string()]);
}

#[test]
fn request_round_trips_through_toml() {
    let a = request(7);
    let back: RunRequest = toml::from_str(&a.to_toml()).unwrap();
    assert_eq!(back, a);
    assert!(back.differences(&a).is_empty());
    // A request written before the config's split into parts (table `[maple]`) reads equal.
    let old = a.to_toml().replace("[settings", "[maple");
    assert!(old.contains("[maple]"), "{old}");
    let back: RunRequest = toml::from_str(&old).unwrap();
    assert_eq!(back, a);
}

#[test]
fn machine_names_the_architecture() {
    assert!(machine().contains(std::env::consts::ARCH));
}

#[test]
fn git_revision_is_a_short_hash_or_unknown() {
    let hex = GIT_REVISION.len() == 12 && GIT_REVISION.chars().all(|c| c.is_ascii_hexdigit());
    assert!(hex || GIT_REVISION == "unknown", "{GIT_REVISION:?}");
}

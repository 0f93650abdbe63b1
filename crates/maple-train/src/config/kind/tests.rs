use super::*;

#[test]
fn dataset_kinds_from_file_names() {
    let k = |p: &str| DatasetKind::from_file_name(Path::new(p));
    assert_eq!(k("data/hopper-medium-v2.hdf5"), Some(DatasetKind::Medium));
    assert_eq!(k("hopper-medium-replay-v2.hdf5"), Some(DatasetKind::MediumReplay));
    assert_eq!(k("walker_mixed.hdf5"), Some(DatasetKind::MediumReplay));
    assert_eq!(k("halfcheetah_medium_expert.hdf5"), Some(DatasetKind::MediumExpert));
    assert_eq!(k("/x/mujoco/hopper/random-v0"), Some(DatasetKind::Random));
    assert_eq!(k("hopper-full-replay-v2.hdf5"), None);
    assert_eq!(k("hopper-expert-v2.hdf5"), None);
    assert_eq!(k("mine.npz"), None);
}

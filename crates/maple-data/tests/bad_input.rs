//! Bad input gives one clear typed error naming the file, the key and expected vs found;
//! corrupted files (truncated at many offsets, random byte flips) never panic any reader.

mod common;
use common::{fixture, temp_dir};
use maple_core::Rng;
use maple_data::*;

fn read(name: &str) -> DataError {
    read_d4rl(fixture(name), &ReadOptions::default()).expect_err(name)
}

#[test]
fn missing_key_names_file_and_key() {
    let err = read("bad/missing_actions.hdf5");
    assert!(matches!(&err, DataError::MissingKey { key, .. } if key == "actions"), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("missing_actions.hdf5") && msg.contains("`actions`"), "{msg}");
}

#[test]
fn mismatched_length_says_expected_and_found() {
    let err = read("bad/short_rewards.hdf5");
    match &err {
        DataError::Shape { key, found, expected, .. } => {
            assert_eq!(key, "rewards");
            assert_eq!(found, &vec![7]);
            assert!(expected.contains("[8]"), "{expected}");
        }
        other => panic!("wrong error: {other}"),
    }
    assert!(err.to_string().contains("short_rewards.hdf5"));
}

#[test]
fn mismatched_dims_say_expected_and_found() {
    let err = read("bad/wrong_next_obs_dim.hdf5");
    assert!(
        matches!(&err, DataError::Shape { key, found, .. } if key == "next_observations" && found == &vec![8, 4]),
        "{err}"
    );
    assert!(err.to_string().contains("expected [8, 3]"), "{err}");
}

#[test]
fn nan_and_inf_values_are_located() {
    match read("bad/nan_obs.hdf5") {
        DataError::NonFinite { key, count, row, col, value, .. } => {
            assert_eq!((key.as_str(), count, row, col), ("observations", 1, 5, 1));
            assert!(value.is_nan());
        }
        other => panic!("wrong error: {other}"),
    }
    match read("bad/inf_reward.hdf5") {
        DataError::NonFinite { key, row, value, .. } => {
            assert_eq!((key.as_str(), row, value), ("rewards", 3, f64::INFINITY));
        }
        other => panic!("wrong error: {other}"),
    }
    // Opting in reads them (inspect does, to count them).
    let opts = ReadOptions { allow_non_finite: true, ..ReadOptions::default() };
    let ds = read_d4rl(fixture("bad/nan_obs.hdf5"), &opts).unwrap();
    assert!(ds.observation(5)[1].is_nan());
}

#[test]
fn empty_dataset_is_an_error() {
    let err = read("bad/empty.hdf5");
    assert!(matches!(err, DataError::Empty { .. }), "{err}");
    assert!(err.to_string().contains("empty.hdf5"));
}

#[test]
fn wrong_dtype_is_an_error() {
    let err = read("bad/string_rewards.hdf5");
    assert!(
        matches!(&err, DataError::Dtype { key, found, .. } if key == "rewards" && found == "string"),
        "{err}"
    );
}

#[test]
fn non_hdf5_and_wrong_paths() {
    let err = read("bad/not_hdf5.hdf5");
    assert!(matches!(err, DataError::UnknownFormat { .. }), "{err}");
    assert!(err.to_string().contains("not_hdf5.hdf5"));
    let err = read_d4rl(fixture("no/such/file.hdf5"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::Open { .. }), "{err}");
    assert!(err.to_string().contains("no/such/file.hdf5"));
    let err = read_minari(fixture("no-such-dataset"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::Open { .. }), "{err}");
    let err = read_minari(fixture("bad"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(&err, DataError::MissingKey { key, .. } if key == "data/main_data.hdf5"));
    let err =
        read_npz(fixture("hopper-medium-v2.hdf5"), &NpzKeys::default(), &ReadOptions::default())
            .unwrap_err();
    assert!(matches!(err, DataError::UnknownFormat { .. }), "{err}");
    let err = read_dataset(fixture("bad/not_hdf5.hdf5"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::UnknownFormat { .. }), "{err}");
    let err = inspect(fixture("bad")).unwrap_err();
    assert!(matches!(err, DataError::UnknownFormat { .. }), "{err}");
}

#[test]
fn truncated_hdf5_is_corrupt_not_a_panic() {
    let dir = temp_dir("truncated");
    let bytes = std::fs::read(fixture("hopper-medium-v2.hdf5")).unwrap();
    let path = dir.join("t.hdf5");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_d4rl(&path, &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    assert!(err.to_string().contains("t.hdf5"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn minari_metadata_problems() {
    let dir = temp_dir("minari-meta");
    let src = fixture("minari/pointy/toy-v0/data/main_data.hdf5");
    let data = dir.join("ds/data");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::copy(&src, data.join("main_data.hdf5")).unwrap();
    let err = read_minari(dir.join("ds"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(&err, DataError::MissingKey { key, .. } if key == "data/metadata.json"));
    std::fs::write(data.join("metadata.json"), "{not json").unwrap();
    let err = read_minari(dir.join("ds"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { format: "JSON", .. }), "{err}");
    std::fs::write(data.join("metadata.json"), r#"{"data_format": "arrow"}"#).unwrap();
    let err = read_minari(dir.join("ds"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(&err, DataError::Invalid { key, .. } if key == "data_format"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every reader, on one corrupted copy. Returns normally whatever the bytes are.
fn read_all_ways(path: &std::path::Path, minari_dir: Option<&std::path::Path>) {
    let opts = ReadOptions::default();
    let _ = read_d4rl(path, &opts);
    let _ = read_npz(path, &NpzKeys::default(), &opts);
    let _ = read_dataset(path, &opts);
    let _ = inspect(path);
    if let Some(dir) = minari_dir {
        let _ = read_minari(dir, &opts);
    }
}

/// Truncations at many offsets and seeded random byte flips of every fixture kind, fed to every
/// reader. A panic anywhere fails the test; errors are expected and fine.
#[test]
fn corrupted_files_never_panic() {
    let dir = temp_dir("fuzz");
    let mut rng = Rng::new(0x5eed_da7a);
    let sources = [
        ("hopper-medium-v2.hdf5", false),
        ("walker2d_medium.hdf5", false),
        ("halfcheetah-expert-v2.gzip.hdf5", false),
        ("hopper-random-v2.npz", false),
        ("custom_keys.npz", false),
        ("minari/pointy/toy-v0/data/main_data.hdf5", true),
    ];
    let meta = std::fs::read(fixture("minari/pointy/toy-v0/data/metadata.json")).unwrap();
    let mut cases = 0;
    for (name, is_minari) in sources {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let ext = if name.ends_with(".npz") { "npz" } else { "hdf5" };
        let (target, mdir) = if is_minari {
            let d = dir.join("mds/data");
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("metadata.json"), &meta).unwrap();
            (d.join("main_data.hdf5"), Some(dir.join("mds")))
        } else {
            (dir.join(format!("case.{ext}")), None)
        };
        // Truncations: every 1/40 of the file plus the first bytes.
        let mut cuts: Vec<usize> = (0..40).map(|k| bytes.len() * k / 40).collect();
        cuts.extend([1, 7, 8, 9, 100, bytes.len() - 1]);
        for cut in cuts {
            std::fs::write(&target, &bytes[..cut]).unwrap();
            read_all_ways(&target, mdir.as_deref());
            cases += 1;
        }
        // Random flips: 1 to 8 random bytes per copy.
        for _ in 0..60 {
            let mut b = bytes.clone();
            for _ in 0..1 + rng.below(8) {
                let at = rng.below(b.len());
                b[at] = (rng.next_u64() & 0xff) as u8;
            }
            std::fs::write(&target, &b).unwrap();
            read_all_ways(&target, mdir.as_deref());
            cases += 1;
        }
    }
    assert!(cases > 500);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_minari_file_given_to_the_d4rl_reader_says_so() {
    let err = read("minari/pointy/toy-v0/data/main_data.hdf5");
    assert!(matches!(&err, DataError::MissingKey { key, .. } if key == "observations"));
    assert!(err.to_string().contains("read_minari"), "{err}");
}

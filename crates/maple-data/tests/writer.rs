//! The D4RL-layout writer: round trips through the reader, for a full-featured file, a
//! gzip-compressed one and a minimal in-memory dataset.

mod common;
use common::{fixture, temp_dir};
use maple_data::*;

fn assert_same(a: &Dataset, b: &Dataset) {
    assert_eq!(a.columns().observations, b.columns().observations);
    assert_eq!(a.actions(), b.actions());
    assert_eq!(a.rewards(), b.rewards());
    assert_eq!(a.terminals(), b.terminals());
    assert_eq!(a.timeouts(), b.timeouts());
    assert_eq!(a.next_observations(), b.next_observations());
    assert_eq!(a.infos(), b.infos());
    let mut ma = a.metadata().to_vec();
    let mut mb = b.metadata().to_vec();
    ma.sort_by(|x, y| x.key.cmp(&y.key));
    mb.sort_by(|x, y| x.key.cmp(&y.key));
    assert_eq!(ma, mb);
}

#[test]
fn round_trip_keeps_every_column_dtype_info_and_metadata() {
    let dir = temp_dir("writer-rt");
    let original = read_d4rl(fixture("hopper-medium-v2.hdf5"), &ReadOptions::default()).unwrap();
    for (name, opts) in
        [("plain.hdf5", WriteOptions::default()), ("gzip.hdf5", WriteOptions { gzip: Some(4) })]
    {
        let path = dir.join(name);
        write_d4rl(&path, &original, &opts).unwrap();
        let back = read_d4rl(&path, &ReadOptions::default()).unwrap();
        assert_same(&original, &back);
        let dtypes: Vec<(String, String, Vec<usize>)> = back
            .provenance()
            .arrays
            .iter()
            .map(|a| (a.key.clone(), a.dtype.clone(), a.shape.clone()))
            .collect();
        let orig: Vec<(String, String, Vec<usize>)> = original
            .provenance()
            .arrays
            .iter()
            .map(|a| (a.key.clone(), a.dtype.clone(), a.shape.clone()))
            .collect();
        for entry in &orig {
            assert!(dtypes.contains(entry), "{name}: {entry:?} not in {dtypes:?}");
        }
    }
    // No temporary file is left beside the outputs.
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
    assert_eq!(leftovers.len(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn round_trip_of_v0_and_minari_data_writes_float32_and_explicit_timeouts() {
    let dir = temp_dir("writer-v0");
    let opts = ReadOptions { max_episode_steps: 10, ..ReadOptions::default() };
    let v0 = read_d4rl(fixture("walker2d_medium.hdf5"), &opts).unwrap();
    let path = dir.join("walker2d-medium-v0.hdf5");
    write_d4rl(&path, &v0, &WriteOptions::default()).unwrap();
    let back = read_d4rl(&path, &ReadOptions::default()).unwrap();
    assert_same(&v0, &back);
    // The counted timeouts are written out, so the copy reads the same with any limit.
    assert_eq!(back.provenance().timeouts, TimeoutOrigin::File);
    for a in &back.provenance().arrays {
        let want = if a.key == "terminals" || a.key == "timeouts" { "bool" } else { "float32" };
        assert_eq!(a.dtype, want, "{}", a.key);
    }
    let minari = read_minari(fixture("minari/pointy/toy-v0"), &ReadOptions::default()).unwrap();
    let path = dir.join("toy.hdf5");
    write_d4rl(&path, &minari, &WriteOptions::default()).unwrap();
    let back = read_d4rl(&path, &ReadOptions::default()).unwrap();
    assert_same(&minari, &back);
    assert_eq!(back.episode_spans(), minari.episode_spans());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writer_replaces_an_existing_file_and_reports_unwritable_paths() {
    let dir = temp_dir("writer-replace");
    let ds =
        read_npz(fixture("hopper-random-v2.npz"), &NpzKeys::default(), &ReadOptions::default())
            .unwrap();
    let path = dir.join("out.hdf5");
    std::fs::write(&path, b"old content").unwrap();
    write_d4rl(&path, &ds, &WriteOptions::default()).unwrap();
    assert_eq!(read_d4rl(&path, &ReadOptions::default()).unwrap().len(), 12);
    // A path under a regular file cannot be created.
    let bad = path.join("sub/x.hdf5");
    let err = write_d4rl(&bad, &ds, &WriteOptions::default()).unwrap_err();
    assert!(matches!(err, DataError::Write { .. }), "{err}");
    assert!(err.to_string().contains("out.hdf5"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

use super::*;

#[test]
fn the_same_checkpoint_is_the_same_bytes() {
    // Several metadata keys: hash-map order would differ between serialisations.
    let mut ck = Checkpoint::new();
    for k in ["z", "config", "elites", "obs_dim", "act_dim", "a", "m"] {
        ck.metadata.insert(k.into(), format!("value of {k}"));
    }
    ck.tensors.insert("w".into(), (vec![3], vec![1.0, 2.0, 3.0]));
    ck.tensors.insert("b".into(), (vec![1], vec![-1.0]));
    let first = ck.to_bytes().unwrap();
    for _ in 0..8 {
        assert_eq!(ck.to_bytes().unwrap(), first);
    }
    assert_eq!(first.len() % 8, 0);
    let header_len = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
    assert_eq!(header_len % 8, 0);
    let path = std::env::temp_dir().join(format!("maple-nn-canon-{}.st", std::process::id()));
    ck.save(&path).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), first);
    let back = Checkpoint::load(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(back.tensors, ck.tensors);
    assert_eq!(back.metadata.get("elites").map(String::as_str), Some("value of elites"));
}

#[test]
fn round_trip_bitwise_with_metadata_and_errors() {
    let mut arena = ParamArena::new();
    let a = arena.alloc("fc0.weight", &[2, 3]);
    let b = arena.alloc("fc0.bias", &[2]);
    arena.view_mut(a).copy_from_slice(&[1.0, -2.5, f32::MIN_POSITIVE, 3.25, 0.1, -0.0]);
    arena.view_mut(b).copy_from_slice(&[7.0, 1e-30]);
    let mut ck = Checkpoint::new();
    ck.insert_arena("actor.", &arena);
    ck.metadata.insert("config".into(), "{\"lr\":0.0003}".into());
    let dir = std::env::temp_dir().join(format!("maple-nn-ckpt-{}", std::process::id()));
    let path = dir.join("ck.safetensors");
    ck.save(&path).unwrap();
    let back = Checkpoint::load(&path).unwrap();
    assert_eq!(back.metadata["config"], "{\"lr\":0.0003}");
    assert_eq!(back.metadata[FORMAT_KEY], FORMAT_VERSION);
    let mut other = ParamArena::new();
    other.alloc("fc0.weight", &[2, 3]);
    other.alloc("fc0.bias", &[2]);
    back.load_arena("actor.", &mut other, &path).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&other.data), bits(&arena.data));
    // Wrong prefix: a clear missing-tensor error.
    let err = back.load_arena("critic.", &mut other, &path).unwrap_err().to_string();
    assert!(err.contains("missing tensor critic.fc0.weight"), "{err}");
    // Wrong shape.
    let mut wrong = ParamArena::new();
    wrong.alloc("fc0.weight", &[3, 2]);
    let err = back.load_arena("actor.", &mut wrong, &path).unwrap_err().to_string();
    assert!(err.contains("expected shape [3, 2]"), "{err}");
    // Not a safetensors file.
    std::fs::write(dir.join("bad"), b"garbage").unwrap();
    assert!(Checkpoint::load(&dir.join("bad")).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

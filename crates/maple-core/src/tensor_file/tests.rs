use super::*;

/// A folder of its own per test (tests run in parallel).
fn tmp(test: &str) -> PathBuf {
    std::env::temp_dir().join(format!("maple-core-tensor-file-{}-{test}", std::process::id()))
}

fn sample(path: &Path) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(1);
    // More than one piece, so the chunked paths run.
    let big: Vec<f32> = (0..(PIECE / 4) * 2 + 13).map(|_| rng.normal()).collect();
    let small = vec![f32::MIN_POSITIVE, -0.0, f32::INFINITY, 1.5];
    let mut w = TensorFileWriter::new("test_kind");
    w.tensor("b.big", &[big.len()], &big)
        .tensor_owned("a.small", &[2, 2], small.clone())
        .tensor("empty", &[0, 3], &[])
        .meta("count", "17")
        .rng("rng", &rng);
    w.write(path).unwrap();
    (big, small)
}

#[test]
fn round_trip_is_bitwise_and_readable_by_the_safetensors_crate() {
    let dir = tmp("rt");
    let path = dir.join("rt.safetensors");
    let (big, small) = sample(&path);
    let mut f = TensorFile::open(&path).unwrap();
    f.expect_kind("test_kind").unwrap();
    assert_eq!(f.parse::<u32>("count").unwrap(), 17);
    let mut rng = Rng::new(1);
    (0..big.len()).for_each(|_| {
        rng.normal();
    });
    assert_eq!(f.rng("rng").unwrap(), rng);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let (shape, back) = f.read("b.big").unwrap();
    assert_eq!((shape, bits(&back)), (vec![big.len()], bits(&big)));
    let mut s = [0.0f32; 4];
    f.read_into("a.small", &[2, 2], &mut s).unwrap();
    assert_eq!(bits(&s), bits(&small));
    assert_eq!(f.read("empty").unwrap(), (vec![0, 3], vec![]));
    assert_eq!(f.names().collect::<Vec<_>>(), ["a.small", "b.big", "empty"]);
    // Errors with names: wrong shape, missing tensor, missing or bad metadata, wrong kind.
    let e = f.read_into("a.small", &[4], &mut s).unwrap_err().to_string();
    assert!(e.contains("a.small has shape [2, 2], expected [4]"), "{e}");
    assert!(f.read("nope").unwrap_err().to_string().contains("missing tensor nope"));
    assert!(f.meta("nope").unwrap_err().to_string().contains("missing metadata nope"));
    assert!(f.parse::<u32>("rng").is_err());
    assert!(f.rng("count").is_err());
    let e = f.expect_kind("sequence_pool").unwrap_err().to_string();
    assert!(e.contains("holds a \"test_kind\"") && e.contains("\"sequence_pool\""), "{e}");
    // The standard reader accepts the file.
    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.tensor("a.small").unwrap().shape(), &[2, 2]);
    // Writing is deterministic.
    let again = dir.join("rt2.safetensors");
    sample(&again);
    assert_eq!(std::fs::read(&again).unwrap(), bytes);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn truncated_flipped_and_foreign_files_are_clear_errors() {
    let dir = tmp("damage");
    let path = dir.join("ok.safetensors");
    sample(&path);
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let check = |name: &str, content: &[u8], want: &str| {
        let p = dir.join(name);
        std::fs::write(&p, content).unwrap();
        let e = TensorFile::open(&p).unwrap_err();
        assert_eq!(e.path, p);
        assert!(e.reason.contains(want), "{name}: {e}");
    };
    check("empty", b"", "shorter than a safetensors header");
    check("garbage", b"garbage bytes here", "does not fit");
    check("half", &bytes[..bytes.len() / 2], "truncated");
    check("short", &bytes[..bytes.len() - 1], "truncated");
    let mut flip = bytes.clone();
    flip[8 + n + 1000] ^= 0x10;
    check("flip-data", &flip, "digest mismatch");
    // An edited metadata value of the same length.
    let text = String::from_utf8_lossy(&bytes[8..8 + n]).replace("\"17\"", "\"18\"");
    let mut edited = bytes.clone();
    edited[8..8 + n].copy_from_slice(text.as_bytes());
    check("edit-meta", &edited, "digest mismatch");
    let mut bad_json = bytes.clone();
    bad_json[8] = b'[';
    check("bad-json", &bad_json, "invalid header");
    // A valid safetensors file that is not a training state (e.g. an inference checkpoint).
    let data = [0u8; 8];
    let view = safetensors::tensor::TensorView::new(Dtype::F32, vec![2], &data).unwrap();
    let plain = safetensors::serialize([("x", view)], None).unwrap();
    check("plain", &plain, "not a training-state file");
    // A missing file.
    let e = TensorFile::open(&dir.join("missing")).unwrap_err();
    assert!(e.reason.contains("cannot open"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn writer_refuses_bad_shapes_and_reserved_keys() {
    let p = tmp("bad").join("bad.safetensors");
    let xs = [1.0f32; 3];
    let mut w = TensorFileWriter::new("k");
    w.tensor("x", &[2, 2], &xs);
    assert!(w.write(&p).unwrap_err().reason.contains("shape [2, 2] does not hold 3"));
    let mut w = TensorFileWriter::new("k");
    w.meta(DIGEST_KEY, "0");
    assert!(w.write(&p).unwrap_err().reason.contains("reserved"));
    assert!(!p.exists());
}

#[test]
fn digest_sees_every_word_and_the_length() {
    let mut rng = Rng::new(2);
    let xs: Vec<f32> = (0..1001).map(|_| rng.normal()).collect();
    let full = |v: &[f32]| {
        let mut d = Digest::new();
        d.update_f32(v);
        d.finish()
    };
    let base = full(&xs);
    // Byte-wise updates in odd pieces give the same digest.
    let bytes: Vec<u8> = xs.iter().flat_map(|x| x.to_le_bytes()).collect();
    let mut d = Digest::new();
    for piece in bytes.chunks(7) {
        d.update(piece);
    }
    assert_eq!(d.finish(), base);
    for i in [0, 1, 500, 1000] {
        let mut y = xs.clone();
        y[i] = f32::from_bits(y[i].to_bits() ^ 1);
        assert_ne!(full(&y), base, "flip at {i}");
    }
    assert_ne!(full(&xs[..1000]), base);
    let mut padded = xs.clone();
    padded.push(0.0);
    assert_ne!(full(&padded), base);
}

#[test]
fn rng_hex_round_trip() {
    let mut r = Rng::new(99);
    r.next_u64();
    let s = rng_to_hex(&r);
    assert_eq!(s.len(), 64);
    let mut back = rng_from_hex(&s).unwrap();
    assert_eq!(back.next_u64(), r.next_u64());
    assert!(rng_from_hex(&s[1..]).is_none());
    assert!(rng_from_hex(&"g".repeat(64)).is_none());
}

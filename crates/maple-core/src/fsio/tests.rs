use super::*;

#[test]
fn writes_and_replaces_and_keeps_old_on_failure() {
    let dir = std::env::temp_dir().join(format!("maple-core-fsio-{}", std::process::id()));
    let p = dir.join("sub/file.bin");
    atomic_write(&p, b"one").unwrap();
    assert_eq!(fs::read(&p).unwrap(), b"one");
    atomic_write(&p, b"two").unwrap();
    assert_eq!(fs::read(&p).unwrap(), b"two");
    let err = atomic_write_with(&p, |_| Err(io::Error::other("disk full"))).unwrap_err();
    assert_eq!(err.op, "write");
    assert_eq!(fs::read(&p).unwrap(), b"two");
    let leftovers: Vec<_> = fs::read_dir(p.parent().unwrap()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "temporary file left behind");
    fs::remove_dir_all(&dir).unwrap();
}

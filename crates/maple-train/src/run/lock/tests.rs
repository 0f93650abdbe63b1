use super::*;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("maple-lock-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn a_held_lock_refuses_a_second_holder_and_is_released_on_drop() {
    let dir = tmp("held");
    let lock = RunLock::acquire(&dir).unwrap();
    assert!(lock.stale_holder().is_none());
    let line = std::fs::read_to_string(lock.path()).unwrap();
    assert!(line.contains(&format!("pid {}", std::process::id())), "{line}");
    // flock conflicts between open files even within one process.
    let e = RunLock::acquire(&dir).unwrap_err();
    assert!(matches!(e, RunError::Locked { .. }), "{e}");
    assert!(e.to_string().contains(&format!("pid {}", std::process::id())), "{e}");
    assert!(RunLock::holder(&dir).is_some());
    drop(lock);
    assert!(RunLock::holder(&dir).is_none());
    // A lock released by its holder leaves nothing stale behind.
    let again = RunLock::acquire(&dir).unwrap();
    assert!(again.stale_holder().is_none());
    drop(again);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_lock_file_left_by_a_killed_process_is_stale_not_held() {
    let dir = tmp("stale");
    std::fs::create_dir_all(&dir).unwrap();
    // What a process killed while training leaves: the file, with no lock on it.
    std::fs::write(dir.join(LOCK_FILE), "pid 999999 on gone since unix time 1\n").unwrap();
    // Probing does not take the lock or touch the file.
    assert!(RunLock::holder(&dir).is_none());
    assert!(RunLock::holder(&dir).is_none());
    let lock = RunLock::acquire(&dir).unwrap();
    assert_eq!(lock.stale_holder(), Some("pid 999999 on gone since unix time 1"));
    assert!(RunLock::holder(&dir).unwrap().contains(&format!("pid {}", std::process::id())));
    drop(lock);
    std::fs::remove_dir_all(dir).unwrap();
}

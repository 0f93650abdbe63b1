//! Thread-count control. The engine parallelises with rayon at a coarse grain; the binary sets the
//! pool size once from `--threads` (default: available cores).

/// Configures rayon's global pool with `threads` workers (0 = available cores). Returns the
/// number in use. Calling it again after the pool exists keeps the first setting and returns it.
pub fn set_threads(threads: usize) -> usize {
    let n = if threads == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        threads
    };
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    rayon::current_num_threads()
}

/// Runs `a` and `b`, in parallel when the pool has more than one thread (e.g. twin critics).
pub fn join<A: FnOnce() -> RA + Send, B: FnOnce() -> RB + Send, RA: Send, RB: Send>(
    a: A,
    b: B,
) -> (RA, RB) {
    rayon::join(a, b)
}

/// The number of threads parallel work is split between (the calling pool's size).
pub fn threads() -> usize {
    rayon::current_num_threads()
}

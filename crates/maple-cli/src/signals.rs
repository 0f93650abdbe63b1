//! Stop requests by signal, for `maple train` and `maple sweep run`: SIGTERM (Slurm's time
//! limit, `scancel`, a plain `kill`), SIGUSR1 (`sbatch --signal=B:USR1@SECONDS`, the warning
//! before a time limit or a preemption) and SIGINT (Ctrl-C).
//!
//! [`install`] replaces their default action (ending the process) by recording the signal;
//! the training loop asks [`requested`] after every epoch and stops with a checkpoint, and the
//! command then exits with status `128 + signal` (the shells' convention) so a scheduler sees
//! that the run did not finish. A second Ctrl-C ends the process at once. Before [`install`]
//! (while the dynamics ensemble is fitted) a signal ends the process as usual; the fit resumes
//! from its last per-epoch checkpoint.

use std::sync::atomic::{AtomicI32, Ordering};

/// The first stop signal received (0: none).
static REQUESTED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    if sig == libc::SIGINT && REQUESTED.load(Ordering::SeqCst) != 0 {
        // SAFETY: `_exit` is async-signal-safe.
        unsafe { libc::_exit(128 + sig) };
    }
    // An atomic store is async-signal-safe.
    let _ = REQUESTED.compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst);
}

/// From now on SIGTERM, SIGUSR1 and SIGINT ask for a stop instead of ending the process.
pub fn install() {
    for sig in [libc::SIGTERM, libc::SIGUSR1, libc::SIGINT] {
        let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        // SAFETY: the handler only touches an atomic and calls `_exit`, both async-signal-safe.
        unsafe { libc::signal(sig, handler) };
    }
}

/// The stop signal received since [`install`], if any.
pub fn requested() -> Option<i32> {
    match REQUESTED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The signal's name for messages.
pub fn name(sig: i32) -> &'static str {
    match sig {
        libc::SIGTERM => "SIGTERM",
        libc::SIGUSR1 => "SIGUSR1",
        libc::SIGINT => "SIGINT",
        _ => "a signal",
    }
}

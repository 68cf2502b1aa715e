//! Ctrl-C handling that never leaves the cache half-written.
//!
//! Stages write into a private temporary directory and are committed by a rename (see
//! [`crate::cache`]), so stopping the process at almost any moment is harmless. The one sequence
//! that must not be cut is the commit itself (and checkpoint writes); it runs inside
//! [`critical`], which holds a lock the Ctrl-C handler also takes before exiting. A Ctrl-C
//! therefore exits at once (status 130) unless a commit is in flight, in which case it exits
//! right after the commit.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

static INTERRUPTED: AtomicBool = AtomicBool::new(false);
static COMMIT_LOCK: Mutex<()> = Mutex::new(());

/// Installs the Ctrl-C / SIGTERM handler (once per process; later calls are no-ops).
pub fn install(quiet: bool) {
    let _ = ctrlc::set_handler(move || {
        INTERRUPTED.store(true, Ordering::SeqCst);
        // Wait for an in-flight commit to finish, then leave.
        let _guard = COMMIT_LOCK.lock();
        if !quiet {
            eprintln!(
                "\nsnowpen: interrupted; finished stages are kept in the cache, rerun to continue"
            );
        }
        std::process::exit(130);
    });
}

/// True once Ctrl-C was pressed (for long loops that can stop early at a safe point).
pub fn requested() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Runs `f` so that a Ctrl-C arriving meanwhile takes effect only after `f` returns.
pub fn critical<T>(f: impl FnOnce() -> T) -> T {
    let guard = COMMIT_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let out = f();
    drop(guard);
    out
}

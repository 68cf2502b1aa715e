//! Test hook that stops a process at a named point so that a test can kill it exactly there.
//!
//! The interruption tests (kill -9 inside a checkpoint write, between two checkpoints, during
//! the cache commit; Ctrl-C during the DEM) need the process to be at a known point when the
//! signal lands. Code on those paths calls [`point`]`(name, k)`. When the environment variable
//! [`HOLD_ENV`] is `name@k` (or just `name`, which matches any `k`), that call appends a line
//! `name@k pid` to the file named by [`HOLD_MARKER_ENV`] (stderr if unset) and then sleeps
//! until the process is killed; the test waits for the line, then sends its signal.
//!
//! Unset (every normal run), [`point`] costs one load of an initialised `OnceLock`. The
//! points in use:
//!
//! | point | where |
//! |---|---|
//! | `dem-step@k` | before DEM step `k` of a penetration run (settling and push steps counted together, from 0) |
//! | `checkpoint-write@k` | inside the checkpoint taken before step `k`: its state file is written and `progress.json.tmp` half written |
//! | `commit-before:<stage>` | in the cache commit of `<stage>`, the output complete, just before the rename that publishes it |
//! | `commit-after:<stage>` | just after that rename, before the scratch directory is removed |

use std::io::Write;
use std::sync::OnceLock;

/// Environment variable naming the hold point: `name@k` or `name`.
pub const HOLD_ENV: &str = "SNOWPEN_TEST_HOLD";
/// Environment variable naming the file a held process appends `name@k pid` to.
pub const HOLD_MARKER_ENV: &str = "SNOWPEN_TEST_HOLD_MARKER";

/// The parsed [`HOLD_ENV`]: a point name and the `k` it must match (None: any).
fn spec() -> &'static Option<(String, Option<u64>)> {
    static SPEC: OnceLock<Option<(String, Option<u64>)>> = OnceLock::new();
    SPEC.get_or_init(|| {
        let v = std::env::var(HOLD_ENV).ok()?;
        let v = v.trim();
        if v.is_empty() {
            return None;
        }
        Some(match v.rsplit_once('@') {
            Some((name, k)) => match k.parse() {
                Ok(k) => (name.to_string(), Some(k)),
                // A malformed count never matches: better than holding at a wrong place.
                Err(_) => (format!("{v} (malformed)"), None),
            },
            None => (v.to_string(), None),
        })
    })
}

/// True if [`HOLD_ENV`] names this point and `k`.
pub fn matches(name: &str, k: u64) -> bool {
    match spec() {
        Some((n, want)) => n == name && want.is_none_or(|w| w == k),
        None => false,
    }
}

/// Holds the calling thread for ever if [`HOLD_ENV`] names this point and `k` (see the
/// module doc); returns at once otherwise.
pub fn point(name: &str, k: u64) {
    if !matches(name, k) {
        return;
    }
    let line = format!("{name}@{k} {}\n", std::process::id());
    match std::env::var_os(HOLD_MARKER_ENV) {
        Some(path) => {
            // Appended and flushed in one write so that a reader sees whole lines.
            if let Ok(mut f) = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
            {
                let _ = f.write_all(line.as_bytes());
                let _ = f.sync_all();
            }
        }
        None => eprint!("snowpen: holding at {line}"),
    }
    loop {
        std::thread::sleep(std::time::Duration::from_secs(3600));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without the variable nothing matches (the test process does not set it).
    #[test]
    fn unset_hold_matches_nothing() {
        assert!(std::env::var_os(HOLD_ENV).is_none());
        assert!(!matches("dem-step", 3));
        point("dem-step", 3); // returns
    }
}

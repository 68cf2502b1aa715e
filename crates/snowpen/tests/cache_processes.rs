//! The stage cache across processes (issue #17, item 4): N processes racing on one key of one
//! workdir compute it once and all get the same, intact entry.
//!
//! The test binary is its own helper: run normally it is the parent, which starts N copies of
//! itself (this test only, with `SNOWPEN_CACHE_RACE_DIR` set); each copy opens the cache, waits
//! for a common start signal, calls `Cache::ensure` on a slow stage and prints its outcome.
//! The stage appends one line per computation to a log outside the cache, so "computed once"
//! is counted directly, not inferred from the outcomes.

use anyhow::Result;
use serde_json::{json, Value};
use snowpen::cache::{Action, Cache, Resolved, Stage, StageContext};
use snowpen_core::NoProgress;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const ENV_DIR: &str = "SNOWPEN_CACHE_RACE_DIR";
const PROCESSES: usize = 6;

/// A stage that takes 300 ms and writes a deterministic 64 KiB artifact.
struct Slow {
    log: PathBuf,
}

impl Stage for Slow {
    fn name(&self) -> &str {
        "dem"
    }
    fn version(&self) -> u32 {
        1
    }
    fn params(&self) -> Value {
        json!({ "seed": 7 })
    }
    fn run(&self, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        let mut log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)?;
        writeln!(log, "computed by {}", std::process::id())?;
        // Written in pieces with pauses: a second writer of the same entry would interleave.
        let mut f = std::fs::File::create(ctx.out_dir.join("artifact.bin"))?;
        for k in 0..8u32 {
            let chunk: Vec<u8> = (0..8192u32)
                .map(|i| ((i * 31 + k * 17) % 251) as u8)
                .collect();
            f.write_all(&chunk)?;
            std::thread::sleep(Duration::from_millis(35));
        }
        f.sync_all()?;
        Ok(json!({ "bytes": 8 * 8192 }))
    }
}

/// Child role: wait for the start file, ensure the stage, print one `RESULT {json}` line.
fn child(dir: &Path) {
    let go = dir.join("go");
    let t0 = Instant::now();
    while !go.exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no start signal");
        std::thread::sleep(Duration::from_millis(2));
    }
    let (cache, _) = Cache::open(&dir.join("work")).unwrap();
    let stage = Slow {
        log: dir.join("computations.log"),
    };
    let o = cache.ensure(&stage, &[], &NoProgress, false).unwrap();
    let bytes = std::fs::read(o.resolved.file("artifact.bin")).unwrap();
    let line = json!({
        "action": o.action == Action::Computed,
        "key": o.resolved.key,
        "dir": o.resolved.dir,
        "artifact_blake3": blake3::hash(&bytes).to_hex().to_string(),
        "manifest": o.resolved.manifest.outputs,
    });
    println!("\nRESULT {line}");
}

#[test]
fn racing_processes_compute_one_key_once() {
    if let Some(dir) = std::env::var_os(ENV_DIR) {
        child(Path::new(&dir));
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let children: Vec<_> = (0..PROCESSES)
        .map(|_| {
            Command::new(&exe)
                .args([
                    "racing_processes_compute_one_key_once",
                    "--exact",
                    "--nocapture",
                    "--test-threads=1",
                ])
                .env(ENV_DIR, tmp.path())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    std::fs::write(tmp.path().join("go"), "").unwrap();
    let results: Vec<Value> = children
        .into_iter()
        .map(|c| {
            let out = c.wait_with_output().unwrap();
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success(),
                "child failed: {stdout}\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let line = stdout
                .lines()
                .find_map(|l| l.find("RESULT ").map(|i| &l[i + 7..]))
                .unwrap_or_else(|| panic!("no RESULT line in: {stdout}"));
            serde_json::from_str(line).unwrap()
        })
        .collect();

    let log = std::fs::read_to_string(tmp.path().join("computations.log")).unwrap();
    assert_eq!(log.lines().count(), 1, "computations:\n{log}");
    let computed = results.iter().filter(|r| r["action"] == true).count();
    assert_eq!(computed, 1, "{results:?}");
    // The same entry for all, equal to an independent recomputation of the artifact.
    let expected: Vec<u8> = (0..8u32)
        .flat_map(|k| (0..8192u32).map(move |i| ((i * 31 + k * 17) % 251) as u8))
        .collect();
    let digest = blake3::hash(&expected).to_hex().to_string();
    for r in &results {
        assert_eq!(r["artifact_blake3"], digest.as_str(), "{r}");
        for f in ["key", "dir", "manifest"] {
            assert_eq!(r[f], results[0][f], "{f} differs: {r} vs {}", results[0]);
        }
    }
    // One committed entry (plus its lock file); no temporary directory left.
    let names: Vec<String> = std::fs::read_dir(tmp.path().join("work/stages/dem"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with(".lock-") && !n.starts_with(".partial-"))
        .collect();
    assert_eq!(
        names,
        vec![results[0]["key"].as_str().unwrap()],
        "{names:?}"
    );
}

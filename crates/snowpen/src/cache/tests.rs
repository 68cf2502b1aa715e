//! Tests of the stage cache: keys, reuse, recomputation reasons, locking, leftovers.

use super::*;
use snowpen_core::NoProgress;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A stage that writes `value × 2` (or the sum of its inputs) to `out.txt` and counts runs.
struct Toy {
    name: &'static str,
    version: u32,
    value: f64,
    runs: AtomicUsize,
    /// Time each run takes (to make concurrent runs overlap).
    delay: std::time::Duration,
}

impl Toy {
    fn new(name: &'static str, value: f64) -> Self {
        Self {
            name,
            version: 1,
            value,
            runs: AtomicUsize::new(0),
            delay: std::time::Duration::ZERO,
        }
    }
}

impl Stage for Toy {
    fn name(&self) -> &str {
        self.name
    }
    fn version(&self) -> u32 {
        self.version
    }
    fn params(&self) -> Value {
        serde_json::json!({ "d": self.value })
    }
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        self.runs.fetch_add(1, Ordering::SeqCst);
        std::thread::sleep(self.delay);
        let mut total = self.value * 2.0;
        for r in inputs {
            let t: f64 = std::fs::read_to_string(r.file("out.txt"))?.trim().parse()?;
            total += t;
        }
        std::fs::write(ctx.out_dir.join("out.txt"), format!("{total}\n"))?;
        std::fs::create_dir_all(ctx.out_dir.join("sub"))?;
        std::fs::write(ctx.out_dir.join("sub/extra.bin"), [1u8, 2, 3])?;
        Ok(serde_json::json!({ "total": total }))
    }
}

fn runs(t: &Toy) -> usize {
    t.runs.load(Ordering::SeqCst)
}

#[test]
fn reuse_when_nothing_changed() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let a = Toy::new("packing", 0.8);
    let o1 = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert_eq!(o1.action, Action::Computed);
    assert_eq!(o1.reasons, vec!["not computed yet"]);
    let o2 = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert_eq!(o2.action, Action::Reused);
    assert!(o2.reasons.is_empty());
    assert_eq!(runs(&a), 1);
    assert_eq!(o1.resolved.key, o2.resolved.key);
    let m = &o2.resolved.manifest;
    assert_eq!(
        m.outputs.keys().collect::<Vec<_>>(),
        vec!["out.txt", "sub/extra.bin"]
    );
    assert_eq!(
        m.outputs["out.txt"].blake3,
        blake3::hash(b"1.6\n").to_hex().to_string()
    );
    assert_eq!(m.info["total"], 1.6);
    assert_eq!(m.tool_version, TOOL_VERSION);
    // Forcing recomputes.
    let o3 = cache.ensure(&a, &[], &NoProgress, true).unwrap();
    assert_eq!((o3.action, runs(&a)), (Action::Computed, 2));
}

#[test]
fn parameter_change_recomputes_with_reason_and_sets_coexist() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let a = Toy::new("packing", 0.8);
    let k08 = cache
        .ensure(&a, &[], &NoProgress, false)
        .unwrap()
        .resolved
        .key;
    let b = Toy::new("packing", 0.7);
    let o = cache.ensure(&b, &[], &NoProgress, false).unwrap();
    assert_eq!(o.action, Action::Computed);
    assert_eq!(o.reasons, vec!["parameter packing.d changed 0.8 → 0.7"]);
    assert_ne!(o.resolved.key, k08);
    // Both parameter sets stay cached side by side.
    assert!(matches!(cache.check(&a, &[]).unwrap(), Freshness::Fresh(_)));
    assert!(matches!(cache.check(&b, &[]).unwrap(), Freshness::Fresh(_)));
    assert_eq!(cache.manifests("packing").len(), 2);
    // Going back reuses the first set without running it again.
    let back = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert_eq!((back.action, runs(&a)), (Action::Reused, 1));
}

#[test]
fn version_change_recomputes_with_reason() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let a = Toy::new("grains", 1.0);
    cache.ensure(&a, &[], &NoProgress, false).unwrap();
    let mut b = Toy::new("grains", 1.0);
    b.version = 2;
    let o = cache.ensure(&b, &[], &NoProgress, false).unwrap();
    assert_eq!(o.reasons, vec!["stage version changed 1 → 2"]);
}

#[test]
fn input_change_propagates_and_downstream_records_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let up = Toy::new("packing", 0.8);
    let down = Toy::new("dem", 10.0);
    let u1 = cache.ensure(&up, &[], &NoProgress, false).unwrap().resolved;
    let d1 = cache
        .ensure(&down, std::slice::from_ref(&u1), &NoProgress, false)
        .unwrap();
    assert_eq!(d1.resolved.manifest.inputs["packing"].key, u1.key);
    assert_eq!(
        std::fs::read_to_string(d1.resolved.file("out.txt")).unwrap(),
        "21.6\n"
    );
    let up2 = Toy::new("packing", 0.7);
    let u2 = cache
        .ensure(&up2, &[], &NoProgress, false)
        .unwrap()
        .resolved;
    let d2 = cache
        .ensure(&down, std::slice::from_ref(&u2), &NoProgress, false)
        .unwrap();
    assert_eq!(d2.action, Action::Computed);
    assert_eq!(
        d2.reasons,
        vec![format!("input packing changed ({} → {})", u1.key, u2.key)]
    );
    assert_eq!(d2.resolved.manifest.inputs["packing"].key, u2.key);
    // The dem for the old packing is still there and fresh.
    let d3 = cache.ensure(&down, &[u1], &NoProgress, false).unwrap();
    assert_eq!(d3.action, Action::Reused);
}

#[test]
fn corrupted_artifact_recomputes_with_reason() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let a = Toy::new("segment", 1.0);
    let r = cache.ensure(&a, &[], &NoProgress, false).unwrap().resolved;
    // Same size, different bytes.
    std::fs::write(r.file("sub/extra.bin"), [9u8, 9, 9]).unwrap();
    let o = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert_eq!(o.action, Action::Computed);
    assert_eq!(
        o.reasons,
        vec!["digest mismatch: sub/extra.bin (artifact bytes changed)"]
    );
    assert_eq!(
        std::fs::read(r.file("sub/extra.bin")).unwrap(),
        vec![1, 2, 3]
    );
    // Truncated and deleted files are caught too.
    std::fs::write(r.file("out.txt"), "1").unwrap();
    let o = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert!(
        o.reasons[0].starts_with("digest mismatch: out.txt (size 1 bytes"),
        "{:?}",
        o.reasons
    );
    std::fs::remove_file(r.file("out.txt")).unwrap();
    let o = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert_eq!(o.reasons, vec!["artifact missing: out.txt"]);
    // A broken manifest is a reason as well.
    std::fs::write(r.file(MANIFEST), "{").unwrap();
    let o = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert!(o.reasons[0].contains("is corrupt"), "{:?}", o.reasons);
    assert_eq!(runs(&a), 5);
}

#[test]
fn input_digest_mismatch_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let up = Toy::new("import", 1.0);
    let down = Toy::new("segment", 0.0);
    let u = cache.ensure(&up, &[], &NoProgress, false).unwrap().resolved;
    cache
        .ensure(&down, std::slice::from_ref(&u), &NoProgress, false)
        .unwrap();
    // Upstream was rewritten with other bytes under the same key (e.g. a nondeterministic
    // recomputation): the downstream stage must not trust its old result.
    let mut u2 = u.clone();
    u2.manifest.outputs.get_mut("out.txt").unwrap().blake3 = "00".repeat(32);
    let o = cache.ensure(&down, &[u2], &NoProgress, false).unwrap();
    assert_eq!(
        o.reasons,
        vec!["input digest mismatch: out.txt (from import)"]
    );
}

#[test]
fn leftover_temporary_directory_is_ignored_and_cleaned() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let a = Toy::new("dem", 1.0);
    let key = Cache::key(&a, &[]);
    // A killed run (pid that cannot exist) left a half-written output with a manifest-less
    // directory, and a trash directory.
    let sdir = cache.stage_dir("dem");
    let dead = sdir.join(format!(".tmp-{key}-4294967295"));
    std::fs::create_dir_all(&dead).unwrap();
    std::fs::write(dead.join("out.txt"), "garbage").unwrap();
    std::fs::create_dir_all(sdir.join(".trash-abc-4294967294")).unwrap();
    // Ours (alive) is never removed.
    let ours = sdir.join(format!(".tmp-x-{}", std::process::id()));
    std::fs::create_dir_all(&ours).unwrap();
    assert!(matches!(cache.check(&a, &[]).unwrap(), Freshness::Stale(_)));
    assert!(cache.manifests("dem").is_empty());
    let (cache, cleaned) = Cache::open(dir.path()).unwrap();
    assert_eq!(cleaned.len(), 2, "{cleaned:?}");
    assert!(!dead.exists() && ours.exists());
    let o = cache.ensure(&a, &[], &NoProgress, false).unwrap();
    assert_eq!(o.action, Action::Computed);
    assert_eq!(
        std::fs::read_to_string(o.resolved.file("out.txt")).unwrap(),
        "2\n"
    );
}

/// On a shared file system the writer of a temporary directory may be a process on another
/// machine, whose pid is dead here: its directory is kept while it holds the key's lock,
/// removed once the lock is free; `is_locked` tells the two apart.
#[test]
fn temporary_directory_of_a_lock_holder_elsewhere_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let key = Cache::key(&Toy::new("dem", 1.0), &[]);
    let sdir = cache.stage_dir("dem");
    let remote = sdir.join(format!(".tmp-{key}-0-4294967295"));
    std::fs::create_dir_all(&remote).unwrap();
    assert!(!cache.is_locked("dem", &key).unwrap());
    // The "other machine": a separate open file description holding the lock.
    let holder = cache.lock_key("dem", &key).unwrap();
    assert!(cache.is_locked("dem", &key).unwrap());
    let (_, cleaned) = Cache::open(dir.path()).unwrap();
    assert!(cleaned.is_empty() && remote.exists(), "{cleaned:?}");
    drop(holder);
    assert!(!cache.is_locked("dem", &key).unwrap());
    let (_, cleaned) = Cache::open(dir.path()).unwrap();
    assert_eq!(cleaned, vec![remote.clone()]);
    assert!(!remote.exists());
}

#[test]
fn failed_stage_leaves_nothing_behind() {
    struct Failing;
    impl Stage for Failing {
        fn name(&self) -> &str {
            "post"
        }
        fn version(&self) -> u32 {
            1
        }
        fn params(&self) -> Value {
            Value::Null
        }
        fn run(&self, _: &[Resolved], ctx: &StageContext) -> Result<Value> {
            std::fs::write(ctx.out_dir.join("half.csv"), "a,b\n")?;
            bail!("bad input field x")
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let e = format!(
        "{:#}",
        cache.ensure(&Failing, &[], &NoProgress, false).unwrap_err()
    );
    assert!(
        e.contains("stage post failed") && e.contains("bad input field x"),
        "{e}"
    );
    let left: Vec<_> = std::fs::read_dir(cache.stage_dir("post"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with(".partial-") && !n.starts_with(".lock-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// A parallel sweep: threads of one process asking for the same key compute it once; other
/// keys are computed concurrently; no temporary name is shared and nothing is left behind.
#[test]
fn concurrent_ensures_compute_each_key_once() {
    let dir = tempfile::tempdir().unwrap();
    let (cache, _) = Cache::open(dir.path()).unwrap();
    let delay = std::time::Duration::from_millis(50);
    let same = Toy {
        delay,
        ..Toy::new("dem", 3.0)
    };
    let others: Vec<Toy> = (0..4)
        .map(|i| Toy {
            delay,
            ..Toy::new("dem", 10.0 + i as f64)
        })
        .collect();
    let (cache, same) = (&cache, &same);
    let outcomes: Vec<Outcome> = std::thread::scope(|s| {
        let mut handles = Vec::new();
        for _ in 0..4 {
            handles.push(s.spawn(move || cache.ensure(same, &[], &NoProgress, false).unwrap()));
        }
        for t in &others {
            handles.push(s.spawn(move || cache.ensure(t, &[], &NoProgress, false).unwrap()));
        }
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(runs(same), 1, "one key, four threads: computed once");
    let computed = outcomes[..4]
        .iter()
        .filter(|o| o.action == Action::Computed)
        .count();
    assert_eq!(computed, 1, "the other three reused it");
    for (t, o) in others.iter().zip(&outcomes[4..]) {
        assert_eq!((runs(t), o.action), (1, Action::Computed));
        let text = std::fs::read_to_string(o.resolved.file("out.txt")).unwrap();
        assert_eq!(text, format!("{}\n", t.value * 2.0));
    }
    let names: Vec<String> = std::fs::read_dir(cache.stage_dir("dem"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with(".partial-") && !n.starts_with(".lock-"))
        .collect();
    assert_eq!(names.len(), 5, "{names:?}");
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    // Temporary-name suffixes differ between threads and end with the pid.
    let suffixes: Vec<String> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|_| s.spawn(|| (0..100).map(|_| unique_suffix()).collect::<Vec<_>>()))
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let distinct: std::collections::BTreeSet<&String> = suffixes.iter().collect();
    assert_eq!(distinct.len(), 400);
    let pid = std::process::id().to_string();
    assert!(suffixes
        .iter()
        .all(|x| x.rsplit('-').next() == Some(pid.as_str())));
}

#[test]
fn dates_format() {
    assert_eq!(rfc3339_from_unix(0), "1970-01-01T00:00:00Z");
    assert_eq!(rfc3339_from_unix(951_782_400), "2000-02-29T00:00:00Z");
    assert_eq!(rfc3339_from_unix(1_798_761_599), "2026-12-31T23:59:59Z");
}

//! The stage cache (design.md §2): one directory per (stage, parameter set, inputs), verified by
//! content digests, written atomically.
//!
//! Layout of a run directory:
//! ```text
//! <workdir>/stages/<stage>/<key>/manifest.json     one finished computation of a stage
//! <workdir>/stages/<stage>/<key>/<artifact files>
//! <workdir>/stages/<stage>/.tmp-<key>-<seq>-<pid>/ being written (ignored; cleaned once its key's lock is free)
//! <workdir>/stages/<stage>/.partial-<key>/         checkpoints of an unfinished run of <key>
//! ```
//! `<key>` = first 16 hex digits of blake3(stage name, [`Stage::version`], canonical parameters,
//! input stage keys). A stage is reused only if its manifest matches and every output file's
//! blake3 digest verifies; otherwise it is recomputed and the reasons are returned to the user.
//!
//! Concurrency: temporary names carry a per-process sequence number before the pid
//! ([`unique_suffix`]), so threads of one process (a parallel sweep) never share one; and
//! [`Cache::ensure`] holds, per output directory, an in-process lock and then an exclusive file
//! lock on `<workdir>/stages/<stage>/.lock-<key>` ([`std::fs::File::lock`]; the kernel drops it
//! when the process dies, even by `kill -9`). So two threads, or two snowpen processes on one
//! workdir (two terminals, array tasks on a shared file system with working `flock`), asking
//! for the same key compute it once: the others wait, then reuse it. Different keys run fully
//! in parallel.

use crate::config::{canonical_string, diff_params};
use crate::interrupt;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use snowpen_core::Progress;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

static SEQUENCE: AtomicU64 = AtomicU64::new(0);

/// `<seq>-<pid>`: a suffix for temporary names that is unique among the threads of this
/// process and between processes. The pid comes last, where [`Cache::clean_leftovers`] reads it.
pub fn unique_suffix() -> String {
    let seq = SEQUENCE.fetch_add(1, Ordering::Relaxed);
    format!("{seq}-{}", std::process::id())
}

/// In-process locks, one per stage output directory (see [`Cache::ensure`]).
static KEY_LOCKS: Mutex<BTreeMap<PathBuf, Arc<Mutex<()>>>> = Mutex::new(BTreeMap::new());

fn key_lock(dir: &Path) -> Arc<Mutex<()>> {
    let mut map = KEY_LOCKS.lock().unwrap_or_else(|p| p.into_inner());
    map.entry(dir.to_path_buf()).or_default().clone()
}

/// Number of stages being computed right now in this process (for the peak-memory figure).
static COMPUTING: AtomicUsize = AtomicUsize::new(0);

/// Counts one computing stage while alive; the first one resets the peak-memory counter.
struct ComputingGuard;

impl ComputingGuard {
    fn enter() -> Self {
        if COMPUTING.fetch_add(1, Ordering::SeqCst) == 0 {
            reset_peak_memory();
        }
        ComputingGuard
    }
}

impl Drop for ComputingGuard {
    fn drop(&mut self) {
        COMPUTING.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Version of this tool, recorded in every manifest.
pub const TOOL_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Name of the manifest file in every stage output directory.
pub const MANIFEST: &str = "manifest.json";

/// A cached computation: a name, a code version, canonical parameters and a pure `run`.
///
/// Inputs are the finished outputs of upstream stages ([`Resolved`]); a stage reads its input
/// artifacts from their directories and writes its own files into `ctx.out_dir`.
pub trait Stage: Sync {
    /// Stage name (directory name under `stages/`).
    fn name(&self) -> &str;
    /// Code version of the stage (the `STAGE_VERSION` of its crate, combined with the driver's
    /// storage version); a change invalidates cached outputs.
    fn version(&self) -> u32;
    /// Canonical parameters (as JSON; keys are sorted when hashed).
    fn params(&self) -> Value;
    /// Computes the outputs into `ctx.out_dir`. Returns a small JSON summary kept in the manifest.
    fn run(&self, inputs: &[Resolved], ctx: &StageContext) -> Result<Value>;
}

/// Where and how a stage runs.
pub struct StageContext<'a> {
    /// Empty directory the stage writes its outputs into (renamed into place afterwards).
    pub out_dir: &'a Path,
    /// Directory that survives an interrupted run of the same key (checkpoints); removed
    /// after the stage completes.
    pub scratch_dir: &'a Path,
    /// Progress sink (a bar in the CLI).
    pub progress: &'a dyn Progress,
}

/// Digest record of one output file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileRecord {
    /// blake3 digest, hex.
    pub blake3: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// Which computation of an upstream stage was used, and what its files were.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    /// Key of the upstream stage output directory.
    pub key: String,
    /// Digests of the upstream files at the time of use.
    pub digests: BTreeMap<String, String>,
}

/// `manifest.json` of one stage output directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Stage name.
    pub stage: String,
    /// Cache key (directory name).
    pub key: String,
    /// Stage code version.
    pub stage_version: u32,
    /// Canonical parameters.
    pub params: Value,
    /// Upstream stages used, by stage name.
    pub inputs: BTreeMap<String, InputRecord>,
    /// Output files (paths relative to the directory, `/`-separated) and their digests.
    pub outputs: BTreeMap<String, FileRecord>,
    /// Wall time of the computation [s].
    pub wall_time_s: f64,
    /// Peak resident memory of the process during the stage [bytes] (Linux VmHWM), if known.
    /// When stages run concurrently (a parallel sweep) it is the process peak since the first of
    /// them started, so it includes the others.
    pub peak_memory_bytes: Option<u64>,
    /// Version of snowpen that wrote it.
    pub tool_version: String,
    /// When it finished (UTC, RFC 3339).
    pub date_utc: String,
    /// Stage-specific summary (counts, key numbers).
    pub info: Value,
}

/// A finished, verified stage output.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// Stage name.
    pub stage: String,
    /// Cache key.
    pub key: String,
    /// Its directory.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

impl Resolved {
    /// Path of one of its output files.
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// Freshness of a stage for given parameters and inputs.
#[derive(Debug, Clone)]
pub enum Freshness {
    /// Cached and verified.
    Fresh(Box<Resolved>),
    /// Must be (re)computed, for these reasons.
    Stale(Vec<String>),
}

/// What [`Cache::ensure`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// The cached output was verified and reused.
    Reused,
    /// The stage was computed now.
    Computed,
}

/// Result of [`Cache::ensure`].
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The output now in the cache.
    pub resolved: Resolved,
    /// Reused or computed.
    pub action: Action,
    /// Why it was computed (empty when reused).
    pub reasons: Vec<String>,
}

/// A run directory's stage cache.
#[derive(Debug, Clone)]
pub struct Cache {
    root: PathBuf,
}

impl Cache {
    /// Opens (creating if needed) the cache under `workdir`, and removes temporary directories
    /// left by killed runs (returns what was removed).
    pub fn open(workdir: &Path) -> Result<(Self, Vec<PathBuf>)> {
        let root = workdir.join("stages");
        std::fs::create_dir_all(&root)
            .with_context(|| format!("cannot create run directory {}", root.display()))?;
        let cache = Self { root };
        let cleaned = cache.clean_leftovers()?;
        Ok((cache, cleaned))
    }

    /// The `stages/` directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The directory of one stage.
    pub fn stage_dir(&self, stage: &str) -> PathBuf {
        self.root.join(stage)
    }

    /// Removes `.tmp-*` / `.trash-*` directories whose writing process is gone.
    pub fn clean_leftovers(&self) -> Result<Vec<PathBuf>> {
        let mut removed = Vec::new();
        let me = std::process::id();
        for stage in read_dir_sorted(&self.root)? {
            if !stage.is_dir() {
                continue;
            }
            for entry in read_dir_sorted(&stage)? {
                let name = file_name(&entry);
                if !(name.starts_with(".tmp-") || name.starts_with(".trash-")) {
                    continue;
                }
                // The writer of `.tmp-<key>-…` / `.trash-<key>-…` holds the key's lock while the
                // directory exists; on a shared file system it may be a process on another
                // machine (whose pid means nothing here), so the lock decides, not the pid.
                let key = name
                    .trim_start_matches(".tmp-")
                    .trim_start_matches(".trash-")
                    .split('-')
                    .next()
                    .unwrap_or_default();
                let _held = match self.try_lock_key(&stage, key)? {
                    Some(f) => f,
                    None => continue,
                };
                let pid = name.rsplit('-').next().and_then(|p| p.parse::<u32>().ok());
                if pid == Some(me) {
                    continue;
                }
                // Listed before the lock was ours: meanwhile its writer may have committed it
                // (renamed it into place), or another process may have cleaned it.
                match std::fs::remove_dir_all(&entry) {
                    Ok(()) => removed.push(entry),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => {
                        return Err(e).with_context(|| {
                            format!(
                                "cannot remove leftover temporary directory {}",
                                entry.display()
                            )
                        })
                    }
                }
            }
        }
        Ok(removed)
    }

    /// The cache key of `stage` with these inputs.
    pub fn key(stage: &dyn Stage, inputs: &[Resolved]) -> String {
        let mut input_keys: Vec<(String, String)> = inputs
            .iter()
            .map(|r| (r.stage.clone(), r.key.clone()))
            .collect();
        input_keys.sort();
        let doc = serde_json::json!({
            "stage": stage.name(),
            "version": stage.version(),
            "params": stage.params(),
            "inputs": input_keys,
        });
        let hash = blake3::hash(canonical_string(&doc).as_bytes());
        hash.to_hex()[..16].to_string()
    }

    /// Is `stage` (with these inputs) cached and intact? If not, why.
    pub fn check(&self, stage: &dyn Stage, inputs: &[Resolved]) -> Result<Freshness> {
        let key = Self::key(stage, inputs);
        let dir = self.stage_dir(stage.name()).join(&key);
        if !dir.is_dir() {
            return Ok(Freshness::Stale(self.why_new_key(stage, inputs)));
        }
        let manifest = match read_manifest(&dir) {
            Ok(m) => m,
            Err(e) => return Ok(Freshness::Stale(vec![format!("{e:#}")])),
        };
        let mut reasons = Vec::new();
        if manifest.stage != stage.name() || manifest.key != key {
            reasons.push(format!(
                "manifest in {} names {}/{}, expected {}/{key}",
                dir.display(),
                manifest.stage,
                manifest.key,
                stage.name()
            ));
        }
        if manifest.stage_version != stage.version() {
            reasons.push(format!(
                "stage version changed {} → {}",
                manifest.stage_version,
                stage.version()
            ));
        }
        reasons.extend(diff_params(stage.name(), &manifest.params, &stage.params()));
        reasons.extend(input_reasons(&manifest, inputs));
        if reasons.is_empty() {
            reasons.extend(verify_outputs(&dir, &manifest));
        }
        if reasons.is_empty() {
            Ok(Freshness::Fresh(Box::new(Resolved {
                stage: stage.name().to_string(),
                key,
                dir,
                manifest,
            })))
        } else {
            Ok(Freshness::Stale(reasons))
        }
    }

    /// Reasons a key has no directory yet: differences from the newest other computation of
    /// the same stage.
    fn why_new_key(&self, stage: &dyn Stage, inputs: &[Resolved]) -> Vec<String> {
        let Some(prev) = self.latest_manifest(stage.name()) else {
            return vec!["not computed yet".to_string()];
        };
        let mut reasons = Vec::new();
        if prev.stage_version != stage.version() {
            reasons.push(format!(
                "stage version changed {} → {}",
                prev.stage_version,
                stage.version()
            ));
        }
        reasons.extend(diff_params(stage.name(), &prev.params, &stage.params()));
        for r in inputs {
            match prev.inputs.get(&r.stage) {
                Some(rec) if rec.key == r.key => {}
                Some(rec) => reasons.push(format!(
                    "input {} changed ({} → {})",
                    r.stage, rec.key, r.key
                )),
                None => reasons.push(format!("new input {}", r.stage)),
            }
        }
        if reasons.is_empty() {
            reasons.push("no cached output for this parameter set".to_string());
        }
        reasons
    }

    /// The most recently finished manifest of `stage` (by date, then key), if any.
    pub fn latest_manifest(&self, stage: &str) -> Option<Manifest> {
        self.manifests(stage)
            .into_iter()
            .max_by(|a, b| (&a.date_utc, &a.key).cmp(&(&b.date_utc, &b.key)))
    }

    /// All readable manifests of `stage`.
    pub fn manifests(&self, stage: &str) -> Vec<Manifest> {
        let Ok(entries) = read_dir_sorted(&self.stage_dir(stage)) else {
            return Vec::new();
        };
        entries
            .iter()
            .filter(|p| !file_name(p).starts_with('.'))
            .filter_map(|p| read_manifest(p).ok())
            .collect()
    }

    /// Returns the cached output of `stage` if fresh, otherwise computes it (atomically) and
    /// returns why. `force` recomputes even a fresh output.
    ///
    /// Threads of one process asking for the same key are serialised: the first computes, the
    /// others then find it fresh.
    pub fn ensure(
        &self,
        stage: &dyn Stage,
        inputs: &[Resolved],
        progress: &dyn Progress,
        force: bool,
    ) -> Result<Outcome> {
        let key = Self::key(stage, inputs);
        let lock = key_lock(&self.stage_dir(stage.name()).join(&key));
        let _held = lock.lock().unwrap_or_else(|p| p.into_inner());
        let _file_lock = self.lock_key(stage.name(), &key)?;
        let mut reasons = match self.check(stage, inputs)? {
            Freshness::Fresh(resolved) if !force => {
                return Ok(Outcome {
                    resolved: *resolved,
                    action: Action::Reused,
                    reasons: Vec::new(),
                })
            }
            Freshness::Fresh(_) => vec!["recomputation requested".to_string()],
            Freshness::Stale(r) => r,
        };
        reasons.dedup();
        let resolved = self.compute(stage, inputs, progress)?;
        Ok(Outcome {
            resolved,
            action: Action::Computed,
            reasons,
        })
    }

    /// Takes the exclusive file lock of key `key` in stage directory `sdir` if nobody holds it
    /// (`None`: another process, or another thread of this one, holds it).
    fn try_lock_key(&self, sdir: &Path, key: &str) -> Result<Option<std::fs::File>> {
        let path = sdir.join(format!(".lock-{key}"));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("cannot open lock file {}", path.display()))?;
        match f.try_lock() {
            Ok(()) => Ok(Some(f)),
            Err(std::fs::TryLockError::WouldBlock) => Ok(None),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(e).with_context(|| format!("cannot lock {}", path.display()))
            }
        }
    }

    /// Whether some process (here or on another machine sharing the file system) holds the lock
    /// of `stage`/`key` right now, i.e. is checking or computing it.
    pub fn is_locked(&self, stage: &str, key: &str) -> Result<bool> {
        let sdir = self.stage_dir(stage);
        if !sdir.join(format!(".lock-{key}")).exists() {
            return Ok(false);
        }
        Ok(self.try_lock_key(&sdir, key)?.is_none())
    }

    /// The directory that keeps the checkpoints of an unfinished computation of `stage`/`key`.
    pub fn partial_dir(&self, stage: &str, key: &str) -> PathBuf {
        self.stage_dir(stage).join(format!(".partial-{key}"))
    }

    /// Takes the exclusive file lock of one key (blocking until another process releases it);
    /// released when the returned file is dropped or the process ends.
    fn lock_key(&self, stage: &str, key: &str) -> Result<std::fs::File> {
        let sdir = self.stage_dir(stage);
        std::fs::create_dir_all(&sdir)
            .with_context(|| format!("cannot create {}", sdir.display()))?;
        let path = sdir.join(format!(".lock-{key}"));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("cannot open lock file {}", path.display()))?;
        f.lock()
            .with_context(|| format!("cannot lock {}", path.display()))?;
        Ok(f)
    }

    /// Runs the stage into a temporary directory and commits it with a rename.
    fn compute(
        &self,
        stage: &dyn Stage,
        inputs: &[Resolved],
        progress: &dyn Progress,
    ) -> Result<Resolved> {
        let key = Self::key(stage, inputs);
        let sdir = self.stage_dir(stage.name());
        std::fs::create_dir_all(&sdir)
            .with_context(|| format!("cannot create {}", sdir.display()))?;
        let suffix = unique_suffix();
        let tmp = sdir.join(format!(".tmp-{key}-{suffix}"));
        let scratch = sdir.join(format!(".partial-{key}"));
        let final_dir = sdir.join(&key);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("cannot clear {}", tmp.display()))?;
        }
        std::fs::create_dir_all(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        std::fs::create_dir_all(&scratch)
            .with_context(|| format!("cannot create {}", scratch.display()))?;

        let computing = ComputingGuard::enter();
        let t0 = Instant::now();
        let ctx = StageContext {
            out_dir: &tmp,
            scratch_dir: &scratch,
            progress,
        };
        let info = match stage.run(inputs, &ctx) {
            Ok(info) => info,
            Err(e) => {
                let _ = std::fs::remove_dir_all(&tmp);
                return Err(e.context(format!("stage {} failed", stage.name())));
            }
        };
        let wall_time_s = t0.elapsed().as_secs_f64();
        let peak_memory_bytes = peak_memory_bytes();
        drop(computing);

        let mut outputs = BTreeMap::new();
        for rel in list_files(&tmp)? {
            if rel == MANIFEST {
                bail!(
                    "stage {} wrote a file named {MANIFEST}, which is reserved",
                    stage.name()
                );
            }
            outputs.insert(rel.clone(), file_record(&tmp.join(&rel))?);
        }
        let manifest = Manifest {
            stage: stage.name().to_string(),
            key: key.clone(),
            stage_version: stage.version(),
            params: stage.params(),
            inputs: inputs
                .iter()
                .map(|r| {
                    let digests = r
                        .manifest
                        .outputs
                        .iter()
                        .map(|(f, rec)| (f.clone(), rec.blake3.clone()))
                        .collect();
                    (
                        r.stage.clone(),
                        InputRecord {
                            key: r.key.clone(),
                            digests,
                        },
                    )
                })
                .collect(),
            outputs,
            wall_time_s,
            peak_memory_bytes,
            tool_version: TOOL_VERSION.to_string(),
            date_utc: utc_now_rfc3339(),
            info,
        };
        write_atomic(
            &tmp.join(MANIFEST),
            serde_json::to_string_pretty(&manifest)?.as_bytes(),
        )?;
        sync_dir(&tmp);

        interrupt::critical(|| -> Result<()> {
            // Test hold points (`snowpen_core::hold`): kill -9 just before and just after the
            // rename that publishes the output.
            let hold =
                |when: &str| snowpen_core::hold::point(&format!("{when}:{}", stage.name()), 0);
            hold("commit-before");
            if final_dir.exists() {
                let trash = sdir.join(format!(".trash-{key}-{suffix}"));
                std::fs::rename(&final_dir, &trash).with_context(|| {
                    format!("cannot move stale {} out of the way", final_dir.display())
                })?;
                std::fs::rename(&tmp, &final_dir)
                    .with_context(|| format!("cannot commit {}", final_dir.display()))?;
                let _ = std::fs::remove_dir_all(&trash);
            } else if let Err(e) = std::fs::rename(&tmp, &final_dir) {
                // Another process may have committed the same key meanwhile: keep theirs.
                if read_manifest(&final_dir).is_ok() {
                    let _ = std::fs::remove_dir_all(&tmp);
                } else {
                    return Err(e)
                        .with_context(|| format!("cannot commit {}", final_dir.display()));
                }
            }
            sync_dir(&sdir);
            hold("commit-after");
            let _ = std::fs::remove_dir_all(&scratch);
            Ok(())
        })?;
        let manifest = read_manifest(&final_dir)?;
        Ok(Resolved {
            stage: stage.name().to_string(),
            key,
            dir: final_dir,
            manifest,
        })
    }
}

fn input_reasons(manifest: &Manifest, inputs: &[Resolved]) -> Vec<String> {
    let mut reasons = Vec::new();
    for r in inputs {
        let Some(rec) = manifest.inputs.get(&r.stage) else {
            reasons.push(format!("new input {}", r.stage));
            continue;
        };
        if rec.key != r.key {
            reasons.push(format!(
                "input {} changed ({} → {})",
                r.stage, rec.key, r.key
            ));
            continue;
        }
        for (file, digest) in &rec.digests {
            match r.manifest.outputs.get(file) {
                Some(now) if &now.blake3 == digest => {}
                Some(_) => {
                    reasons.push(format!("input digest mismatch: {file} (from {})", r.stage))
                }
                None => reasons.push(format!("input file gone: {file} (from {})", r.stage)),
            }
        }
    }
    for name in manifest.inputs.keys() {
        if !inputs.iter().any(|r| &r.stage == name) {
            reasons.push(format!("input {name} no longer used"));
        }
    }
    reasons
}

/// Checks every output file of a manifest against its digest; returns the problems.
pub fn verify_outputs(dir: &Path, manifest: &Manifest) -> Vec<String> {
    let mut problems = Vec::new();
    for (rel, rec) in &manifest.outputs {
        let path = dir.join(rel);
        match std::fs::metadata(&path) {
            Err(_) => problems.push(format!("artifact missing: {rel}")),
            Ok(m) if m.len() != rec.bytes => problems.push(format!(
                "digest mismatch: {rel} (size {} bytes, manifest says {})",
                m.len(),
                rec.bytes
            )),
            Ok(_) => match digest_file(&path) {
                Ok(d) if d == rec.blake3 => {}
                Ok(_) => problems.push(format!("digest mismatch: {rel} (artifact bytes changed)")),
                Err(e) => problems.push(format!("cannot read artifact {rel}: {e}")),
            },
        }
    }
    problems
}

/// Reads `dir/manifest.json`.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("manifest missing or unreadable: {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("manifest {} is corrupt", path.display()))
}

/// blake3 digest (hex) of a file's bytes.
pub fn digest_file(path: &Path) -> std::io::Result<String> {
    let f = std::fs::File::open(path)?;
    let mut h = blake3::Hasher::new();
    h.update_reader(std::io::BufReader::with_capacity(1 << 20, f))?;
    Ok(h.finalize().to_hex().to_string())
}

fn file_record(path: &Path) -> Result<FileRecord> {
    let bytes = std::fs::metadata(path)
        .with_context(|| format!("cannot stat {}", path.display()))?
        .len();
    let blake3 = digest_file(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(FileRecord { blake3, bytes })
}

/// Writes a file atomically (temporary sibling, fsync, rename) so readers see old or new bytes.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let tmp = path.with_extension(format!("part-{}", unique_suffix()));
    {
        let mut f = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        f.sync_all().ok();
    }
    interrupt::critical(|| std::fs::rename(&tmp, path))
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
}

fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// Files under `dir`, recursively, as sorted `/`-separated relative paths.
pub fn list_files(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    fn walk(base: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
        for p in read_dir_sorted(dir)? {
            if p.is_dir() {
                walk(base, &p, out)?;
            } else {
                let rel = p.strip_prefix(base).unwrap_or(&p);
                let parts: Vec<String> = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                out.push(parts.join("/"));
            }
        }
        Ok(())
    }
    walk(dir, dir, &mut out)?;
    out.sort();
    Ok(out)
}

fn read_dir_sorted(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Resets the kernel's peak-RSS counter for this process (Linux ≥ 4.0), so that the next
/// [`peak_memory_bytes`] reports the peak of the work in between.
pub fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident set size of this process [bytes] (VmHWM), if the platform reports it.
pub fn peak_memory_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Current UTC time as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    rfc3339_from_unix(secs)
}

/// Formats seconds since the Unix epoch as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian).
pub fn rfc3339_from_unix(secs: i64) -> String {
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Civil-from-days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        sod / 3600,
        (sod / 60) % 60,
        sod % 60
    )
}

#[cfg(test)]
mod tests {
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
}

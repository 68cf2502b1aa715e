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

mod files;

pub use files::{
    digest_file, list_files, peak_memory_bytes, reset_peak_memory, rfc3339_from_unix,
    utc_now_rfc3339, write_atomic,
};
use files::{file_name, file_record, read_dir_sorted, sync_dir};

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

#[cfg(test)]
mod tests;

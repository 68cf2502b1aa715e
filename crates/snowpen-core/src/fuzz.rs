//! Deterministic input fuzzing shared by the reader tests of every crate (`tests/fuzz_inputs.rs`
//! of snowpen-volume, -post, -packing and the driver's configuration).
//!
//! - [`FuzzRng`]: a seeded generator (SplitMix64), so a run is the same on every machine;
//! - [`mutate_bytes`] / [`mutate_text`]: bit flips, truncations, extreme numbers (0, −0, 1e300,
//!   NaN, subnormal, …), huge dimensions, duplicated or missing lines and fields;
//! - [`Fuzzer`]: runs each case on its own thread under a time limit (a case that does not
//!   finish is a hang and fails the run), catches panics, keeps every failing input under a
//!   directory that survives the test, and records the slowest case and the peak memory.
//!
//! It is test support: the readers themselves never depend on it.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// `n` cases, times the whole number in the environment variable `SNOWPEN_FUZZ_SCALE` (default
/// 1): longer runs outside CI, e.g. `SNOWPEN_FUZZ_SCALE=100`.
pub fn cases(n: usize) -> usize {
    let scale = std::env::var("SNOWPEN_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.trim().parse::<usize>().ok())
        .unwrap_or(1)
        .max(1);
    n.saturating_mul(scale)
}

/// The seed `base`, mixed with the whole number in `SNOWPEN_FUZZ_SEED` if set (other streams of
/// mutations for longer runs; the default run is the same everywhere).
pub fn seed(base: u64) -> u64 {
    match std::env::var("SNOWPEN_FUZZ_SEED")
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
    {
        Some(extra) => base ^ extra.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        None => base,
    }
}

/// A small seeded generator (SplitMix64): deterministic and portable.
#[derive(Debug, Clone)]
pub struct FuzzRng(u64);

impl FuzzRng {
    /// A generator with this seed.
    pub fn new(seed: u64) -> Self {
        FuzzRng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (0 for `n = 0`).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }

    /// One element of a non-empty slice.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Extreme numbers written as text: zero and negative zero, huge, tiny, subnormal, non-finite,
/// just past integer limits, and not-quite numbers.
pub const EXTREME_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-0.0",
    "1e300",
    "-1e300",
    "1e17",
    "1e-300",
    "4.9e-324",
    "2.2250738585072014e-308",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "-1",
    "4294967295",
    "4294967296",
    "18446744073709551616",
    "-2147483649",
    "0x10",
    "1,5",
    "",
    " ",
    "1e",
    "--1",
];

/// Extreme 4-byte patterns (little- or big-endian dimensions, counts, offsets and floats).
pub const EXTREME_WORDS: &[[u8; 4]] = &[
    [0xFF; 4],
    [0x7F, 0xFF, 0xFF, 0xFF],
    [0xFF, 0xFF, 0xFF, 0x7F],
    [0x00; 4],
    [0x80, 0x00, 0x00, 0x00],
    [0x00, 0x00, 0x00, 0x80],
    [0x7F, 0x80, 0x00, 0x00], // f32 +inf (BE)
    [0x00, 0x00, 0x80, 0x7F], // f32 +inf (LE)
    [0x7F, 0xC0, 0x00, 0x00], // f32 NaN (BE)
    [0x00, 0x00, 0xC0, 0x7F], // f32 NaN (LE)
    [0x00, 0x00, 0x00, 0x01], // f32 subnormal (BE)
    [0x01, 0x00, 0x00, 0x00], // f32 subnormal (LE)
    [0x00, 0x01, 0x00, 0x00],
    [0x00, 0x00, 0x01, 0x00],
];

/// One random mutation of a binary file: bit flips, an extreme word in the first 1 KiB
/// (headers, tags, sizes), a truncation, a random byte, a removed or duplicated range.
pub fn mutate_bytes(orig: &[u8], rng: &mut FuzzRng) -> Vec<u8> {
    let mut b = orig.to_vec();
    if b.is_empty() {
        return vec![rng.next_u64() as u8];
    }
    match rng.below(7) {
        0 => {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
        }
        1 | 2 => {
            let head = b.len().min(1024);
            if head >= 4 {
                let i = rng.below(head - 3);
                let w: &[u8; 4] = rng.pick(EXTREME_WORDS);
                b[i..i + 4].copy_from_slice(w);
            }
        }
        3 => b.truncate(rng.below(b.len())),
        4 => {
            let i = rng.below(b.len());
            b[i] = rng.next_u64() as u8;
        }
        5 => {
            let i = rng.below(b.len());
            let n = 1 + rng.below(64.min(b.len() - i));
            b.drain(i..i + n);
        }
        _ => {
            let i = rng.below(b.len());
            let n = 1 + rng.below(64.min(b.len() - i));
            let dup: Vec<u8> = b[i..i + n].to_vec();
            b.splice(i..i, dup);
        }
    }
    b
}

/// One random mutation of a text file (CSV, TOML, headers): a number replaced by an extreme
/// one, a line duplicated, removed or swapped, a field added or removed, a truncation, or a
/// byte-level mutation.
pub fn mutate_text(orig: &str, rng: &mut FuzzRng) -> Vec<u8> {
    let mut lines: Vec<String> = orig.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return mutate_bytes(orig.as_bytes(), rng);
    }
    let li = rng.below(lines.len());
    match rng.below(9) {
        0..=2 => {
            // Replace one number-like token of a line by an extreme number.
            let tokens = number_spans(&lines[li]);
            if let Some(&(a, z)) = tokens.get(rng.below(tokens.len().max(1))) {
                let rep = *rng.pick(EXTREME_NUMBERS);
                lines[li].replace_range(a..z, rep);
            } else {
                let x: &&str = rng.pick(EXTREME_NUMBERS);
                lines[li].push_str(x);
            }
        }
        3 => {
            let l = lines[li].clone();
            lines.insert(li, l);
        }
        4 => {
            lines.remove(li);
        }
        5 => {
            let lj = rng.below(lines.len());
            lines.swap(li, lj);
        }
        6 => {
            // Add or remove a field (comma or whitespace separated).
            if rng.below(2) == 0 {
                lines[li].push(',');
                let x: &&str = rng.pick(EXTREME_NUMBERS);
                lines[li].push_str(x);
            } else if let Some(p) = lines[li].rfind([',', ' ']) {
                lines[li].truncate(p);
            }
        }
        7 => {
            let mut s = lines.join("\n");
            let cut = rng.below(s.len() + 1);
            while !s.is_char_boundary(cut.min(s.len())) {
                s.pop();
            }
            s.truncate(cut.min(s.len()));
            return s.into_bytes();
        }
        _ => return mutate_bytes(orig.as_bytes(), rng),
    }
    let mut s = lines.join("\n");
    s.push('\n');
    s.into_bytes()
}

/// Byte ranges of the number-like tokens of a line (digits, signs, `.`, `e`).
fn number_spans(line: &str) -> Vec<(usize, usize)> {
    let b = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut a = i;
            if a > 0 && b[a - 1] == b'-' {
                a -= 1;
            }
            let mut z = i;
            while z < b.len()
                && (b[z].is_ascii_digit() || matches!(b[z], b'.' | b'e' | b'E' | b'-' | b'+'))
            {
                z += 1;
            }
            out.push((a, z));
            i = z;
        } else {
            i += 1;
        }
    }
    out
}

/// What one fuzz case did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// The input was accepted and its result passed its own check.
    Accepted,
    /// The input was refused with a good error message.
    Rejected,
    /// A requirement was broken (bad message, accepted result failing its check, …).
    Failed(String),
}

/// Counts of one fuzz target.
#[derive(Debug, Clone, Default)]
pub struct TargetStats {
    /// Cases run.
    pub cases: usize,
    /// Inputs accepted (result checked).
    pub accepted: usize,
    /// Inputs refused with a good message.
    pub rejected: usize,
    /// Panics.
    pub panics: usize,
    /// Cases over the time limit.
    pub hangs: usize,
    /// Other failures (messages, checks).
    pub failures: usize,
    /// Longest case.
    pub slowest: Duration,
    /// Peak resident memory of the process while this target's cases ran [KiB] (Linux: the
    /// peak is reset when the worker turns to another target), if known.
    pub peak_rss_kib: Option<u64>,
}

/// One queued case.
struct Pending {
    target: String,
    label: String,
    owned: Vec<PathBuf>,
    run: Box<dyn FnOnce() -> Verdict + Send>,
}

/// What a worker reports per case: (index in the batch, verdict or panic message, time, peak
/// resident memory since the worker turned to this case's target [KiB]).
type Done = (usize, Result<Verdict, String>, Duration, Option<u64>);

/// Cases run per batch on one worker thread.
const BATCH: usize = 256;

/// Runs fuzz cases under a time limit, counting outcomes per target and keeping failing
/// inputs. Call [`Fuzzer::finish`] at the end: it panics with every failure found.
///
/// Cases are queued and run in batches on a worker thread, one after the other; a watchdog
/// (the calling thread) fails a case that runs longer than the limit as a hang, abandons that
/// worker and goes on with a new one. Panics are caught per case.
pub struct Fuzzer {
    limit: Duration,
    keep_dir: PathBuf,
    pending: Vec<Pending>,
    targets: Vec<(String, TargetStats)>,
    problems: Vec<String>,
    slowest: (Duration, String),
    /// Target of the last case run (a new worker resets the peak memory only on a change).
    last_target: Option<String>,
}

impl Fuzzer {
    /// A fuzzer whose cases must each finish within `limit`; failing inputs are copied into
    /// `keep_dir` (created on the first failure; it is not removed).
    pub fn new(limit: Duration, keep_dir: &Path) -> Self {
        Fuzzer {
            limit,
            keep_dir: keep_dir.to_path_buf(),
            pending: Vec::new(),
            targets: Vec::new(),
            problems: Vec::new(),
            slowest: (Duration::ZERO, String::new()),
            last_target: None,
        }
    }

    /// Queues one case of `target`. `owned` is the directory (or file) holding what the case
    /// reads: it is copied to the keep directory if the case fails, and removed after it (an
    /// empty path owns nothing). `case` returns its verdict.
    pub fn case(
        &mut self,
        target: &str,
        label: &str,
        owned: &Path,
        case: impl FnOnce() -> Verdict + Send + 'static,
    ) {
        self.pending.push(Pending {
            target: target.to_string(),
            label: label.to_string(),
            owned: if owned.as_os_str().is_empty() {
                Vec::new()
            } else {
                vec![owned.to_path_buf()]
            },
            run: Box::new(case),
        });
        if self.pending.len() >= BATCH {
            self.flush();
        }
    }

    /// Runs the queued cases.
    fn flush(&mut self) {
        let batch: Vec<Pending> = std::mem::take(&mut self.pending);
        let mut meta = Vec::with_capacity(batch.len());
        let mut runs = std::collections::VecDeque::with_capacity(batch.len());
        for (i, p) in batch.into_iter().enumerate() {
            runs.push_back((i, p.target.clone(), p.run));
            meta.push((p.target, p.label, p.owned));
        }
        let queue = std::sync::Arc::new(std::sync::Mutex::new(runs));
        #[allow(clippy::type_complexity)]
        let mut results: Vec<Option<(Result<Verdict, String>, Duration, Option<u64>)>> =
            (0..meta.len()).map(|_| None).collect();
        while results.iter().any(Option::is_none) {
            // A worker takes cases one by one; `current` tells the watchdog what it runs.
            let current = std::sync::Arc::new(std::sync::Mutex::new(None::<(usize, Instant)>));
            let (tx, rx) = mpsc::channel::<Done>();
            {
                let (queue, current) = (queue.clone(), current.clone());
                let mut last_target = self.last_target.clone();
                std::thread::spawn(move || loop {
                    let next = queue.lock().unwrap_or_else(|p| p.into_inner()).pop_front();
                    let Some((i, target, run)) = next else { break };
                    if last_target.as_deref() != Some(target.as_str()) {
                        // Peak memory per target: reset the process's peak (Linux).
                        let _ = std::fs::write("/proc/self/clear_refs", "5");
                        last_target = Some(target);
                    }
                    let t0 = Instant::now();
                    *current.lock().unwrap_or_else(|p| p.into_inner()) = Some((i, t0));
                    let r =
                        std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).map_err(|p| {
                            p.downcast_ref::<String>()
                                .cloned()
                                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                                .unwrap_or_default()
                        });
                    *current.lock().unwrap_or_else(|p| p.into_inner()) = None;
                    if tx.send((i, r, t0.elapsed(), peak_rss_kib())).is_err() {
                        break;
                    }
                });
            }
            loop {
                match rx.recv_timeout(Duration::from_millis(50)) {
                    Ok((i, r, took, peak)) => results[i] = Some((r, took, peak)),
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        let cur = *current.lock().unwrap_or_else(|p| p.into_inner());
                        if let Some((i, t0)) = cur {
                            if t0.elapsed() > self.limit {
                                // Abandon this worker (it is stuck in case i).
                                results[i] = Some((
                                    Ok(Verdict::Failed(format!(
                                        "did not finish within {:?} (hang)",
                                        self.limit
                                    ))),
                                    t0.elapsed(),
                                    None,
                                ));
                                break;
                            }
                        }
                    }
                }
            }
        }
        for ((target, label, owned), r) in meta.into_iter().zip(results) {
            let (r, took, peak) = r.expect("every case has a result");
            self.record(&target, &label, &owned, r, took);
            if let Some(t) = self.targets.iter_mut().find(|t| t.0 == target) {
                t.1.peak_rss_kib = t.1.peak_rss_kib.max(peak);
            }
            self.last_target = Some(target);
            for p in &owned {
                let _ = if p.is_dir() {
                    std::fs::remove_dir_all(p)
                } else {
                    std::fs::remove_file(p)
                };
            }
        }
    }

    fn record(
        &mut self,
        target: &str,
        label: &str,
        owned: &[PathBuf],
        r: Result<Verdict, String>,
        took: Duration,
    ) {
        let idx = match self.targets.iter().position(|t| t.0 == target) {
            Some(i) => i,
            None => {
                self.targets
                    .push((target.to_string(), TargetStats::default()));
                self.targets.len() - 1
            }
        };
        let limit = self.limit;
        let stats = &mut self.targets[idx].1;
        stats.cases += 1;
        stats.slowest = stats.slowest.max(took);
        if took > self.slowest.0 {
            self.slowest = (took, format!("{target} {label}"));
        }
        let problem = match r {
            Ok(Verdict::Accepted) => {
                stats.accepted += 1;
                None
            }
            Ok(Verdict::Rejected) => {
                stats.rejected += 1;
                None
            }
            Ok(Verdict::Failed(why)) => {
                if took > limit {
                    stats.hangs += 1;
                } else {
                    stats.failures += 1;
                }
                Some(why)
            }
            Err(msg) => {
                stats.panics += 1;
                Some(format!("panicked: {msg}"))
            }
        };
        if let Some(why) = problem {
            let kept = self.keep(target, label, owned);
            self.problems
                .push(format!("{target} {label}: {why} (input kept in {kept})"));
        }
    }

    fn keep(&self, target: &str, label: &str, input: &[PathBuf]) -> String {
        let dir = self.keep_dir.join(format!("{target}-{label}"));
        let _ = std::fs::create_dir_all(&dir);
        for f in input {
            copy_tree(f, &dir.join(f.file_name().unwrap_or_default()));
        }
        dir.display().to_string()
    }

    /// Runs what is queued; then the counts per target, in the order first seen.
    pub fn targets(&mut self) -> &[(String, TargetStats)] {
        self.flush();
        &self.targets
    }

    /// Runs what is queued, prints one line per target and the slowest case; panics listing
    /// every problem found.
    pub fn finish(mut self) {
        self.flush();
        let total: usize = self.targets.iter().map(|t| t.1.cases).sum();
        for (name, s) in &self.targets {
            println!(
                "fuzz {name:<18} {:>6} cases {:>6} accepted {:>6} rejected {} panics {} hangs \
                 {} failures, slowest {:.1} ms, peak RSS {} KiB",
                s.cases,
                s.accepted,
                s.rejected,
                s.panics,
                s.hangs,
                s.failures,
                s.slowest.as_secs_f64() * 1e3,
                s.peak_rss_kib.map_or("?".into(), |k| k.to_string())
            );
        }
        println!(
            "fuzz total {total} cases; slowest case {:.1} ms ({}); peak RSS {} KiB",
            self.slowest.0.as_secs_f64() * 1e3,
            self.slowest.1,
            peak_rss_kib().map_or("?".into(), |k| k.to_string())
        );
        if !self.problems.is_empty() {
            panic!(
                "{} fuzz case(s) failed:\n{}",
                self.problems.len(),
                self.problems.join("\n")
            );
        }
    }
}

fn copy_tree(from: &Path, to: &Path) {
    if from.is_dir() {
        let _ = std::fs::create_dir_all(to);
        if let Ok(rd) = std::fs::read_dir(from) {
            for e in rd.flatten() {
                copy_tree(&e.path(), &to.join(e.file_name()));
            }
        }
    } else {
        let _ = std::fs::copy(from, to);
    }
}

/// Peak resident memory of this process [KiB] (Linux `VmHWM`), if known.
pub fn peak_rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generator_is_deterministic_and_mutations_change_the_input() {
        let (mut a, mut b) = (FuzzRng::new(9), FuzzRng::new(9));
        let orig = "distance_mm,force_N\n0,1\n0.5,2\n";
        let mut changed = 0;
        for _ in 0..200 {
            let (x, y) = (mutate_text(orig, &mut a), mutate_text(orig, &mut b));
            assert_eq!(x, y);
            changed += usize::from(x != orig.as_bytes());
        }
        assert!(changed > 150, "{changed} of 200 mutations changed the text");
    }

    #[test]
    fn fuzzer_reports_panics_hangs_and_failures() {
        let dir = std::env::temp_dir().join(format!("snowpen-fuzz-self-{}", std::process::id()));
        let mut f = Fuzzer::new(Duration::from_millis(1500), &dir);
        f.case("t", "ok", Path::new(""), || Verdict::Accepted);
        f.case("t", "panic", Path::new(""), || panic!("boom"));
        f.case("t", "hang", Path::new(""), || {
            std::thread::sleep(Duration::from_secs(4));
            Verdict::Accepted
        });
        f.case("t", "bad", Path::new(""), || {
            Verdict::Failed("message lacks the file".into())
        });
        f.case("t", "after the hang", Path::new(""), || Verdict::Rejected);
        let s = &f.targets()[0].1;
        assert_eq!(
            (s.cases, s.accepted, s.rejected, s.panics, s.hangs, s.failures),
            (5, 1, 1, 1, 1, 1)
        );
        let e = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f.finish())).unwrap_err();
        let msg = e.downcast_ref::<String>().unwrap();
        assert!(
            msg.contains("3 fuzz case(s) failed") && msg.contains("boom"),
            "{msg}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

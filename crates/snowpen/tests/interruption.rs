//! kill -9 at known points of `snowpen penetrate` (issue #17, item 2; the cost guard of item 6
//! is tested at the end on the same scene): inside a checkpoint
//! write, between two checkpoint writes, and just before and just after the cache commit
//! rename. The process is held at the point by `snowpen_core::hold` (`SNOWPEN_TEST_HOLD`),
//! which writes a marker line once it is there; the test kills it only then, and fails if the
//! run never reached the point. The rerun must give outputs identical to an uninterrupted
//! run: every file byte for byte, JSON files and the stage summaries field for field with only
//! the fields named in `common::NOT_COMPARED` left out.

use serde_json::Value;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

mod common;
use common::comparable;

const BIN: &str = env!("CARGO_BIN_EXE_snowpen");

/// DEM steps between two checkpoints of the runs here (`dem.checkpoint_interval_steps`).
const INTERVAL: u64 = 40;

/// The scene: a 4 × 4 × 3 lattice of touching, face-bonded spheres (r = 0.1 mm), pushed
/// 0.1 mm deep; checkpoints every [`INTERVAL`] steps and never on wall-clock time.
const CONFIG: &str = "[dem]
young_modulus_pa = 1e7
probe_speed_m_per_s = 0.5
probe_radius_m = 1.2e-4
target_depth_m = 1.0e-4
start_gap_m = 5e-6
cohesion_pa = 1e5
snapshot_count = 3
moving_average_samples = 5
smp_spacing_mm = 0.002
checkpoint_interval_s = 0
checkpoint_interval_steps = 40
";

struct Inputs {
    _dir: tempfile::TempDir,
    spheres: PathBuf,
    bonds: PathBuf,
    config: PathBuf,
}

fn inputs() -> &'static Inputs {
    static I: OnceLock<Inputs> = OnceLock::new();
    I.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (s, b) = common::bonded_lattice_csv([4, 4, 3], 1e-4);
        let spheres = dir.path().join("spheres.csv");
        let bonds = dir.path().join("bonds.csv");
        let config = dir.path().join("pen.toml");
        std::fs::write(&spheres, s).unwrap();
        std::fs::write(&bonds, b).unwrap();
        std::fs::write(&config, CONFIG).unwrap();
        Inputs {
            _dir: dir,
            spheres,
            bonds,
            config,
        }
    })
}

fn command(workdir: &Path) -> Command {
    let i = inputs();
    let mut c = Command::new(BIN);
    c.arg("--workdir")
        .arg(workdir)
        .args(["--json", "penetrate", "--spheres"])
        .arg(&i.spheres)
        .arg("--bonds")
        .arg(&i.bonds)
        .arg("--config")
        .arg(&i.config)
        .env_remove("SNOWPEN_TEST_HOLD")
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::null());
    c
}

fn run(workdir: &Path) -> Value {
    let out = command(workdir).output().unwrap();
    assert!(
        out.status.success(),
        "snowpen failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn stage<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == name)
        .unwrap_or_else(|| panic!("stage {name} missing from {summary}"))
}

/// The uninterrupted run (once per test process).
fn reference() -> &'static (tempfile::TempDir, Value) {
    static R: OnceLock<(tempfile::TempDir, Value)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let s = run(&dir.path().join("work"));
        (dir, s)
    })
}

/// Total DEM steps of the reference run.
fn reference_steps() -> u64 {
    let info = &stage(&reference().1, "dem")["info"];
    let n = info["settle_steps"].as_u64().unwrap() + info["push_steps"].as_u64().unwrap();
    assert!(
        n > 4 * INTERVAL,
        "the scene is too short for the test: {n} steps"
    );
    n
}

/// Starts a run held at `point`, waits until it is there, kills it with SIGKILL. Panics if
/// the run ended (or did not get there within a minute) without reaching the point.
fn kill_at(workdir: &Path, point: &str) {
    let marker = workdir.with_extension("held");
    let _ = std::fs::remove_file(&marker);
    let mut child = command(workdir)
        .env("SNOWPEN_TEST_HOLD", point)
        .env("SNOWPEN_TEST_HOLD_MARKER", &marker)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    loop {
        let held = std::fs::read_to_string(&marker).unwrap_or_default();
        if held.starts_with(point.split('@').next().unwrap()) {
            break;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("could not interrupt: the run ended ({status}) without reaching {point}");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "could not interrupt: {point} not reached within 60 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.signal(), Some(9), "killed by SIGKILL: {status}");
}

/// Every output of every stage of `resumed` equals the reference's: bytes, or for JSON the
/// fields other than `common::NOT_COMPARED`; so do the stage keys and summaries.
fn assert_same_outputs(resumed: &Value) {
    let reference = &reference().1;
    let names: Vec<_> = reference["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["stage"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(names, ["packing", "dem", "post"]);
    let mut files = 0;
    for s in &names {
        let (a, b) = (stage(resumed, s), stage(reference, s));
        assert_eq!(a["key"], b["key"], "stage {s}");
        assert_eq!(
            comparable(&a["info"]),
            comparable(&b["info"]),
            "stage {s} summary"
        );
        let (da, db) = (
            PathBuf::from(a["dir"].as_str().unwrap()),
            PathBuf::from(b["dir"].as_str().unwrap()),
        );
        assert_eq!(a["outputs"], b["outputs"], "stage {s} output list");
        for f in b["outputs"].as_array().unwrap() {
            let f = f.as_str().unwrap();
            let (x, y) = (
                std::fs::read(da.join(f)).unwrap(),
                std::fs::read(db.join(f)).unwrap(),
            );
            if f.ends_with(".json") {
                let (x, y): (Value, Value) = (
                    serde_json::from_slice(&x).unwrap(),
                    serde_json::from_slice(&y).unwrap(),
                );
                assert_eq!(comparable(&x), comparable(&y), "stage {s} file {f}");
            } else {
                assert!(
                    x == y,
                    "stage {s} file {f} differs from the uninterrupted run"
                );
            }
            files += 1;
        }
    }
    assert!(files >= 10, "only {files} files compared");
}

/// The dem stage's scratch directory of the reference key in `workdir`.
fn scratch(workdir: &Path) -> PathBuf {
    let key = stage(&reference().1, "dem")["key"]
        .as_str()
        .unwrap()
        .to_string();
    workdir.join("stages/dem").join(format!(".partial-{key}"))
}

fn checkpoint_steps(workdir: &Path) -> u64 {
    let p = scratch(workdir).join("checkpoint/progress.json");
    let v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    v["settle_steps"].as_u64().unwrap() + v["push_steps"].as_u64().unwrap()
}

#[test]
fn kill_inside_a_checkpoint_write_resumes_from_the_previous_checkpoint() {
    let n = reference_steps();
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("work");
    let k = 2 * INTERVAL;
    kill_at(&work, &format!("checkpoint-write@{k}"));
    // Killed inside the write of checkpoint k: its state file is there, its progress file is
    // half written, and the committed progress still names checkpoint k − INTERVAL.
    let ck = scratch(&work).join("checkpoint");
    assert!(ck.join(format!("state-{k:012}.json")).is_file());
    let tmp = std::fs::read(ck.join("progress.json.tmp")).unwrap();
    assert!(!tmp.is_empty() && serde_json::from_slice::<Value>(&tmp).is_err());
    assert_eq!(checkpoint_steps(&work), k - INTERVAL);
    let resumed = run(&work);
    let info = &stage(&resumed, "dem")["info"];
    assert_eq!(info["resumed"], true, "{info}");
    assert_eq!(
        info["settle_steps"].as_u64().unwrap() + info["push_steps"].as_u64().unwrap(),
        n
    );
    assert_same_outputs(&resumed);
}

#[test]
fn kill_between_two_checkpoint_writes_resumes_from_the_last_one() {
    reference_steps();
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("work");
    let k = 2 * INTERVAL + INTERVAL / 2;
    kill_at(&work, &format!("dem-step@{k}"));
    assert_eq!(checkpoint_steps(&work), 2 * INTERVAL);
    assert!(!scratch(&work).join("checkpoint/progress.json.tmp").exists());
    let resumed = run(&work);
    assert_eq!(stage(&resumed, "dem")["info"]["resumed"], true);
    assert_same_outputs(&resumed);
}

#[test]
fn kill_just_before_the_commit_rename_recomputes_the_stage() {
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("work");
    kill_at(&work, "commit-before:dem");
    let sdir = work.join("stages/dem");
    let key = stage(&reference().1, "dem")["key"]
        .as_str()
        .unwrap()
        .to_string();
    // The complete output waits in its temporary directory; nothing is committed.
    assert!(!sdir.join(&key).exists());
    let tmp: Vec<_> = std::fs::read_dir(&sdir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(".tmp-")
        })
        .collect();
    assert_eq!(tmp.len(), 1, "{tmp:?}");
    assert!(tmp[0].join("manifest.json").is_file());
    let resumed = run(&work);
    assert_eq!(stage(&resumed, "dem")["action"], "computed");
    assert!(!resumed["cleaned_leftovers"].as_array().unwrap().is_empty());
    assert_same_outputs(&resumed);
}

#[test]
fn kill_just_after_the_commit_rename_reuses_the_committed_stage() {
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("work");
    kill_at(&work, "commit-after:dem");
    let key = stage(&reference().1, "dem")["key"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(work
        .join("stages/dem")
        .join(&key)
        .join("manifest.json")
        .is_file());
    assert!(
        scratch(&work).exists(),
        "killed before the scratch was removed"
    );
    let resumed = run(&work);
    assert_eq!(stage(&resumed, "dem")["action"], "reused");
    assert_eq!(stage(&resumed, "post")["action"], "computed");
    assert_same_outputs(&resumed);
}

/// The cost guard through the CLI (issue #17 item 6): `penetrate` prints the estimate before the
/// DEM (steps equal to the steps the run then takes) and refuses a run above a tiny limit with
/// a message naming the option; nothing is committed.
#[test]
fn penetrate_prints_the_cost_estimate_and_refuses_above_the_limit() {
    let n = reference_steps();
    let dir = tempfile::tempdir().unwrap();
    let out = command(&dir.path().join("ok")).output().unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("DEM cost: {n} steps ({n} left) × 48 spheres")),
        "{err}"
    );
    assert!(
        err.contains("ns per sphere-step measured over the first"),
        "{err}"
    );

    let work = dir.path().join("refused");
    let out = command(&work)
        .args(["--set", "dem.max_estimated_wall_time_h=1e-9"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("refused: the estimated wall time")
            && err.contains("--set dem.max_estimated_wall_time_h="),
        "{err}"
    );
    let committed: Vec<String> = std::fs::read_dir(work.join("stages/dem"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    assert!(committed.is_empty(), "{committed:?}");
}

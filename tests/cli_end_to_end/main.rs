//! End-to-end tests of the `snowpen` binary on the 64³ synthetic fixture (`fixtures/synth64/`):
//! a full run, reuse of every stage on a second run, selective recomputation after a parameter
//! change or a corrupted artifact, and an interrupted run that resumes to the same result.
//!
//! Every test uses its own run directory and the small, fast configuration [`FAST_CONFIG`].

use common::comparable;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "../../crates/snowpen/tests/common/mod.rs"]
mod common;
mod other_commands;
mod study;
mod sweeps;

const BIN: &str = env!("CARGO_BIN_EXE_snowpen");

/// Small and fast settings for the DEM so that each test stays well under 20 s.
const FAST_CONFIG: &str = include_str!("../data/fast.toml");

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The fixture's CT volume and the arguments giving its voxel size (from `params.json`: the
/// TIFF states none we trust, and the voxel size is never guessed).
fn fixture() -> (PathBuf, Vec<String>) {
    let dir = repo_root().join("fixtures/synth64");
    let input = dir.join("ct.tif");
    assert!(input.exists(), "fixture {} missing", input.display());
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("params.json")).unwrap()).unwrap();
    let um = meta["params"]["voxel_size_um"]
        .as_f64()
        .expect("params.json: params.voxel_size_um");
    (input, vec!["--voxel-size-um".into(), format!("{um}")])
}

struct Run {
    dir: tempfile::TempDir,
    config: PathBuf,
}

impl Run {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("fast.toml");
        std::fs::write(&config, FAST_CONFIG).unwrap();
        Self { dir, config }
    }

    fn workdir(&self) -> PathBuf {
        self.dir.path().join("run")
    }

    fn command(&self, extra: &[&str]) -> Command {
        let (input, vox) = fixture();
        let mut c = Command::new(BIN);
        c.arg("--workdir")
            .arg(self.workdir())
            .arg("--json")
            .arg("run")
            .arg(&input);
        c.args(&vox).arg("--config").arg(&self.config).args(extra);
        c.stdin(std::process::Stdio::null());
        c
    }

    /// Runs `snowpen run` and returns the JSON summary.
    fn run(&self, extra: &[&str]) -> Value {
        let out = self.command(extra).output().unwrap();
        parse(&out)
    }
}

fn parse(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "snowpen failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}):\n{}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// `(stage, action)` pairs of a summary.
fn actions(summary: &Value) -> Vec<(String, String)> {
    summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["stage"].as_str().unwrap().to_string(),
                s["action"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

fn stage<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == name)
        .unwrap_or_else(|| panic!("stage {name} missing from {summary}"))
}

fn stage_names(summary: &Value) -> Vec<String> {
    actions(summary).into_iter().map(|(s, _)| s).collect()
}

/// The final force curve (bytes) of a run, if the chain reaches the dem stage.
fn final_curve(summary: &Value) -> Option<Vec<u8>> {
    let dem = summary["stages"]
        .as_array()?
        .iter()
        .find(|s| s["stage"] == "dem")?;
    let dir = PathBuf::from(dem["dir"].as_str()?);
    let name = dem["outputs"]
        .as_array()?
        .iter()
        .filter_map(Value::as_str)
        .find(|f| f.ends_with(".csv") && f.contains("force"))?
        .to_string();
    Some(std::fs::read(dir.join(name)).unwrap())
}

/// Starts `cmd` held at `point` (`snowpen_core::hold`), waits until `count` threads of it are
/// held there and returns the child. Panics if the process ends (or is not there within two
/// minutes) first: a test that could not interrupt fails.
fn spawn_held(mut cmd: Command, marker: &Path, point: &str, count: usize) -> std::process::Child {
    let _ = std::fs::remove_file(marker);
    let mut child = cmd
        .env("SNOWPEN_TEST_HOLD", point)
        .env("SNOWPEN_TEST_HOLD_MARKER", marker)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        let held = std::fs::read_to_string(marker).unwrap_or_default();
        if held.lines().count() >= count {
            return child;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("could not interrupt: the run ended ({status}) before {count} threads reached {point}");
        }
        assert!(
            t0.elapsed().as_secs() < 120,
            "could not interrupt: {point} not reached"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

#[test]
fn full_run_then_everything_is_reused() {
    let r = Run::new();
    let first = r.run(&[]);
    let names = stage_names(&first);
    assert_eq!(names[0], "import");
    assert!(names.len() >= 2, "only {names:?} ran");
    for (s, a) in actions(&first) {
        assert_eq!(a, "computed", "{s} on a fresh run dir");
        assert_eq!(stage(&first, &s)["reasons"][0], "not computed yet");
    }
    // Manifests exist and name their inputs.
    for w in names.windows(2) {
        let down = stage(&first, &w[1]);
        let m: Value = serde_json::from_str(
            &std::fs::read_to_string(
                Path::new(down["dir"].as_str().unwrap()).join("manifest.json"),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(
            m["inputs"][&w[0]]["key"],
            stage(&first, &w[0])["key"],
            "{} records its input",
            w[1]
        );
    }
    // The grey fixture is segmented and split; both stages leave a slice figure (a PNG file).
    for (s, file) in [
        ("segment", "segment_slice.png"),
        ("grains", "grains_slice.png"),
    ] {
        assert!(names.iter().any(|n| n == s), "{s} not in {names:?}");
        let png = Path::new(stage(&first, s)["dir"].as_str().unwrap()).join(file);
        let bytes = std::fs::read(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert_eq!(
            &bytes[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} is not a PNG",
            png.display()
        );
    }
    let second = r.run(&[]);
    assert_eq!(stage_names(&second), names);
    for (s, a) in actions(&second) {
        assert_eq!(a, "reused", "{s} on an unchanged second run");
        assert_eq!(stage(&second, &s)["key"], stage(&first, &s)["key"]);
    }
    // `status` agrees: everything fresh.
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(r.workdir())
        .arg("--json")
        .arg("status")
        .output()
        .unwrap();
    let status = parse(&out);
    for line in status.as_array().unwrap() {
        assert_eq!(line["fresh"], true, "{line}");
    }
}

#[test]
fn changing_packing_d_recomputes_packing_and_later_only() {
    let r = Run::new();
    let first = r.run(&["--set", "packing.d=0.8"]);
    let names = stage_names(&first);
    assert!(
        names.iter().any(|n| n == "packing"),
        "packing stage not wired; chain is {names:?}"
    );
    let second = r.run(&["--set", "packing.d=0.7"]);
    let mut downstream = false;
    for (s, a) in actions(&second) {
        if s == "packing" {
            downstream = true;
            let reasons = stage(&second, "packing")["reasons"]
                .as_array()
                .unwrap()
                .clone();
            assert!(
                reasons
                    .iter()
                    .any(|x| x == "parameter packing.deletion_rate changed 0.8 → 0.7"),
                "{reasons:?}"
            );
        }
        let expected = if downstream { "computed" } else { "reused" };
        assert_eq!(a, expected, "stage {s} after changing packing.d");
    }
}

#[test]
fn corrupted_artifact_is_recomputed() {
    let r = Run::new();
    let first = r.run(&[]);
    let names = stage_names(&first);
    // Corrupt the last stage's first .npy/.csv artifact, or the import volume.
    let victim_stage = if names.iter().any(|n| n == "segment") {
        "segment"
    } else {
        "import"
    };
    let st = stage(&first, victim_stage);
    let dir = PathBuf::from(st["dir"].as_str().unwrap());
    let file = st["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .find(|f| f.ends_with(".npy"))
        .unwrap()
        .to_string();
    let path = dir.join(&file);
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n - 1] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();

    let second = r.run(&[]);
    for (s, a) in actions(&second) {
        let reasons = stage(&second, &s)["reasons"].clone();
        if s == victim_stage {
            assert_eq!(a, "computed");
            assert_eq!(
                reasons[0],
                format!("digest mismatch: {file} (artifact bytes changed)")
            );
        } else {
            // Stages are deterministic: the recomputed artifact has the same bytes, so nothing
            // downstream needs to run again.
            assert_eq!(a, "reused", "stage {s}: {reasons}");
        }
    }
    bytes[n - 1] ^= 0xff;
    assert_eq!(
        std::fs::read(&path).unwrap(),
        bytes,
        "the artifact was restored bit for bit"
    );
}

/// kill -9 in the DEM between two checkpoints (taken every 10 steps; killed before step 15),
/// then a rerun: every stage's outputs equal the uninterrupted run's, JSON included with only
/// the fields of `common::NOT_COMPARED` left out.
#[test]
fn killed_run_resumes_to_the_same_result() {
    // Reference: an uninterrupted run.
    let reference = Run::new();
    let ref_summary = reference.run(&[]);
    let names = stage_names(&ref_summary);
    assert!(names.iter().any(|n| n == "dem"), "{names:?}");
    let dem = &stage(&ref_summary, "dem")["info"];
    let steps = dem["settle_steps"].as_u64().unwrap() + dem["push_steps"].as_u64().unwrap();
    assert!(
        steps > 20,
        "{steps} DEM steps: too few to kill between checkpoints"
    );

    let r = Run::new();
    let sets = [
        "--set",
        "dem.checkpoint_interval_steps=10",
        "--set",
        "dem.checkpoint_interval_s=0",
    ];
    let marker = r.dir.path().join("held");
    let mut child = spawn_held(r.command(&sets), &marker, "dem-step@15", 1);
    child.kill().unwrap();
    child.wait().unwrap();
    // Killed mid-stage: nothing committed, and the checkpoint of step 10 is there.
    let stage_dir = r.workdir().join("stages").join("dem");
    let committed: Vec<_> = std::fs::read_dir(&stage_dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    assert!(
        committed.is_empty(),
        "half-written output committed: {committed:?}"
    );
    let key = stage(&ref_summary, "dem")["key"]
        .as_str()
        .unwrap()
        .to_string();
    let progress: Value = serde_json::from_slice(
        &std::fs::read(stage_dir.join(format!(".partial-{key}/checkpoint/progress.json"))).unwrap(),
    )
    .unwrap();
    assert_eq!(
        progress["settle_steps"].as_u64().unwrap() + progress["push_steps"].as_u64().unwrap(),
        10
    );

    let resumed = r.run(&sets);
    assert_eq!(stage(&resumed, "dem")["action"], "computed");
    assert_eq!(
        stage(&resumed, "dem")["info"]["resumed"],
        true,
        "the DEM resumed from its checkpoint"
    );
    let cleaned = resumed["cleaned_leftovers"].as_array().unwrap();
    assert!(
        !cleaned.is_empty(),
        "the killed run's temporary directory is cleaned"
    );
    assert_eq!(stage_names(&resumed), names);
    for s in &names {
        let (a, b) = (stage(&resumed, s), stage(&ref_summary, s));
        assert_eq!(a["key"], b["key"], "stage {s}");
        assert_eq!(comparable(&a["info"]), comparable(&b["info"]), "stage {s}");
        let da = Path::new(a["dir"].as_str().unwrap());
        let db = Path::new(b["dir"].as_str().unwrap());
        assert_eq!(a["outputs"], b["outputs"], "stage {s}");
        for f in b["outputs"].as_array().unwrap() {
            let f = f.as_str().unwrap();
            let x = std::fs::read(da.join(f)).unwrap();
            let y = std::fs::read(db.join(f)).unwrap();
            if f.ends_with(".json") {
                let x: Value = serde_json::from_slice(&x).unwrap();
                let y: Value = serde_json::from_slice(&y).unwrap();
                assert_eq!(comparable(&x), comparable(&y), "stage {s} file {f}");
            } else {
                assert!(
                    x == y,
                    "stage {s} file {f} differs between interrupted and uninterrupted runs"
                );
            }
        }
    }
    assert_eq!(final_curve(&resumed), final_curve(&ref_summary));
}

#[test]
fn bad_input_gives_a_clear_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.tif");
    std::fs::write(&bad, b"II*\0garbage").unwrap();
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(dir.path().join("run"))
        .args(["run"])
        .arg(&bad)
        .args(["--voxel-size-um", "10"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.tif"), "error names the file: {err}");
    assert!(!err.contains("panicked"), "{err}");

    // Unknown parameter: named with the section, the closest key and the valid ones (the unset
    // ones too).
    let (input, vox) = fixture();
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(dir.path().join("run2"))
        .arg("run")
        .arg(&input)
        .args(&vox)
        .args(["--set", "import.voxel_size=3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown key `import.voxel_size` (did you mean `import.voxel_size_um`?)")
            && err.contains("valid keys of [import]: crop_size_zyx_vox, crop_start_zyx_vox,"),
        "{err}"
    );

    // A missing voxel size is refused, not guessed (the fixture's TIFF has no calibration).
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(dir.path().join("run3"))
        .arg("run")
        .arg(&input)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("voxel") && err.contains("--voxel-size-um"),
        "{err}"
    );
}

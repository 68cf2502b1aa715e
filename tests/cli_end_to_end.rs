//! End-to-end tests of the `snowpen` binary on the 64³ synthetic fixture (`fixtures/synth64/`):
//! a full run, reuse of every stage on a second run, selective recomputation after a parameter
//! change or a corrupted artifact, and an interrupted run that resumes to the same result.
//!
//! Every test uses its own run directory and the small, fast configuration [`FAST_CONFIG`].

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_snowpen");

/// Small and fast settings for the DEM so that each test stays well under 20 s.
const FAST_CONFIG: &str = include_str!("data/fast.toml");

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

/// JSON fields that differ between an interrupted and an uninterrupted run by design: times,
/// memory and dates of this machine, the DEM cost estimate measured on it, and `resumed` (which
/// records the interruption itself).
const NOT_COMPARED: &[&str] = &[
    "wall_time_s",
    "total_wall_time_s",
    "runtime_s",
    "timings_s",
    "peak_memory_bytes",
    "date_utc",
    "cost_estimate",
    "resumed",
];

/// `value` without the fields of [`NOT_COMPARED`], at any depth.
fn comparable(value: &Value) -> Value {
    match value {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !NOT_COMPARED.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), comparable(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(comparable).collect()),
        v => v.clone(),
    }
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
/// the fields of [`NOT_COMPARED`] left out.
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

    // Unknown parameter: named with the section and the known ones.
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
        err.contains("[import]") && err.contains("`voxel_size`") && err.contains("voxel_size_um"),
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

#[test]
fn sweep_reuses_the_cached_packing() {
    let r = Run::new();
    let first = r.run(&[]);
    let packing_key = stage(&first, "packing")["key"].clone();
    let dem_default = stage(&first, "dem")["key"].clone();
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(r.workdir())
        .args(["--json", "sweep", "--set", "dem.cohesion_pa=1e5,1e6"])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let s = parse(&out);
    let rows = s["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (row, run) in rows.iter().zip(s["runs"].as_array().unwrap()) {
        assert_eq!(row["status"], "ok", "{row}");
        assert_eq!(row["packing_reused"], true, "{row}");
        assert_eq!(stage(run, "packing")["key"], packing_key);
        assert!(row["mean_force_n"].as_f64().unwrap().is_finite());
    }
    // The shared stages (source → packing) were resolved once, from the cache.
    let shared = s["shared_stages"].as_array().unwrap();
    let last_shared = shared.last().unwrap();
    assert_eq!(last_shared["stage"], "packing");
    assert_eq!(last_shared["action"], "reused");
    assert_eq!(last_shared["key"], packing_key);
    // σ = 1e6 Pa is the default: that variant is the first run's dem, reused from the cache.
    assert_eq!(rows[1]["dem_reused"], true);
    assert_eq!(stage(&s["runs"][1], "dem")["key"], dem_default);
    assert_eq!(rows[0]["dem_reused"], false);
    let table = std::fs::read_to_string(s["files"][0].as_str().unwrap()).unwrap();
    assert!(
        table.starts_with("dem.cohesion_pa,mean_force_N,"),
        "{table}"
    );
    assert_eq!(table.lines().count(), 3);
}

/// Runs `snowpen sweep` on `r`'s run directory with rayon's global pool fixed at 2 threads
/// (so `--jobs 1` runs one variant on 2 threads, `--jobs 2` two variants on 1 thread each).
fn sweep(r: &Run, args: &[&str]) -> Output {
    Command::new(BIN)
        .arg("--workdir")
        .arg(r.workdir())
        .args(["--json", "sweep"])
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap()
}

const SWEEP_SETS: [&str; 4] = [
    "--set",
    "dem.friction=0.1,0.4",
    "--set",
    "dem.cohesion_pa=1e5,1e7",
];

#[test]
fn parallel_sweep_gives_the_same_bits_as_a_sequential_one() {
    let mut summaries = Vec::new();
    let mut runs = Vec::new(); // keeps the run directories until the comparison
    for jobs in ["1", "2"] {
        let r = Run::new();
        let first = r.run(&[]);
        let mut args = SWEEP_SETS.to_vec();
        args.extend(["--jobs", jobs]);
        let s = parse(&sweep(&r, &args));
        assert_eq!(s["jobs"].as_u64().unwrap().to_string(), jobs);
        assert_eq!(s["threads_per_job"], if jobs == "1" { 2 } else { 1 });
        assert_eq!(s["failed"], 0);
        // The packing of the run is a cache hit, resolved once for all variants.
        let pk = s["shared_stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["stage"] == "packing")
            .expect("packing is shared");
        assert_eq!(pk["action"], "reused");
        assert_eq!(pk["key"], stage(&first, "packing")["key"]);
        // The sweep computed each variant's DEM (none was cached) and left no temporaries.
        let rows = s["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 4);
        for row in rows {
            assert_eq!(
                (&row["status"], &row["dem_reused"]),
                (&"ok".into(), &false.into())
            );
            assert_eq!(row["packing_reused"], true);
        }
        for sub in ["stages/dem", "stages/post", "sweeps"] {
            let tmp: Vec<_> = std::fs::read_dir(r.workdir().join(sub))
                .unwrap()
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(".tmp-") || n.starts_with(".trash-"))
                .collect();
            assert!(tmp.is_empty(), "{sub}: {tmp:?}");
        }
        // Rows are in variant order (last --set fastest), whatever order they finished in.
        let order: Vec<(String, String)> = rows
            .iter()
            .map(|r| {
                (
                    r["overrides"][0][1].as_str().unwrap().to_string(),
                    r["overrides"][1][1].as_str().unwrap().to_string(),
                )
            })
            .collect();
        assert_eq!(
            order,
            [
                ("0.1", "100000.0"),
                ("0.1", "10000000.0"),
                ("0.4", "100000.0"),
                ("0.4", "10000000.0")
            ]
            .map(|(a, b)| (a.to_string(), b.to_string()))
        );
        let table = std::fs::read_to_string(s["files"][0].as_str().unwrap()).unwrap();
        assert!(
            table.starts_with("dem.friction,dem.cohesion_pa,mean_force_N,"),
            "{table}"
        );
        assert_eq!(table.lines().count(), 5);
        // Overlay and trend plots were published with the table.
        let files: Vec<&str> = s["files"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_str().unwrap())
            .collect();
        for name in [
            "sweep_force_overlay.png",
            "sweep_mean_force.svg",
            "sweep_summary.json",
        ] {
            let f = files.iter().find(|f| f.ends_with(name)).expect(name);
            assert!(std::fs::metadata(f).unwrap().len() > 0, "{f}");
        }
        summaries.push(s);
        runs.push(r);
    }
    let (seq, par) = (&summaries[0], &summaries[1]);
    for (a, b) in seq["rows"]
        .as_array()
        .unwrap()
        .iter()
        .zip(par["rows"].as_array().unwrap())
    {
        for k in [
            "mean_force_n",
            "std_force_n",
            "peak_force_n",
            "broken_bonds",
        ] {
            assert_eq!(a[k], b[k], "{k} differs between --jobs 1 and 2: {a} vs {b}");
        }
        let (da, db) = (
            Path::new(a["dem_dir"].as_str().unwrap()),
            Path::new(b["dem_dir"].as_str().unwrap()),
        );
        assert_eq!(da.file_name(), db.file_name(), "same dem key");
        for f in [
            "probe_force_binned.csv",
            "probe_force.bin",
            "broken_bonds.csv",
        ] {
            let (x, y) = (
                std::fs::read(da.join(f)).unwrap(),
                std::fs::read(db.join(f)).unwrap(),
            );
            assert!(!x.is_empty());
            assert!(
                x == y,
                "{f} differs between --jobs 1 and --jobs 2 ({})",
                a["overrides"]
            );
        }
    }
    // The variants differ from each other (the comparison above is not vacuous).
    let means: Vec<f64> = seq["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["mean_force_n"].as_f64().unwrap())
        .collect();
    assert!(means[0] != means[1] && means[0] != means[2], "{means:?}");
}

#[test]
fn sweep_reports_an_invalid_variant_and_finishes_the_others() {
    let r = Run::new();
    r.run(&[]);
    let out = sweep(&r, &["--set", "dem.friction=-1,0.3", "--jobs", "2"]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "a failed variant fails the sweep"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("sweep variant #1 (dem.friction=-1) failed")
            && err.contains("friction")
            && !err.contains("panicked"),
        "{err}"
    );
    assert!(!err.contains("variant #2"), "{err}");
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["failed"], 1);
    let rows = s["rows"].as_array().unwrap();
    assert_eq!(rows[0]["status"], "failed");
    assert!(
        rows[0]["error"].as_str().unwrap().contains("friction"),
        "{}",
        rows[0]
    );
    assert!(s["runs"][0].is_null());
    assert_eq!(rows[1]["status"], "ok");
    assert!(rows[1]["mean_force_n"].as_f64().unwrap() > 0.0);
    let table = std::fs::read_to_string(s["files"][0].as_str().unwrap()).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    assert!(
        lines[1].starts_with("-1,,,,,") && lines[1].contains(",failed,"),
        "{table}"
    );
    assert!(
        lines[2].starts_with("0.3,") && lines[2].contains(",ok,"),
        "{table}"
    );

    // --dry-run: what is cached (the 0.3 variant, just computed) and what would be computed.
    let dem_entries = || {
        std::fs::read_dir(r.workdir().join("stages/dem"))
            .unwrap()
            .count()
    };
    let before = dem_entries();
    let plan = parse(&sweep(
        &r,
        &["--dry-run", "--set", "dem.friction=0.3,0.6,-2"],
    ));
    let fresh = |v: usize, st: &str| {
        plan[v]["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["stage"] == st)
            .unwrap()["fresh"]
            .clone()
    };
    assert_eq!(
        (fresh(0, "dem"), fresh(0, "post")),
        (true.into(), true.into())
    );
    assert_eq!(
        (fresh(1, "packing"), fresh(1, "dem")),
        (true.into(), false.into())
    );
    assert!(
        plan[2]["error"].as_str().unwrap().contains("friction"),
        "{}",
        plan[2]
    );
    assert_eq!(dem_entries(), before, "a dry run computes nothing");

    // Every variant invalid (a mistyped key): a plain error, nothing run.
    let out = sweep(&r, &["--set", "dem.fricton=0.1,0.2"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no variant of the sweep is valid") && err.contains("`dem.fricton`"),
        "{err}"
    );
}

#[test]
fn ctrl_c_stops_a_parallel_sweep_with_nothing_half_written() {
    let r = Run::new();
    r.run(&[]);
    let dem_dir = r.workdir().join("stages").join("dem");
    let committed = || -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&dem_dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| !n.starts_with('.'))
            .collect();
        v.sort();
        v
    };
    let before = committed();
    let args = ["sweep", "--jobs", "2", "--set", "dem.friction=0.15,0.35"];
    let mut cmd = Command::new(BIN);
    cmd.arg("--workdir")
        .arg(r.workdir())
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::null());
    // Both variants held inside their DEM, before its second step: then Ctrl-C.
    let marker = r.dir.path().join("held");
    let mut child = spawn_held(cmd, &marker, "dem-step@1", 2);
    let running = std::fs::read_dir(&dem_dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".tmp-"))
        .count();
    assert_eq!(running, 2, "both variants are running");
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status}");
    // Neither variant committed a half-written output, and no sweep summary was published.
    assert_eq!(committed(), before);
    let published: Vec<_> = std::fs::read_dir(r.workdir().join("sweeps"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(published.is_empty(), "{published:?}");
    // Rerunning completes both variants and cleans the leftovers.
    let s = parse(&sweep(&r, &args[1..]));
    assert_eq!(s["failed"], 0);
    assert_eq!(committed().len(), before.len() + 2);
    let cleaned = s["runs"][0]["cleaned_leftovers"].as_array().unwrap();
    assert!(
        !cleaned.is_empty(),
        "the interrupted variants' temporaries were removed"
    );
    let left: Vec<_> = std::fs::read_dir(&dem_dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".tmp-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn smp_inputs_with_the_same_stem_get_distinct_outputs() {
    let dir = tempfile::tempdir().unwrap();
    // Three different profiles named S1 (two directories, two extensions).
    let inputs = ["a/S1.csv", "b/S1.csv", "S1.txt"];
    let mut forces = Vec::new();
    for (k, rel) in inputs.iter().enumerate() {
        let path = dir.path().join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let mut text = String::from("distance_mm,force_N\n");
        let mut f = Vec::new();
        for i in 0..1500 {
            let x = i as f64 * 0.004;
            let y = 0.1 * (k + 1) as f64 + 0.05 * ((i * (7 + k)) % 13) as f64;
            text.push_str(&format!("{x},{y}\n"));
            f.push(y);
        }
        std::fs::write(&path, text).unwrap();
        forces.push(f);
    }
    let out_dir = dir.path().join("out");
    let out = Command::new(BIN)
        .args(["--json", "smp"])
        .args(inputs.iter().map(|r| dir.path().join(r)))
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let lines: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("{e}: {}", String::from_utf8_lossy(&out.stderr));
    });
    assert!(out.status.success(), "{lines}");
    let names: Vec<&str> = lines
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["S1", "S1-2", "S1-3"]);
    for (name, f) in names.iter().zip(&forces) {
        // Each input's samples went to its own file (parse back and compare).
        let text = std::fs::read_to_string(out_dir.join(format!("{name}_samples.csv"))).unwrap();
        let back: Vec<f64> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
            .collect();
        assert_eq!(&back, f, "{name}");
        for suffix in ["shotnoise.csv", "P2015.csv", "CR2020.csv"] {
            assert!(
                out_dir.join(format!("{name}_{suffix}")).exists(),
                "{name}_{suffix}"
            );
        }
    }

    // A directory stands for its profiles; an empty one is a reported failure, not a panic.
    std::fs::create_dir_all(dir.path().join("empty")).unwrap();
    let out = Command::new(BIN)
        .args(["--json", "smp"])
        .arg(dir.path().join("a"))
        .arg(dir.path().join("empty"))
        .arg("--out")
        .arg(dir.path().join("out2"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let lines: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(lines[0]["name"], "S1");
    assert_eq!(lines[0]["ok"], true, "{}", lines[0]);
    assert_eq!(lines[1]["ok"], false);
    assert!(
        lines[1]["error"]
            .as_str()
            .unwrap()
            .contains("no .pnt or .csv"),
        "{}",
        lines[1]
    );
}

#[test]
fn penetrate_external_packing_and_smp_on_its_curve() {
    let r = Run::new();
    let first = r.run(&["--until", "packing"]);
    let pk = PathBuf::from(stage(&first, "packing")["dir"].as_str().unwrap());
    let out_dir = r.dir.path().join("pen");
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(r.dir.path().join("pen-work"))
        .args(["--json", "penetrate", "--spheres"])
        .arg(pk.join("spheres.csv"))
        .arg("--bonds")
        .arg(pk.join("bonds.csv"))
        .args(["--bond-tolerance-m", "5e-6", "--config"])
        .arg(&r.config)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let s = parse(&out);
    assert_eq!(stage_names(&s), ["packing", "dem", "post"]);
    // Every listed bond of our own packing is kept, and the summary says so.
    let listed = std::fs::read_to_string(pk.join("bonds.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let info = &stage(&s, "packing")["info"];
    assert!(listed > 0);
    assert_eq!(info["bonds_listed"], listed, "{info}");
    assert_eq!(info["bonds_kept"], listed, "{info}");
    assert_eq!(info["bonds_lost"], 0, "{info}");
    assert!(info["contacts_per_bond"].as_f64().unwrap() >= 1.0, "{info}");
    let curve = out_dir.join("probe_force_binned.csv");
    let text = std::fs::read_to_string(&curve).unwrap();
    assert!(text.starts_with("distance_mm,force_N\n"), "{text}");
    assert!(text.lines().count() > 10);

    // The same curve through `snowpen smp`, plus a bad file: the batch goes on, exit code 1.
    let smp_out = r.dir.path().join("smp");
    let bad = r.dir.path().join("bad.pnt");
    std::fs::write(&bad, b"not an SMP file").unwrap();
    let out = Command::new(BIN)
        .args(["--json", "smp"])
        .arg(&bad)
        .arg(&curve)
        .arg("--out")
        .arg(&smp_out)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let lines: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(lines[0]["ok"], false);
    assert!(
        lines[0]["error"].as_str().unwrap().contains("bad.pnt"),
        "{}",
        lines[0]
    );
    assert_eq!(lines[1]["ok"], true, "{}", lines[1]);
    assert!(smp_out.join("probe_force_binned_shotnoise.csv").exists());
}

#[test]
fn ctrl_c_exits_130_and_keeps_finished_stages() {
    let r = Run::new();
    let dem_dir = r.workdir().join("stages").join("dem");
    // Held inside the DEM, before its second step: then Ctrl-C.
    let marker = r.dir.path().join("held");
    let mut child = spawn_held(r.command(&[]), &marker, "dem-step@1", 1);
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status}");
    // Nothing half-written is committed, and every stage before dem is committed and reused.
    let committed: Vec<_> = std::fs::read_dir(&dem_dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    assert!(committed.is_empty(), "{committed:?}");
    let resumed = r.run(&[]);
    for (s, a) in actions(&resumed) {
        let expected = if matches!(s.as_str(), "dem" | "post") {
            "computed"
        } else {
            "reused"
        };
        assert_eq!(a, expected, "stage {s} after Ctrl-C");
    }
}

/// The table without its timing columns (`*_wall_time_s`), which differ between runs.
fn without_timings(csv: &str) -> String {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let keep: Vec<bool> = header.iter().map(|h| !h.ends_with("wall_time_s")).collect();
    std::iter::once(header.join(","))
        .chain(lines.map(|l| l.to_string()))
        .map(|l| {
            l.split(',')
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(f, _)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `snowpen sweep --slurm` without Slurm: the array directory's parts run by hand (what the
/// array tasks and the collect job run: `--plan DIR --only K`, `--collect`), in the wrong order,
/// give the table of a local `--jobs 1` sweep; a variant that has not run is a failed row
/// naming what is missing; a re-written array after that submits only the collect job.
#[test]
fn sweep_array_parts_run_by_hand_give_the_local_table() {
    let sets = ["--set", "dem.cohesion_pa=1e5,1e7"];
    let local = Run::new();
    local.run(&[]);
    let mut args = sets.to_vec();
    args.extend(["--jobs", "1"]);
    let s = parse(&sweep(&local, &args));
    let local_csv = std::fs::read_to_string(s["files"][0].as_str().unwrap()).unwrap();

    let r = Run::new();
    r.run(&[]);
    let mut args = sets.to_vec();
    args.push("--slurm");
    let written = parse(&sweep(&r, &args));
    let dir = PathBuf::from(written["dir"].as_str().unwrap());
    assert!(
        written["shared"].is_null(),
        "the packing is cached: no shared job"
    );
    let array = std::fs::read_to_string(dir.join("variants.sbatch")).unwrap();
    assert!(array.contains("#SBATCH --array=1-2\n"), "{array}");
    assert!(array.contains("--only \"$first-$last\""), "{array}");
    assert!(!dir.join("shared.sbatch").exists());
    let submit = std::fs::read_to_string(dir.join("submit.sh")).unwrap();
    assert!(
        submit.contains("--dependency=afterany:$variants collect.sbatch"),
        "{submit}"
    );

    let part = |extra: &[&str]| {
        Command::new(BIN)
            .arg("sweep")
            .arg("--plan")
            .arg(&dir)
            .args(extra)
            .env("RAYON_NUM_THREADS", "2")
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap()
    };
    let out = part(&["--only", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Variant 1 has not run: collecting now reports it, computes nothing, and fails.
    let out = part(&["--json", "--collect"]);
    assert!(!out.status.success());
    let early: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(early["rows"][0]["status"], "failed");
    let e = early["rows"][0]["error"].as_str().unwrap();
    assert!(e.contains("left no record") && e.contains("dem"), "{e}");
    assert_eq!(early["rows"][1]["status"], "ok");

    let out = part(&["--only", "1"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let collected = parse(&part(&["--json", "--collect"]));
    let csv = std::fs::read_to_string(collected["files"][0].as_str().unwrap()).unwrap();
    assert_eq!(without_timings(&csv), without_timings(&local_csv));
    assert_eq!(csv.lines().count(), 3);

    // Everything is cached now: the same sweep written again submits only the collect job.
    let again = parse(&sweep(&r, &args));
    assert_eq!(again["dir"], written["dir"], "same sweep, same directory");
    assert!(again["variants"].is_null() && again["tasks"] == serde_json::json!([]));
    let submit = std::fs::read_to_string(dir.join("submit.sh")).unwrap();
    assert!(!submit.contains("variants.sbatch") && submit.contains("collect.sbatch"));
    let status = Command::new(BIN)
        .arg("--workdir")
        .arg(r.workdir())
        .args(["--json", "status"])
        .output()
        .unwrap();
    let status = parse(&status);
    let states: Vec<&str> = status["sweep_arrays"][0]["variants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["done", "done"]);
}

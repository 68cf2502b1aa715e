//! `snowpen study`: a tiny study end to end (runs CSV, statistics recomputed from it, a rerun
//! that does no DEM work, the same CSV for any `--jobs`) and bad study files.

use super::*;

const STUDY: &str = include_str!("../data/study_tiny.toml");

/// Writes `text` as `tiny.toml` in a new directory; returns (dir, file).
fn study_file(text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tiny.toml");
    std::fs::write(&file, text).unwrap();
    (dir, file)
}

fn study(workdir: &Path, file: &Path, jobs: &str) -> Output {
    Command::new(BIN)
        .arg("--workdir")
        .arg(workdir)
        .args(["--json", "study"])
        .arg(file)
        .args(["--jobs", jobs])
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap()
}

/// The CSV as rows of (column → text).
fn read_csv(path: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            header
                .iter()
                .cloned()
                .zip(rec.unwrap().iter().map(String::from))
                .collect()
        })
        .collect()
}

#[test]
fn tiny_study_writes_every_run_reruns_from_the_cache_and_does_not_depend_on_jobs() {
    let (dir, file) = study_file(STUDY);
    let wd = dir.path().join("wd");
    let s = parse(&study(&wd, &file, "2"));
    assert_eq!(s["failed"], 0, "{s}");
    assert_eq!(s["dem_computed"], 6);
    let csv_path = PathBuf::from(s["files"][0].as_str().unwrap());
    assert!(csv_path.ends_with("study_runs.csv"), "{csv_path:?}");
    let first = std::fs::read(&csv_path).unwrap();
    let rows = read_csv(&csv_path);
    // 3 settings (reference, safety 0.3, safety 0.8) × 2 seeds, setting-major.
    let names: Vec<(String, String)> = rows
        .iter()
        .map(|r| (r["setting"].clone(), r["realisation"].clone()))
        .collect();
    let want: Vec<(String, String)> = [
        "reference",
        "dem.time_step_safety=0.3",
        "dem.time_step_safety=0.8",
    ]
    .iter()
    .flat_map(|s| ["1", "2"].map(|r| (s.to_string(), r.to_string())))
    .collect();
    assert_eq!(names, want);
    let num = |r: &std::collections::BTreeMap<String, String>, c: &str| -> f64 {
        r[c].parse()
            .unwrap_or_else(|_| panic!("column {c} = `{}` is not a number", r[c]))
    };
    for r in &rows {
        assert_eq!(r["status"], "ok", "{r:?}");
        assert!(num(r, "mean_force_N") > 0.0, "{r:?}");
        assert!(num(r, "cpu_time_s") > 0.0, "{r:?}");
        // sphere-steps = spheres × (settling + push) steps.
        assert_eq!(num(r, "sphere_steps"), num(r, "spheres") * num(r, "steps"));
    }
    // A larger time-step safety takes fewer steps on the same sample.
    for seed in 0..2 {
        assert!(num(&rows[2 + seed], "steps") > num(&rows[seed], "steps"));
        assert!(num(&rows[4 + seed], "steps") < num(&rows[seed], "steps"));
    }
    // The statistics, recomputed from the CSV: paired relative errors of the mean force over
    // the 2 seeds, mean ± t(0.975, 1) · s / √2 with t = 12.706204736174694 (scipy).
    for (setting, at) in [(1usize, 2usize), (2, 4)] {
        let e: Vec<f64> = (0..2)
            .map(|k| {
                let x0 = num(&rows[k], "mean_force_N");
                (num(&rows[at + k], "mean_force_N") - x0) / x0.abs()
            })
            .collect();
        let mean = (e[0] + e[1]) / 2.0;
        let sd = ((e[0] - mean).powi(2) + (e[1] - mean).powi(2)).sqrt();
        let half = 12.706204736174694 * sd / 2f64.sqrt();
        let got = &s["stats"][setting]["measures"][0]["error"];
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
        assert!(
            close(got["mean"].as_f64().unwrap(), mean),
            "{got} vs {mean}"
        );
        assert!(
            close(got["half_width"].as_f64().unwrap(), half),
            "{got} vs {half}"
        );
        assert_eq!(got["n"], 2);
    }
    let table = std::fs::read_to_string(csv_path.with_file_name("study_table.md")).unwrap();
    assert!(
        table.contains("| dem.time_step_safety=0.8 | 2 |"),
        "{table}"
    );
    assert!(csv_path.with_file_name("study_pareto.png").exists());

    // The plan of a rerun: every stage of every run cached.
    let out = Command::new(BIN)
        .arg("--workdir")
        .arg(&wd)
        .args(["--json", "study"])
        .arg(&file)
        .arg("--dry-run")
        .output()
        .unwrap();
    let plan = parse(&out);
    let lines = plan.as_array().unwrap();
    assert_eq!(lines.len(), 6);
    for l in lines {
        assert!(
            l["stages"]
                .as_array()
                .unwrap()
                .iter()
                .all(|s| s["fresh"] == true),
            "{l}"
        );
    }

    // A rerun: every run from the cache, no DEM work, the same CSV bytes.
    let again = parse(&study(&wd, &file, "2"));
    assert_eq!(again["dem_computed"], 0);
    assert_eq!(again["dem_reused"], 6);
    assert!(again["runs"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["dem_reused"] == true));
    assert_eq!(std::fs::read(&csv_path).unwrap(), first);

    // One run at a time in a new run directory: the same CSV but for the timing columns.
    let wd1 = dir.path().join("wd1");
    let one = parse(&study(&wd1, &file, "1"));
    assert_eq!(one["dem_computed"], 6);
    let strip = |rows: Vec<std::collections::BTreeMap<String, String>>| {
        rows.into_iter()
            .map(|mut r| {
                r.remove("dem_wall_time_s");
                r.remove("cpu_time_s");
                r
            })
            .collect::<Vec<_>>()
    };
    let rows1 = read_csv(Path::new(one["files"][0].as_str().unwrap()));
    assert_eq!(strip(rows1), strip(rows));
}

#[test]
fn bad_study_files_are_refused_with_the_file_and_the_field() {
    let cases = [
        (STUDY.replace("seeds = [1, 2]", "seedz = [1, 2]"), "seedz"),
        (
            STUDY.replace("dem.time_step_safety", "dem.time_step_safetey"),
            "time_step_safetey",
        ),
        (
            STUDY.replace("[reference.packing]", "[reference.pakcing]"),
            "pakcing",
        ),
        (
            STUDY.replace("values = [0.3, 0.8]", "values = [0.3, -1.0]"),
            "time_step_safety",
        ),
    ];
    for (text, field) in cases {
        let (dir, file) = study_file(&text);
        let out = study(&dir.path().join("wd"), &file, "1");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{field}: accepted\n{err}");
        assert!(
            err.contains(&file.display().to_string()) && err.contains(field),
            "{field}: {err}"
        );
        // Refused before any stage ran (the cache root may exist, no stage directory does).
        let stages = dir.path().join("wd/stages");
        let ran = std::fs::read_dir(&stages).map_or(0, |d| d.count());
        assert_eq!(ran, 0, "{field}: {err}");
    }
}

#[test]
fn a_killed_study_resumes_to_the_results_of_an_uninterrupted_one() {
    // Checkpoints every 100 DEM steps (run control: not in any key, so not in the results).
    let text = STUDY.replace(
        "snapshot_count = 0",
        "snapshot_count = 0\ncheckpoint_interval_steps = 100",
    );
    let (dir, file) = study_file(&text);
    let whole = parse(&study(&dir.path().join("whole"), &file, "2"));
    assert_eq!(whole["failed"], 0);
    // The same study killed (SIGKILL) while its first two runs are inside their DEM, past the
    // checkpoint of step 200.
    let wd = dir.path().join("killed");
    let mut cmd = Command::new(BIN);
    cmd.arg("--workdir")
        .arg(&wd)
        .args(["study"])
        .arg(&file)
        .args(["--jobs", "2"])
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::null());
    let marker = dir.path().join("held");
    let mut child = spawn_held(cmd, &marker, "dem-step@250", 2);
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success(), "{status}");
    assert!(
        !wd.join("studies").exists(),
        "a killed study published no outputs"
    );
    // Rerun: the two killed runs resume from their checkpoints; the CSV is the uninterrupted
    // study's but for the timing columns.
    let resumed = parse(&study(&wd, &file, "2"));
    assert_eq!(resumed["failed"], 0);
    let summary = |run: &Value| -> Value {
        let d = PathBuf::from(run["dem_dir"].as_str().unwrap());
        serde_json::from_str(&std::fs::read_to_string(d.join("penetration_summary.json")).unwrap())
            .unwrap()
    };
    let runs = resumed["runs"].as_array().unwrap();
    let resumed_runs = runs
        .iter()
        .filter(|r| summary(r)["resumed"] == true)
        .count();
    assert_eq!(
        resumed_runs, 2,
        "the two killed runs resumed from a checkpoint"
    );
    let strip = |s: &Value| {
        read_csv(Path::new(s["files"][0].as_str().unwrap()))
            .into_iter()
            .map(|mut r| {
                r.remove("dem_wall_time_s");
                r.remove("cpu_time_s");
                r
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&resumed), strip(&whole));
}

#[test]
fn study_runs_in_parts_then_collects_from_the_cache() {
    let (dir, file) = study_file(STUDY);
    let wd = dir.path().join("wd");
    let part = |only: &str| {
        Command::new(BIN)
            .arg("--workdir")
            .arg(&wd)
            .args(["--json", "study"])
            .arg(&file)
            .args(["--only", only])
            .env("RAYON_NUM_THREADS", "2")
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap()
    };
    // Two array tasks: runs 2 and 5, then 3 (1-based, setting-major).
    let a = parse(&part("2,5"));
    let lines = a.as_array().unwrap();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["run"], 2);
    assert_eq!(lines[0]["setting"], "reference");
    assert_eq!(lines[0]["realisation"], "2");
    assert_eq!(lines[1]["setting"], "dem.time_step_safety=0.8");
    assert!(lines
        .iter()
        .all(|l| l["status"] == "ok" && l["dem_reused"] == false));
    parse(&part("3"));
    assert!(
        !wd.join("studies").exists(),
        "a part writes no study outputs"
    );
    // A run that does not exist is refused.
    let bad = part("7");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("7") && err.contains("1–6"), "{err}");
    // The collect: the three runs come from the cache, the other three are computed.
    let s = parse(&study(&wd, &file, "2"));
    assert_eq!(s["dem_reused"], 3);
    assert_eq!(s["dem_computed"], 3);
    let reused: Vec<bool> = s["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["dem_reused"].as_bool().unwrap())
        .collect();
    assert_eq!(reused, [false, true, true, false, true, false]);
}

/// `snowpen study --slurm` without Slurm: the written scripts name the shared job, the array of
/// `--only` ranges and the collect job with their dependencies; run by hand with bash in the
/// order Slurm would (shared, then the array tasks, then the collect), they give the runs CSV of
/// a local study but for the timing columns; `--dry-run` prints the scripts and writes nothing;
/// bad options are refused.
#[test]
fn study_slurm_array_scripts_run_by_hand_give_the_local_study() {
    let (dir, file) = study_file(STUDY);
    let local = parse(&study(&dir.path().join("local"), &file, "1"));
    assert_eq!(local["failed"], 0);
    let wd = dir.path().join("wd");
    let run = |json: bool, args: &[&str]| {
        Command::new(BIN)
            .arg("--workdir")
            .arg(&wd)
            .args(if json { &["--json"][..] } else { &[] })
            .arg("study")
            .arg(&file)
            .args(args)
            .env("RAYON_NUM_THREADS", "2")
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap()
    };
    let snowpen = |args: &[&str]| run(true, args);
    let slurm = [
        "--slurm",
        "--slurm-batch",
        "4",
        "--slurm-opt=collect:--time=00:30:00",
    ];
    let written = parse(&snowpen(&slurm));
    let array = PathBuf::from(written["dir"].as_str().unwrap());
    assert!(array.starts_with(wd.join("studies")), "{array:?}");
    assert_eq!(written["variant_count"], 6);
    assert_eq!(
        written["tasks"],
        serde_json::json!([1, 2]),
        "6 runs, 4 per task"
    );
    let read = |name: &str| std::fs::read_to_string(array.join(name)).unwrap();
    let f = file.display().to_string();
    for (script, want) in [
        ("shared.sbatch", format!("study '{f}' --only shared\n")),
        (
            "shared.sbatch",
            "(synth, segment, grains, packing of 2 realisations)".into(),
        ),
        ("variants.sbatch", "#SBATCH --array=1-2\n".into()),
        ("variants.sbatch", "#SBATCH --requeue\n".into()),
        ("variants.sbatch", "batch=4\nvariants=6\n".into()),
        (
            "variants.sbatch",
            format!("study '{f}' --only \"$first-$last\"\n"),
        ),
    ] {
        let text = read(script);
        assert!(text.contains(&want), "{script} lacks {want}:\n{text}");
    }
    let collect = read("collect.sbatch");
    assert!(collect.ends_with(&format!("study '{f}'\n")), "{collect}");
    assert!(collect.contains("#SBATCH --time=00:30:00\n"), "{collect}");
    let submit = read("submit.sh");
    for want in [
        "shared=$(submit shared.sbatch)\n",
        "variants=$(submit --dependency=afterok:$shared --kill-on-invalid-dep=yes variants.sbatch)\n",
        "collect=$(submit --dependency=afterany:$variants collect.sbatch)\n",
    ] {
        assert!(submit.contains(want), "{want}:\n{submit}");
    }

    // The jobs, by hand: `#SBATCH` lines are comments to bash.
    let job = |name: &str, task: Option<&str>| {
        let mut c = Command::new("bash");
        c.arg(array.join(name)).stdin(std::process::Stdio::null());
        if let Some(t) = task {
            c.env("SLURM_ARRAY_TASK_ID", t)
                .env("SLURM_ARRAY_JOB_ID", "7");
        }
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "{name} {task:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    job("shared.sbatch", None);
    // The shared stages are cached now: a dry run drops the shared job, still has both tasks,
    // prints the scripts and writes nothing (shared.sbatch stays).
    let dry = snowpen(&["--slurm", "--slurm-batch", "4", "--dry-run"]);
    let dry: Value = serde_json::from_slice(&dry.stdout).unwrap();
    assert!(dry["shared"].is_null(), "{dry}");
    assert_eq!(dry["tasks"], serde_json::json!([1, 2]));
    assert!(
        array.join("shared.sbatch").exists(),
        "--dry-run wrote nothing"
    );
    let text = run(false, &["--slurm", "--slurm-batch", "4", "--dry-run"]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("variants.sbatch <==") && text.contains("#SBATCH --array=1-2\n"),
        "{text}"
    );
    assert!(!text.contains("shared.sbatch <=="), "{text}");
    // `snowpen status` of the study array (this run directory has no run record: the arrays
    // are all it shows), as each task finishes: per run, done from the cache, with the job
    // its task record names.
    let status = || {
        let out = Command::new(BIN)
            .arg("--workdir")
            .arg(&wd)
            .args(["--json", "status"])
            .env_remove("SLURM_CONF")
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        let s = parse(&out);
        assert!(s["sweep_arrays"].is_null(), "{s}");
        assert_eq!(s["study_arrays"].as_array().unwrap().len(), 1, "{s}");
        let a = &s["study_arrays"][0];
        assert_eq!(a["kind"], "study");
        assert_eq!(a["dir"].as_str().unwrap(), array.to_str().unwrap());
        a["variants"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                (
                    v["state"].as_str().unwrap().to_string(),
                    v["job"].as_str().unwrap_or("-").to_string(),
                )
            })
            .collect::<Vec<_>>()
    };
    let states = |want: &[(&str, &str)]| {
        want.iter()
            .map(|(s, j)| (s.to_string(), j.to_string()))
            .collect::<Vec<_>>()
    };
    assert_eq!(status(), states(&[("missing", "-"); 6]));
    let t2 = job("variants.sbatch", Some("2"));
    assert!(t2.contains("runs 5-6"), "{t2}");
    let missing = ("missing", "-");
    assert_eq!(
        status(),
        states(&[
            missing,
            missing,
            missing,
            missing,
            ("done", "7_2"),
            ("done", "7_2")
        ])
    );
    job("variants.sbatch", Some("1"));
    assert_eq!(
        status(),
        states(&[
            ("done", "7_1"),
            ("done", "7_1"),
            ("done", "7_1"),
            ("done", "7_1"),
            ("done", "7_2"),
            ("done", "7_2")
        ])
    );
    let text = Command::new(BIN)
        .arg("--workdir")
        .arg(&wd)
        .arg("status")
        .env_remove("SLURM_CONF")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains(&format!(
            "study array {}: 6 runs: 6 done, 0 running, 0 queued, 0 failed",
            array.display()
        )),
        "{text}"
    );
    job("collect.sbatch", None);
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(wd.join("studies/tiny/study_summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["dem_reused"], 6, "the collect computed no DEM");
    let strip = |csv: &Path| {
        read_csv(csv)
            .into_iter()
            .map(|mut r| {
                r.remove("dem_wall_time_s");
                r.remove("cpu_time_s");
                r
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(
        strip(&wd.join("studies/tiny/study_runs.csv")),
        strip(Path::new(local["files"][0].as_str().unwrap()))
    );

    // Bad options: a clear error, nothing written.
    for (bad, says) in [
        (
            vec!["--slurm", "--slurm-opt=--array=1-3"],
            "--array is set by snowpen",
        ),
        (vec!["--slurm", "--slurm-opt=-p short"], "short forms"),
        (
            vec!["--slurm", "--slurm-batch", "0"],
            "--slurm-batch must be ≥ 1",
        ),
        (vec!["--slurm", "--only", "1"], "neither --only nor --out"),
    ] {
        let out = snowpen(&bad);
        assert!(!out.status.success(), "{bad:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{bad:?}: {err}");
    }
}

//! `snowpen sweep`: reuse of the cached packing, parallel and sequential bits, invalid variants,
//! Ctrl-C, and the Slurm array's parts run by hand.

use super::*;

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
    // `--slurm-batch auto`: from the DEM + post time the cache measured on this packing (the
    // run's own), as few tasks as keep each at a minute of work or more, the variants spread
    // evenly: both variants in one task unless one takes 30 s or more (no Slurm here: sinfo
    // does not answer, the partition's size is unknown).
    let longest = |stage: &str| {
        std::fs::read_dir(r.workdir().join("stages").join(stage))
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
            .map(|e| {
                let m: Value = serde_json::from_str(
                    &std::fs::read_to_string(e.path().join("manifest.json")).unwrap(),
                )
                .unwrap();
                m["wall_time_s"].as_f64().unwrap()
            })
            .fold(0.0, f64::max)
    };
    let t = longest("dem") + longest("post");
    let want = if 2.0 * t < 60.0 { 2 } else { 1 };
    let mut auto = args.clone();
    auto.extend(["--slurm-batch", "auto", "--dry-run"]);
    let a = parse(
        &Command::new(BIN)
            .arg("--workdir")
            .arg(r.workdir())
            .args(["--json", "sweep"])
            .args(&auto)
            .env_remove("SLURM_CONF")
            .env("PATH", "/nonexistent")
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap(),
    );
    assert_eq!(a["batch"], want, "{t} s per variant: {a}");
    assert_eq!(a["tasks"].as_array().unwrap().len(), 2 / want);
    assert!(
        a["estimate"]["notes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n.as_str().unwrap().starts_with("--slurm-batch auto")),
        "{a}"
    );
    let mut bad = args.clone();
    bad.extend(["--slurm-batch", "many"]);
    let out = sweep(&r, &bad);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--slurm-batch `many`") && err.contains("auto"),
        "{err}"
    );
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

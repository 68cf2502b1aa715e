//! `snowpen smp` and `snowpen penetrate`, and Ctrl-C during a run.

use super::*;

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

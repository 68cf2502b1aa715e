//! Fuzzing of the configuration (issue #17): the TOML file (`--config`) and `--set` values.
//!
//! The seed is the full configuration `snowpen config` prints (every parameter with its
//! default). Mutations: extreme numbers (0, −0, 1e300, NaN, inf, subnormal, past the integer
//! limits), duplicated, missing or swapped lines, added or removed fields, truncations, bit
//! flips; `--set` gets random known keys with extreme or mistyped values, and broken keys.
//!
//! Per case, on its own thread under a time limit: no panic, no hang; a refused configuration
//! names the file (TOML) and the field (section, key or line); an accepted one builds every
//! stage of the chain, which validates all parameters (`check()` of every stage's params).

use snowpen::config::{flatten, Config};
use snowpen::pipeline::{Pipeline, Source};
use snowpen_core::fuzz::{
    self, mutate_bytes, mutate_text, FuzzRng, Fuzzer, Verdict, EXTREME_NUMBERS,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

const TOML_CASES: usize = 1500;
const SET_CASES: usize = 1500;

fn keep_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures/snowpen-config")
}

/// Builds every stage of the synthetic chain from `config`.
fn build(config: Config, workdir: &Path) -> anyhow::Result<()> {
    let p = Pipeline::new(config, Source::Synth, workdir)?;
    p.build()?;
    Ok(())
}

/// Section names and `section.key` names of the full configuration.
fn vocabulary(full: &str) -> Vec<String> {
    let table: toml::Table = toml::from_str(full).unwrap();
    let json = serde_json::to_value(&table).unwrap();
    let mut flat = std::collections::BTreeMap::new();
    flatten("", &json, &mut flat);
    let mut v: Vec<String> = flat.keys().cloned().collect();
    v.extend(table.keys().cloned());
    v
}

fn names_a_field(m: &str, vocab: &[String]) -> bool {
    m.contains("line ")
        || m.contains("section")
        || vocab.iter().any(|w| {
            let last = w.rsplit('.').next().unwrap_or(w);
            m.contains(&format!("`{last}`"))
                || m.contains(&format!("{last} "))
                || m.contains(&format!("[{w}]"))
                || m.contains(w.as_str())
        })
}

fn toml_case(path: PathBuf, workdir: PathBuf, vocab: Vec<String>) -> Verdict {
    let result = Config::load(&path).and_then(|c| build(c, &workdir));
    match result {
        Ok(()) => Verdict::Accepted,
        Err(e) => {
            let m = format!("{e:#}");
            if m.contains("case.toml") && names_a_field(&m, &vocab) {
                Verdict::Rejected
            } else {
                Verdict::Failed(format!("error lacks the file or field: {m}"))
            }
        }
    }
}

fn set_case(sets: Vec<String>, workdir: PathBuf, vocab: Vec<String>) -> Verdict {
    let mut c = Config::new();
    let mut result = Ok(());
    for s in &sets {
        if let Err(e) = c.set(s) {
            result = Err(e);
            break;
        }
    }
    let result = result.and_then(|()| build(c, &workdir));
    match result {
        Ok(()) => Verdict::Accepted,
        Err(e) => {
            let m = format!("{e:#}");
            // The key given (or a part of it) or a known field must be named.
            let given = sets.iter().any(|s| {
                let key = s.split('=').next().unwrap_or(s).trim();
                !key.is_empty() && m.contains(key)
            });
            if given || names_a_field(&m, &vocab) {
                Verdict::Rejected
            } else {
                Verdict::Failed(format!("error names no field of {sets:?}: {m}"))
            }
        }
    }
}

#[test]
fn fuzz_toml_config_and_set_values() {
    let full = snowpen::stages::full_config_toml(&Config::new()).unwrap();
    let vocab = vocabulary(&full);
    let keys: Vec<String> = vocab.iter().filter(|k| k.contains('.')).cloned().collect();
    let dir = tempfile::tempdir().unwrap();
    let mut fz = Fuzzer::new(Duration::from_secs(10), &keep_dir());
    let mut rng = FuzzRng::new(fuzz::seed(0x5EED_7031));
    for k in 0..fuzz::cases(TOML_CASES) {
        // A fresh directory per case (overwriting files is slow on ext4: it flushes them).
        let cd = dir.path().join(format!("t{k}"));
        std::fs::create_dir_all(&cd).unwrap();
        let path = cd.join("case.toml");
        let mut m = mutate_text(&full, &mut rng);
        if k % 10 < 3 {
            m = mutate_text(&String::from_utf8_lossy(&m), &mut rng);
        }
        if k % 50 == 0 {
            m = mutate_bytes(&m, &mut rng);
        }
        std::fs::write(&path, &m).unwrap();
        let (p, w, v) = (path.clone(), cd.join("work"), vocab.clone());
        fz.case("toml-config", &format!("case{k}"), &cd, move || {
            toml_case(p, w, v)
        });
    }
    let odd_values = [
        "true",
        "\"text\"",
        "[1, 2]",
        "{ a = 1 }",
        "1979-05-27",
        "'",
        "\"",
        "=",
        "0.5.5",
    ];
    for k in 0..fuzz::cases(SET_CASES) {
        let n = 1 + rng.below(3);
        let sets: Vec<String> = (0..n)
            .map(|_| {
                let key = rng.pick(&keys).clone();
                let key = match rng.below(12) {
                    0 => key.replace('.', ".."),
                    1 => format!("{key}x"),
                    2 => key.split('.').next().unwrap().to_string(),
                    3 => format!("{key}.sub"),
                    _ => key,
                };
                let value = if rng.below(3) == 0 {
                    rng.pick(&odd_values).to_string()
                } else {
                    rng.pick(EXTREME_NUMBERS).to_string()
                };
                match rng.below(15) {
                    0 => key,
                    1 => format!("={value}"),
                    _ => format!("{key}={value}"),
                }
            })
            .collect();
        let cd = dir.path().join(format!("s{k}"));
        let (w, v) = (cd.join("work"), vocab.clone());
        let label = format!("case{k}");
        let kept = cd.join("sets.txt");
        std::fs::create_dir_all(&cd).unwrap();
        std::fs::write(&kept, sets.join("\n")).unwrap();
        fz.case("set-values", &label, &cd, move || set_case(sets, w, v));
    }
    for (name, s) in fz.targets() {
        assert!(s.accepted > 0 && s.rejected > 0, "{name}: {s:?}");
    }
    fz.finish();
}

/// A parameter refused by a stage's own check (not by TOML parsing) named the field but not
/// the configuration file it came from; the build context now names it.
#[test]
fn regression_stage_check_errors_name_the_config_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[packing]\nd = -1.0\n").unwrap();
    let e = Config::load(&path)
        .and_then(|c| build(c, &dir.path().join("work")))
        .unwrap_err();
    let m = format!("{e:#}");
    assert!(
        m.contains("bad.toml") && m.contains("packing") && m.contains('d'),
        "{m}"
    );
}

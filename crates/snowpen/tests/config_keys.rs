//! Every key a configuration section accepts is listed (in the unknown-key error and in
//! `snowpen config`), the optional ones unset by default included, and every listed key is
//! accepted. The fields are found independently of the list: in the params structs' source
//! (following `#[serde(flatten)]` and sub-tables), so adding a field without listing it fails here.

use serde::de::DeserializeOwned;
use serde::Serialize;
use snowpen::config::{known_keys, Config, SectionKeys};
use snowpen::stages::{self, dem, grains, import, packing, post, segment, synth};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The `crates/` directory of the workspace.
fn crates_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The fields `(name, type, flattened)` of `pub struct NAME { … }` in the sources of crate
/// `krate` (one line per field, as rustfmt writes them).
fn struct_fields(krate: &str, name: &str) -> Vec<(String, String, bool)> {
    let mut files = Vec::new();
    rust_files(&crates_dir().join(krate).join("src"), &mut files);
    let header = format!("pub struct {name} {{");
    let text = files
        .iter()
        .map(|f| std::fs::read_to_string(f).unwrap())
        .find(|t| t.lines().any(|l| l.trim() == header))
        .unwrap_or_else(|| panic!("no `{header}` in crates/{krate}/src"));
    let mut lines = text.lines().skip_while(|l| l.trim() != header).skip(1);
    let (mut fields, mut flatten) = (Vec::new(), false);
    for line in lines.by_ref().take_while(|l| l.trim() != "}") {
        let line = line.trim();
        if line.starts_with("#[serde(") && line.contains("flatten") {
            flatten = true;
        } else if let Some((field, ty)) = line.strip_prefix("pub ").and_then(|l| l.split_once(':'))
        {
            let ty = ty.trim().trim_end_matches(',').to_string();
            fields.push((field.trim().to_string(), ty, flatten));
            flatten = false;
        }
    }
    assert!(!fields.is_empty(), "no fields found in {name}");
    fields
}

/// The dotted keys the source of struct `name` declares: its fields, a flattened field's fields
/// in its place, and the fields of a sub-table (a field whose default serialises to a table).
fn source_keys(
    krate: &str,
    name: &str,
    prefix: &str,
    defaults: &toml::Table,
    out: &mut Vec<String>,
) {
    for (field, ty, flatten) in struct_fields(krate, name) {
        if flatten {
            source_keys(krate, &ty, prefix, defaults, out);
        } else if let Some(sub) = defaults.get(&field).and_then(|v| v.as_table()) {
            source_keys(krate, &ty, &format!("{prefix}{field}."), sub, out);
        } else {
            out.push(format!("{prefix}{field}"));
        }
    }
}

/// The dotted leaf keys of a table.
fn leaves(t: &toml::Table, prefix: &str, out: &mut BTreeSet<String>) {
    for (k, v) in t {
        match v.as_table() {
            Some(sub) => leaves(sub, &format!("{prefix}{k}."), out),
            None => {
                out.insert(format!("{prefix}{k}"));
            }
        }
    }
}

/// Values of the types the optional keys have, one of which each must accept.
const TRIAL_VALUES: &[&str] = &[
    "0.5",
    "1",
    "true",
    "[0.5, 0.5]",
    "[0.5, 0.5, 0.5]",
    "[1, 1, 1]",
    "\"x\"",
];

/// Checks one section: the struct's source keys are the listed keys, the unset keys are unset by
/// default, and every listed key is accepted (its value reaches a field of the parameters).
fn check_section<P>(
    section: &str,
    params: fn(&Config) -> anyhow::Result<P>,
    krate: &str,
    name: &str,
) where
    P: Serialize + DeserializeOwned + Default + SectionKeys,
{
    let defaults = match toml::Value::try_from(params(&Config::new()).unwrap()).unwrap() {
        toml::Value::Table(t) => t,
        other => panic!("[{section}] serialises to {other}"),
    };
    let mut listed = BTreeSet::new();
    leaves(&known_keys(&P::default()).unwrap(), "", &mut listed);
    let mut declared = Vec::new();
    source_keys(krate, name, "", &defaults, &mut declared);
    let declared: BTreeSet<String> = declared.into_iter().collect();
    let missing: Vec<_> = declared.difference(&listed).collect();
    assert!(
        missing.is_empty(),
        "[{section}]: fields of {name} (crates/{krate}) not listed: {missing:?}; an Option field \
         unset by default goes into its `SectionKeys::UNSET_KEYS` (crates/snowpen/src/stages/)"
    );
    let extra: Vec<_> = listed.difference(&declared).collect();
    assert!(
        extra.is_empty(),
        "[{section}]: listed keys that {name} has no field for: {extra:?}"
    );
    let mut default_leaves = BTreeSet::new();
    leaves(&defaults, "", &mut default_leaves);
    for (key, meaning) in P::UNSET_KEYS {
        assert!(
            !default_leaves.contains(*key) && !meaning.is_empty(),
            "[{section}] `{key}` is set by default or has no meaning: not an unset key"
        );
    }
    // Every listed key is accepted: a value (its default, or a trial value of the right type
    // for an unset key) goes through the reader and is found in the parameters it gives.
    for key in &listed {
        let path: Vec<&str> = key.split('.').collect();
        let default = path
            .iter()
            .try_fold(&toml::Value::Table(defaults.clone()), |v, p| v.get(p))
            .map(|v| vec![v.clone()]);
        let trials = default.unwrap_or_else(|| {
            TRIAL_VALUES
                .iter()
                .map(|t| snowpen::config::parse_value(t))
                .collect()
        });
        let accepted = trials.into_iter().any(|v| {
            let mut c = Config::new();
            c.set_value(&format!("{section}.{key}"), v.clone()).unwrap();
            c.section::<P>(section).is_ok_and(|p| {
                let back = toml::Value::try_from(&p).unwrap();
                path.iter().try_fold(&back, |v, p| v.get(p)).is_some()
            })
        });
        assert!(accepted, "[{section}] listed key `{key}` is not accepted");
    }
    // An unknown key is refused, and the error lists the unset keys of the section.
    let mut c = Config::new();
    c.set(&format!("{section}.no_such_key=1")).unwrap();
    let Err(e) = c.section::<P>(section) else {
        panic!("[{section}] accepts an unknown key")
    };
    let e = e.to_string();
    assert!(
        e.contains(&format!("unknown key `{section}.no_such_key`")),
        "{e}"
    );
    for (key, _) in P::UNSET_KEYS.iter().filter(|(k, _)| !k.contains('.')) {
        assert!(
            e.contains(key),
            "[{section}] the error does not list `{key}`: {e}"
        );
    }
}

#[test]
fn every_accepted_key_is_listed() {
    check_section("import", import::params, "snowpen", "ImportParams");
    check_section("synth", synth::params, "snowpen-synth", "SynthParams");
    check_section(
        "segment",
        segment::params,
        "snowpen-segment",
        "SegmentParams",
    );
    check_section("grains", grains::params, "snowpen-grains", "GrainsParams");
    check_section(
        "packing",
        packing::params,
        "snowpen-packing",
        "PackingParams",
    );
    check_section("dem", dem::params, "snowpen-penetration", "SceneParams");
    check_section("post", post::params, "snowpen-smp", "AnalysisParams");
    // These are all the sections `snowpen config` prints.
    let text = stages::full_config_toml(&Config::new()).unwrap();
    let printed: toml::Table = toml::from_str(&text).unwrap();
    assert_eq!(
        printed.keys().collect::<Vec<_>>(),
        ["dem", "grains", "import", "packing", "post", "segment", "synth"]
    );
}

/// `snowpen config` is valid TOML that shows every listed key of every section: set ones as
/// `key = value`, unset ones as `# key = (unset: …)` in their table.
#[test]
fn snowpen_config_shows_every_key() {
    let text = stages::full_config_toml(&Config::new()).unwrap();
    let parsed: toml::Table = toml::from_str(&text).unwrap();
    let mut shown = BTreeSet::new();
    let mut table = String::new();
    for line in text.lines() {
        if let Some(h) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = h.to_string();
        } else if let Some((key, rest)) = line.strip_prefix("# ").and_then(|l| l.split_once(" = "))
        {
            if rest.starts_with("(unset: ") && rest.ends_with(')') {
                assert!(shown.insert(format!("{table}.{key}")), "{key} shown twice");
            }
        }
    }
    let mut set = BTreeSet::new();
    leaves(&parsed, "", &mut set);
    assert!(shown.is_disjoint(&set));
    let mut all = BTreeSet::new();
    for (section, t) in &parsed {
        let known = match section.as_str() {
            "import" => known_keys(&import::ImportParams::default()),
            "synth" => known_keys(&snowpen_synth::SynthParams::default()),
            "segment" => known_keys(&snowpen_segment::SegmentParams::default()),
            "grains" => known_keys(&snowpen_grains::GrainsParams::default()),
            "packing" => known_keys(&snowpen_packing::PackingParams::default()),
            "dem" => known_keys(&snowpen_penetration::SceneParams::default()),
            "post" => known_keys(&snowpen_smp::AnalysisParams::default()),
            other => panic!("unexpected section [{other}]"),
        };
        assert!(t.is_table());
        leaves(&known.unwrap(), &format!("{section}."), &mut all);
    }
    let shown_all: BTreeSet<String> = shown.union(&set).cloned().collect();
    assert_eq!(shown_all, all);
    assert!(text.contains(
        "# probe_radius_m = (unset: min(2.5 mm, ¼ of the sample's smaller lateral half-width))"
    ));
    // A value the user sets is printed as a value, no longer as an unset comment.
    let mut c = Config::new();
    c.set("dem.probe_radius_m=0.001").unwrap();
    let text = stages::full_config_toml(&c).unwrap();
    assert!(text.contains("\nprobe_radius_m = 0.001\n") && !text.contains("# probe_radius_m"));
}

//! Run configuration: a TOML file with one section per stage, `--set section.key=value`
//! overrides, and the canonical serialisation of parameters used for cache keys.
//!
//! The driver does not define the stage parameters: each stage crate exports its `XxxParams`
//! (serde, `Default` documented there). [`Config`] keeps the user's raw TOML sections and turns one
//! into a stage's params struct on demand with [`Config::section`], which fills defaults and
//! rejects unknown keys with the file and the field named.

use anyhow::{anyhow, bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The user's configuration: raw TOML sections (after overrides) and where they came from.
#[derive(Debug, Clone, Default)]
pub struct Config {
    table: toml::Table,
    /// The TOML file it was read from, if any (named in error messages).
    pub source: Option<PathBuf>,
}

impl Config {
    /// An empty configuration: every stage uses its defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reads a TOML configuration file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("cannot read configuration file {}", path.display()))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = 1 + valid.iter().filter(|&&b| b == b'\n').count();
            anyhow!(
                "configuration file {}: line {line} is not valid UTF-8 (byte {})",
                path.display(),
                valid.len()
            )
        })?;
        let table: toml::Table = toml::from_str(&text)
            .with_context(|| format!("configuration file {} is not valid TOML", path.display()))?;
        for (name, v) in &table {
            if !v.is_table() {
                bail!(
                    "configuration file {}: top-level key `{name}` must be a section `[{name}]`, found a {}",
                    path.display(),
                    v.type_str()
                );
            }
        }
        Ok(Self {
            table,
            source: Some(path.to_path_buf()),
        })
    }

    /// Parses a configuration from TOML text (used for the configuration stored in a run dir).
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let table: toml::Table =
            toml::from_str(text).context("stored configuration is not valid TOML")?;
        Ok(Self {
            table,
            source: None,
        })
    }

    /// A configuration from a table of sections read from `source` (e.g. a study file's
    /// `[reference]`); `what` names the table in errors (`study.toml [reference]`).
    pub fn from_table(table: toml::Table, source: Option<PathBuf>, what: &str) -> Result<Self> {
        for (name, v) in &table {
            if !v.is_table() {
                bail!(
                    "{what}: key `{name}` must be a section ({what}.{name} with keys), found a {}",
                    v.type_str()
                );
            }
        }
        Ok(Self { table, source })
    }

    /// The configuration as TOML text (only what the user set; defaults stay implicit).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(&self.table).unwrap_or_default()
    }

    /// Applies one `section.key=value` override (`value` is parsed as a TOML value: `0.7`,
    /// `1e6`, `true`, `"text"`; anything else is taken as a string).
    pub fn set(&mut self, assignment: &str) -> Result<()> {
        let (path, value) = parse_assignment(assignment)?;
        self.set_value(&path, value)
    }

    /// Sets the value at a dotted path `section.key[.sub…]`.
    pub fn set_value(&mut self, dotted: &str, value: toml::Value) -> Result<()> {
        let parts: Vec<&str> = dotted.split('.').collect();
        if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
            bail!("`{dotted}` is not of the form section.key (e.g. packing.d)");
        }
        let mut table = &mut self.table;
        for p in &parts[..parts.len() - 1] {
            let entry = table
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = entry
                .as_table_mut()
                .ok_or_else(|| anyhow!("`{dotted}`: `{p}` is a value, not a section"))?;
        }
        table.insert(parts[parts.len() - 1].to_string(), value);
        Ok(())
    }

    /// The raw value at a dotted path, if the user set it.
    pub fn get(&self, dotted: &str) -> Option<&toml::Value> {
        let mut parts = dotted.split('.');
        let mut v = self.table.get(parts.next()?)?;
        for p in parts {
            v = v.as_table()?.get(p)?;
        }
        Some(v)
    }

    /// Names of the sections present in the configuration.
    pub fn section_names(&self) -> Vec<String> {
        self.table.keys().cloned().collect()
    }

    /// The stage parameters of section `name`: defaults filled in, unknown keys rejected.
    pub fn section<P: Serialize + DeserializeOwned + Default + SectionKeys>(
        &self,
        name: &str,
    ) -> Result<P> {
        let where_ = || match &self.source {
            Some(p) => format!("{} (section [{name}] or --set {name}.…)", p.display()),
            None => format!("section [{name}] (--set {name}.…)"),
        };
        let Some(raw) = self.table.get(name) else {
            return Ok(P::default());
        };
        let raw_table = raw
            .as_table()
            .ok_or_else(|| anyhow!("{}: `{name}` must be a section", where_()))?;
        // Start from the serialised defaults so that partial sections work even for params
        // structs without `#[serde(default)]`.
        let mut merged = toml::Value::try_from(P::default())
            .map_err(|e| anyhow!("section [{name}]: cannot serialise defaults: {e}"))?;
        let raw_table = &rename_old_keys(name, raw_table, merged.as_table(), &where_)?;
        // Unknown top-level keys first (their list does not depend on the values), so that
        // structs with and without serde's `deny_unknown_fields` give the same message.
        let defaults = known_keys(&P::default())
            .map_err(|e| anyhow!("section [{name}]: cannot serialise defaults: {e}"))?;
        let mut unknown = Vec::new();
        unknown_keys(raw_table, &defaults, name, false, &mut unknown);
        if !unknown.is_empty() {
            bail!("{}: {}", where_(), unknown_message(&unknown, &defaults));
        }
        let raw = &toml::Value::Table(raw_table.clone());
        merge(&mut merged, raw);
        let params: P = merged.try_into().map_err(|e: toml::de::Error| {
            // Serde on a value does not say which key failed: name the first that fails alone.
            let culprit = raw_table.iter().find_map(|(k, v)| {
                let mut one = toml::Value::try_from(P::default()).ok()?;
                let mut single = toml::Table::new();
                single.insert(k.clone(), v.clone());
                merge(&mut one, &toml::Value::Table(single));
                one.try_into::<P>()
                    .is_err()
                    .then(|| format!(" (`{name}.{k}`)"))
            });
            anyhow!(
                "{}: {}{}",
                where_(),
                e.message().trim(),
                culprit.unwrap_or_default()
            )
        })?;
        // Reject keys of sub-tables the params struct does not know (serde would silently drop
        // them), against the sub-tables of these values (an enum's may depend on its variant).
        let known = known_keys(&params)
            .map_err(|e| anyhow!("section [{name}]: cannot serialise parameters: {e}"))?;
        unknown_keys(raw_table, &known, name, true, &mut unknown);
        if !unknown.is_empty() {
            bail!("{}: {}", where_(), unknown_message(&unknown, &known));
        }
        Ok(params)
    }

    /// Rejects sections that no stage reads (typos such as `[packnig]`).
    pub fn check_sections(&self, known: &[&str]) -> Result<()> {
        for name in self.table.keys() {
            if !known.contains(&name.as_str()) {
                let file = self
                    .source
                    .as_ref()
                    .map(|p| format!("{}: ", p.display()))
                    .unwrap_or_default();
                bail!(
                    "{file}unknown section [{name}] (known sections: {})",
                    known.join(", ")
                );
            }
        }
        Ok(())
    }
}

/// Parameters renamed by the naming pass (docs/config.md): `(section, old key, new key)`. An
/// old key still parses as its new one (the params structs carry the same serde aliases);
/// giving both is refused.
pub const RENAMED_KEYS: &[(&str, &str, &str)] = &[
    ("packing", "d", "deletion_rate"),
    ("dem", "friction", "friction_coefficient"),
    ("dem", "probe_friction", "probe_friction_coefficient"),
    ("dem", "wall_friction", "wall_friction_coefficient"),
    ("dem", "gravity_m_s2", "gravity_m_per_s2"),
];

/// `raw` with the old keys of [`RENAMED_KEYS`] under their new names, where the params struct
/// (its serialised `defaults`) has the new key and not the old one.
fn rename_old_keys(
    section: &str,
    raw: &toml::Table,
    defaults: Option<&toml::Table>,
    where_: &dyn Fn() -> String,
) -> Result<toml::Table> {
    let mut out = raw.clone();
    for (_, old, new) in RENAMED_KEYS.iter().filter(|r| r.0 == section) {
        let applies = defaults.is_some_and(|d| d.contains_key(*new) && !d.contains_key(*old));
        if !applies {
            continue;
        }
        if let Some(v) = out.remove(*old) {
            if out.contains_key(*new) {
                bail!(
                    "{}: `{section}.{old}` is the old name of `{section}.{new}`; give only one",
                    where_()
                );
            }
            out.insert(new.to_string(), v);
        }
    }
    Ok(out)
}

/// Deep-merges `over` into `base` (tables merge key by key; other values replace).
fn merge(base: &mut toml::Value, over: &toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(bv) if bv.is_table() && v.is_table() => merge(bv, v),
                    _ => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, o) => *b = o.clone(),
    }
}

/// What a section's serialised parameters cannot show: its keys that are unset by default
/// (`Option` fields that are `None`; TOML has no "unset" value, so `snowpen config` and the
/// list of valid keys would miss them).
pub trait SectionKeys {
    /// `(key, what leaving it unset means)`; a key below a sub-table is dotted (`ct.snr`). The
    /// test `crates/snowpen/tests/config_keys.rs` checks this against the struct's fields.
    const UNSET_KEYS: &'static [(&'static str, &'static str)];
}

/// Every key `params`' section accepts: its serialised form with the [`SectionKeys::UNSET_KEYS`]
/// added (as empty strings), so that the keys of each (sub-)table are those of the table.
pub fn known_keys<P: Serialize + SectionKeys>(params: &P) -> Result<toml::Table> {
    let mut known = match toml::Value::try_from(params)? {
        toml::Value::Table(t) => t,
        other => bail!(
            "parameters serialise to a {}, not a table",
            other.type_str()
        ),
    };
    for (dotted, _) in P::UNSET_KEYS {
        let mut t = &mut known;
        let mut parts = dotted.split('.').peekable();
        while let Some(p) = parts.next() {
            if parts.peek().is_none() {
                t.entry(p.to_string())
                    .or_insert_with(|| toml::Value::String(String::new()));
                break;
            }
            let entry = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            match entry.as_table_mut() {
                Some(sub) => t = sub,
                None => break,
            }
        }
    }
    Ok(known)
}

/// One key the params struct does not know: its dotted path, the path of its table and the
/// closest known key of that table, if one is close.
struct Unknown {
    path: String,
    table: String,
    suggestion: Option<String>,
}

/// The keys of `raw` that `known` does not have; `deep`: also in sub-tables.
fn unknown_keys(
    raw: &toml::Table,
    known: &toml::Table,
    prefix: &str,
    deep: bool,
    out: &mut Vec<Unknown>,
) {
    for (k, v) in raw {
        let path = format!("{prefix}.{k}");
        match known.get(k) {
            None => out.push(Unknown {
                path,
                table: prefix.to_string(),
                suggestion: closest_key(k, known.keys()).map(|s| format!("{prefix}.{s}")),
            }),
            Some(kv) => {
                if let (true, Some(rt), Some(kt)) = (deep, v.as_table(), kv.as_table()) {
                    unknown_keys(rt, kt, &path, deep, out);
                }
            }
        }
    }
}

/// The message: unknown key `dem.foo` (did you mean …?); valid keys of [dem]: …, one list per
/// table with an unknown key.
fn unknown_message(unknown: &[Unknown], known: &toml::Table) -> String {
    let mut tables: Vec<&str> = Vec::new();
    for u in unknown {
        if !tables.contains(&u.table.as_str()) {
            tables.push(&u.table);
        }
    }
    let keys = unknown
        .iter()
        .map(|u| match &u.suggestion {
            Some(s) => format!("`{}` (did you mean `{s}`?)", u.path),
            None => format!("`{}`", u.path),
        })
        .collect::<Vec<_>>()
        .join(", ");
    let lists = tables
        .iter()
        .map(|t| {
            let mut table = Some(known);
            for p in t.split('.').skip(1) {
                table = table.and_then(|k| k.get(p)).and_then(|v| v.as_table());
            }
            let keys: Vec<&str> = table
                .map(|k| k.keys().map(String::as_str).collect())
                .unwrap_or_default();
            format!("valid keys of [{t}]: {}", keys.join(", "))
        })
        .collect::<Vec<_>>()
        .join("; ");
    let s = if unknown.len() > 1 { "s" } else { "" };
    format!("unknown key{s} {keys}; {lists}")
}

/// The known key closest to `key` in edit distance, if it is close (at most a third of the
/// longer name's characters, or one, differ) or starts with `key` (of 4 characters or more).
fn closest_key<'a>(key: &str, known: impl Iterator<Item = &'a String>) -> Option<&'a str> {
    known
        .map(|k| (edit_distance(key, k), k))
        .filter(|(d, k)| {
            *d <= (k.chars().count().max(key.chars().count()) / 3).max(1)
                || (key.chars().count() >= 4 && k.starts_with(key))
        })
        .min()
        .map(|(_, k)| k.as_str())
}

/// Levenshtein distance between `a` and `b`, in characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// Splits `section.key=value` and parses the value as TOML (bare words become strings).
pub fn parse_assignment(assignment: &str) -> Result<(String, toml::Value)> {
    let (path, value) = assignment.split_once('=').ok_or_else(|| {
        anyhow!("--set `{assignment}`: expected section.key=value (e.g. packing.d=0.7)")
    })?;
    Ok((path.trim().to_string(), parse_value(value.trim())))
}

/// Parses one value as TOML (`0.7`, `1e6`, `true`, `[1, 2]`, `"s"`); a bare word is a string.
pub fn parse_value(text: &str) -> toml::Value {
    let doc = format!("v = {text}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(text.into())),
        Err(_) => toml::Value::String(text.to_string()),
    }
}

/// Splits a sweep assignment `section.key=v1,v2,v3` into one value per variant. Commas inside
/// brackets, braces or quotes do not split (`synth.shape_zyx_vox=[32,32,32],[64,64,64]`).
pub fn parse_sweep(assignment: &str) -> Result<(String, Vec<toml::Value>)> {
    let (path, values) = assignment.split_once('=').ok_or_else(|| {
        anyhow!("--set `{assignment}`: expected section.key=v1,v2,… (e.g. dem.cohesion_pa=1e5,1e6)")
    })?;
    let vals: Vec<toml::Value> = split_top_level(values)
        .into_iter()
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(parse_value)
        .collect();
    if vals.is_empty() {
        bail!("--set `{assignment}`: no values after `=`");
    }
    Ok((path.trim().to_string(), vals))
}

/// Splits at commas that are not inside `[…]`, `{…}` or a quoted string.
fn split_top_level(text: &str) -> Vec<&str> {
    let mut parts = Vec::new();
    let (mut depth, mut quote, mut start) = (0i32, None::<char>, 0);
    for (i, c) in text.char_indices() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '\'') => quote = Some(c),
            (None, '[' | '{') => depth += 1,
            (None, ']' | '}') => depth -= 1,
            (None, ',') if depth <= 0 => {
                parts.push(&text[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&text[start..]);
    parts
}

/// Serialises parameters to JSON with object keys sorted recursively (the cache-key form).
pub fn canonical_value<P: Serialize>(params: &P) -> Result<Value> {
    let v = serde_json::to_value(params).context("cannot serialise parameters")?;
    Ok(sort_keys(v))
}

fn sort_keys(v: Value) -> Value {
    match v {
        Value::Object(m) => {
            let sorted: BTreeMap<String, Value> =
                m.into_iter().map(|(k, v)| (k, sort_keys(v))).collect();
            Value::Object(sorted.into_iter().collect())
        }
        Value::Array(a) => Value::Array(a.into_iter().map(sort_keys).collect()),
        other => other,
    }
}

/// Canonical text of a JSON value: keys sorted at every level, no whitespace, shortest
/// round-trip float form. Equal parameter sets give equal bytes.
pub fn canonical_string(v: &Value) -> String {
    let mut s = String::new();
    write_canonical(v, &mut s);
    s
}

fn write_canonical(v: &Value, out: &mut String) {
    match v {
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String((*k).clone()).to_string());
                out.push(':');
                write_canonical(&m[*k], out);
            }
            out.push('}');
        }
        Value::Array(a) => {
            out.push('[');
            for (i, x) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(x, out);
            }
            out.push(']');
        }
        other => {
            let _ = write!(out, "{other}");
        }
    }
}

/// Flattens a JSON value to `prefix.a.b = value` leaves (for human-readable parameter diffs).
pub fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>) {
    match v {
        Value::Object(m) if !m.is_empty() => {
            for (k, x) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&p, x, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.clone());
        }
    }
}

/// Human-readable differences between two parameter sets of stage `stage`:
/// `parameter packing.d changed 0.8 → 0.7`.
pub fn diff_params(stage: &str, old: &Value, new: &Value) -> Vec<String> {
    let (mut a, mut b) = (BTreeMap::new(), BTreeMap::new());
    flatten(stage, old, &mut a);
    flatten(stage, new, &mut b);
    let mut out = Vec::new();
    for (k, nv) in &b {
        match a.get(k) {
            Some(ov) if ov == nv => {}
            Some(ov) => out.push(format!("parameter {k} changed {} → {}", show(ov), show(nv))),
            None => out.push(format!("parameter {k} added ({})", show(nv))),
        }
    }
    for k in a.keys() {
        if !b.contains_key(k) {
            out.push(format!("parameter {k} removed"));
        }
    }
    out
}

fn show(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Serialize, Deserialize, PartialEq)]
    #[serde(default)]
    struct P {
        d: f64,
        r_min_vox: f64,
        seed: u64,
    }
    impl SectionKeys for P {
        const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[];
    }
    impl Default for P {
        fn default() -> Self {
            Self {
                d: 0.8,
                r_min_vox: 8.0,
                seed: 1,
            }
        }
    }

    /// A file that is not UTF-8 is refused naming the line of the first bad byte.
    #[test]
    fn invalid_utf8_names_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("c.toml");
        std::fs::write(&f, b"[packing]\nr_min_vox = 2.0\nseed = \xff1\n").unwrap();
        let e = Config::load(&f).unwrap_err().to_string();
        assert!(
            e.contains("c.toml") && e.contains("line 3 is not valid UTF-8 (byte 33)"),
            "{e}"
        );
    }

    #[test]
    fn defaults_overrides_and_unknown_keys() {
        let mut c = Config::new();
        assert_eq!(c.section::<P>("packing").unwrap(), P::default());
        c.set("packing.d=0.7").unwrap();
        c.set("packing.r_min_vox=6").unwrap(); // integer literal into an f64 field
        let p: P = c.section("packing").unwrap();
        assert_eq!((p.d, p.r_min_vox, p.seed), (0.7, 6.0, 1));
        c.set("packing.dd=1").unwrap();
        let e = c.section::<P>("packing").unwrap_err().to_string();
        assert!(
            e.contains("unknown key `packing.dd` (did you mean `packing.d`?); valid keys of [packing]: d, r_min_vox, seed"),
            "{e}"
        );
    }

    /// The edit distance of the suggestions, on pairs worked out by hand.
    #[test]
    fn edit_distance_and_closest_key() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("µm", "um"), 1);
        assert_eq!(edit_distance("same", "same"), 0);
        let known: Vec<String> = ["damping", "seed", "verlet_skin_fraction"]
            .map(String::from)
            .into();
        assert_eq!(closest_key("dampnig", known.iter()), Some("damping"));
        assert_eq!(
            closest_key("verlet_skin", known.iter()),
            Some("verlet_skin_fraction")
        );
        assert_eq!(closest_key("probe_radius_m", known.iter()), None);
    }

    /// A value of the wrong type is refused naming its key (serde alone does not say which).
    #[test]
    fn wrong_type_names_the_key() {
        let mut c = Config::new();
        c.set("packing.d=0.7").unwrap();
        c.set("packing.seed=\"many\"").unwrap();
        let e = c.section::<P>("packing").unwrap_err().to_string();
        assert!(
            e.contains("(`packing.seed`)") && !e.contains("packing.d`"),
            "{e}"
        );
    }

    /// A params struct without `#[serde(default)]`: partial sections still work.
    #[derive(Debug, Serialize, Deserialize, PartialEq)]
    struct Strict {
        preset: String,
        inner: Inner,
    }
    #[derive(Debug, Serialize, Deserialize, PartialEq)]
    struct Inner {
        snr: f64,
        grey: u16,
        gain: Option<f64>,
    }
    impl SectionKeys for Strict {
        const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[("inner.gain", "none")];
    }
    impl Default for Strict {
        fn default() -> Self {
            Self {
                preset: "RG".into(),
                inner: Inner {
                    snr: 6.0,
                    grey: 100,
                    gain: None,
                },
            }
        }
    }

    #[test]
    fn partial_sections_fill_defaults_without_serde_default() {
        let mut c = Config::new();
        c.set("synth.inner.snr=3").unwrap();
        let p: Strict = c.section("synth").unwrap();
        assert_eq!(
            p,
            Strict {
                preset: "RG".into(),
                inner: Inner {
                    snr: 3.0,
                    grey: 100,
                    gain: None,
                }
            }
        );
        c.set("synth.inner.gray=1").unwrap();
        let e = c.section::<Strict>("synth").unwrap_err().to_string();
        // A sub-table's unknown key lists that table's keys, the unset one included.
        assert!(
            e.contains("`synth.inner.gray` (did you mean `synth.inner.grey`?); valid keys of [synth.inner]: gain, grey, snr"),
            "{e}"
        );
    }

    #[test]
    fn wrong_type_names_the_field() {
        let mut c = Config::new();
        c.set("packing.d=abc").unwrap();
        let e = format!("{:#}", c.section::<P>("packing").unwrap_err());
        assert!(e.contains("packing") && e.contains("d"), "{e}");
        assert!(c.set("nodot=1").is_err());
        assert!(c.set("packing.d").is_err());
    }

    #[test]
    fn unknown_section_is_rejected() {
        let mut c = Config::new();
        c.set("packnig.d=1").unwrap();
        let e = c.check_sections(&["packing"]).unwrap_err().to_string();
        assert!(e.contains("[packnig]"), "{e}");
    }

    #[test]
    fn canonical_form_is_order_independent() {
        let a: Value = serde_json::from_str(r#"{"b":1,"a":{"y":2.5,"x":[1,2]}}"#).unwrap();
        let b: Value = serde_json::from_str(r#"{"a":{"x":[1,2],"y":2.5},"b":1}"#).unwrap();
        assert_eq!(canonical_string(&a), canonical_string(&b));
        assert_eq!(canonical_string(&a), r#"{"a":{"x":[1,2],"y":2.5},"b":1}"#);
    }

    #[test]
    fn diff_reports_changed_values() {
        let a = canonical_value(&P::default()).unwrap();
        let b = canonical_value(&P {
            d: 0.7,
            ..P::default()
        })
        .unwrap();
        assert_eq!(
            diff_params("packing", &a, &b),
            vec!["parameter packing.d changed 0.8 → 0.7"]
        );
        assert!(diff_params("packing", &a, &a).is_empty());
    }

    #[test]
    fn sweep_values_split() {
        let (k, v) = parse_sweep("dem.cohesion_pa=1e5, 1e6,1e7").unwrap();
        assert_eq!(k, "dem.cohesion_pa");
        assert_eq!(
            v,
            vec![
                toml::Value::Float(1e5),
                toml::Value::Float(1e6),
                toml::Value::Float(1e7)
            ]
        );
        assert!(parse_sweep("dem.cohesion_pa=").is_err());
        // Arrays and quoted strings keep their commas.
        let (_, v) = parse_sweep("synth.shape_zyx_vox=[32, 32,32],[64,64,64]").unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[1], parse_value("[64,64,64]"));
        assert_eq!(v[0].as_array().unwrap().len(), 3);
        let (_, v) = parse_sweep(r#"x.s="a,b",c"#).unwrap();
        assert_eq!(
            v,
            vec![
                toml::Value::String("a,b".into()),
                toml::Value::String("c".into())
            ]
        );
    }

    #[test]
    fn config_file_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, "[packing\nd = 1").unwrap();
        let e = format!("{:#}", Config::load(&f).unwrap_err());
        assert!(e.contains("bad.toml"), "{e}");
        std::fs::write(&f, "d = 1").unwrap();
        let e = format!("{:#}", Config::load(&f).unwrap_err());
        assert!(e.contains("bad.toml") && e.contains("section"), "{e}");
    }
}

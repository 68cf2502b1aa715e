//! `smp`: SMP analysis of `.pnt` (or simulated `distance_mm,force_N` CSV) files in a batch.

use crate::config::Config;
use crate::stages::{self};
use anyhow::{Context, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Output names of an `smp` batch, one per input, in order: the file stem; an input whose stem
/// an earlier input of the batch already took gets the first free `<stem>-2`, `<stem>-3`, …
/// (so `a/S1.pnt b/S1.pnt S1.csv` → `S1`, `S1-2`, `S1-3`). Names are compared without regard to
/// case, so the outputs stay distinct on case-insensitive file systems. Outputs are
/// `<name>_samples.csv` etc.
pub fn smp_output_names(files: &[PathBuf]) -> Vec<String> {
    let mut taken: std::collections::BTreeSet<String> = Default::default();
    files
        .iter()
        .map(|f| {
            let stem = f
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "profile".into());
            let mut name = stem.clone();
            let mut k = 2;
            while taken.contains(&name.to_lowercase()) {
                name = format!("{stem}-{k}");
                k += 1;
            }
            taken.insert(name.to_lowercase());
            name
        })
        .collect()
}

/// Analyses SMP files (`.pnt`, or `distance_mm,force_N` CSV) into `out`; one line per file
/// (`input`, `name` = output prefix per [`smp_output_names`], `ok`, `report` or `error`).
/// A bad file is reported and the batch goes on. Returns (reports as JSON, number of failures).
pub fn smp(config: &Config, files: &[PathBuf], out: &Path) -> Result<(Vec<Value>, usize)> {
    config.check_sections(&crate::pipeline::known_sections())?;
    let params = stages::post::params(config)?;
    let valid = params.check().context("section [post]")?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let files = expand_smp_inputs(files)?;
    let names = smp_output_names(&files);
    // Files are independent and write distinct names: analyse them in parallel, report in order.
    use rayon::prelude::*;
    let results: Vec<std::result::Result<_, String>> = files
        .par_iter()
        .zip(&names)
        .map(|(f, name)| {
            if f.is_dir() {
                return Err(format!(
                    "{}: a directory with no .pnt or .csv file in it",
                    f.display()
                ));
            }
            snowpen_smp::Profile::read(f)
                .and_then(|mut p| {
                    p.name = name.clone();
                    snowpen_smp::analyse::analyse_loaded(&p, out, &valid)
                })
                .map_err(|e| e.to_string())
        })
        .collect();
    let mut failures = 0;
    let mut lines = Vec::new();
    for ((f, name), r) in files.iter().zip(&names).zip(results) {
        match r {
            Ok(rep) => lines.push(json!({ "input": f, "name": name, "ok": true, "report": rep })),
            Err(e) => {
                failures += 1;
                lines.push(json!({ "input": f, "name": name, "ok": false, "error": e }));
            }
        }
    }
    Ok((lines, failures))
}

/// The inputs of `smp` with each directory replaced by its `.pnt` and `.csv` files (any case,
/// not recursive, sorted by name). A directory without any stays in the list (and is reported).
pub fn expand_smp_inputs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if !p.is_dir() {
            out.push(p.clone());
            continue;
        }
        let mut found: Vec<PathBuf> = std::fs::read_dir(p)
            .with_context(|| format!("cannot list {}", p.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| {
                f.is_file()
                    && f.extension().is_some_and(|x| {
                        let x = x.to_string_lossy().to_ascii_lowercase();
                        x == "pnt" || x == "csv"
                    })
            })
            .collect();
        found.sort();
        if found.is_empty() {
            out.push(p.clone());
        }
        out.extend(found);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smp_names_are_unique_and_predictable() {
        let files: Vec<PathBuf> = ["a/S1.pnt", "b/S1.pnt", "S1.csv", "S1-2.pnt", "x/S2.pnt"]
            .iter()
            .map(PathBuf::from)
            .collect();
        assert_eq!(
            smp_output_names(&files),
            ["S1", "S1-2", "S1-3", "S1-2-2", "S2"]
        );
        // Case-insensitive comparison: S1.pnt and s1.pnt cannot overwrite each other.
        let files: Vec<PathBuf> = ["S1.pnt", "s1.PNT"].iter().map(PathBuf::from).collect();
        assert_eq!(smp_output_names(&files), ["S1", "s1-2"]);
        // A lone file keeps its stem.
        assert_eq!(
            smp_output_names(&[PathBuf::from("d/S37M0876.pnt")]),
            ["S37M0876"]
        );
    }
}

//! SnowEx 2020, Grand Mesa pit 2S7 (`../shared/data/snowex_2s7_smp_microct`, SOURCES.md): the
//! µCT layer table from the CTAn reports, and the statistics of the three SMP profiles of the
//! pit per µCT layer (docs/validation-snowex.md, `examples/validation_snowex.rs`).
//!
//! **Layer table.** One row per report. The height span [cm above ground] comes from the file
//! name (`2s7_<top>-<bottom>cm_…`); a name ending in `_actually<top>-<bottom>[redo]` is the
//! authors' correction and gives the span instead. A scan is a redo of rank N when its name says
//! `_redoN` (`_redo` = 1, also after `actually…`); for each span the reports of the highest rank
//! are used and the others are kept as superseded. Two used reports of one span (50–48 cm: a
//! `_redo` and a relabelled `…actually50-48redo`) are both kept as repeat scans, not averaged.
//!
//! **SMP.** Surface and ground by [`snowpen_smp::markers`]: the surface by the sustained rule
//! (`detect_surface_sustained`: snowmicropyn's rising window, kept if the next 10 mm are above the
//! air band, so a force excursion in air is not taken for the surface), with snowmicropyn's own
//! surface kept beside it; the ground by snowmicropyn's rule. The snowpack
//! is the samples with surface ≤ distance < ground, with depth z measured from its first sample
//! (snowmicropyn's `samples_within_snowpack`). Height above ground = field-note snow depth − z.
//! Per layer: median and mean of the samples in the layer; shot-noise λ, f₀, δ (2.5 mm windows,
//! 50 % overlap) and P2015 (2.5 mm) / CR2020 (1 mm) density and SSA as the mean over the windows
//! whose centres lie in the layer, windows computed on the snowpack as snowmicropyn computes
//! them with `snowpack_only=True`.

use crate::ctan::{read_report, CtanReport};
use anyhow::{anyhow, bail, Context, Result};
use snowpen_smp::markers::{detect_ground, detect_surface, detect_surface_sustained};
use snowpen_smp::shotnoise::shot_noise;
use snowpen_smp::{Parameterization, Profile, ShotNoiseParams};
use std::path::{Path, PathBuf};

/// What a report's file name says.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanName {
    /// Top of the sample [cm above ground].
    pub top_cm: f64,
    /// Bottom of the sample [cm above ground].
    pub bottom_cm: f64,
    /// Redo rank (0 = first scan).
    pub redo: u32,
    /// The span in front of `_actually…` when the name corrects it.
    pub named_span_cm: Option<(f64, f64)>,
}

fn span(s: &str) -> Option<(f64, f64)> {
    let (a, b) = s.split_once('-')?;
    let (a, b) = (a.parse::<f64>().ok()?, b.parse::<f64>().ok()?);
    (a.is_finite() && b.is_finite() && a > b).then_some((a, b))
}

fn redo_rank(s: &str) -> Option<u32> {
    let at = s.find("redo")?;
    let digits: String = s[at + 4..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    Some(digits.parse().unwrap_or(1))
}

/// Parses `2s7_<top>-<bottom>cm_…[_redoN]…[_actually<top>-<bottom>[redo]].txt`.
pub fn parse_scan_name(file_name: &str) -> Result<ScanName> {
    let bad = |why: &str| anyhow!("report name `{file_name}`: {why}");
    let rest = file_name
        .split_once('_')
        .map(|(_, r)| r)
        .ok_or_else(|| bad("no `<pit>_` prefix"))?;
    let (named, after) = rest
        .split_once("cm_")
        .ok_or_else(|| bad("no `<top>-<bottom>cm_` span"))?;
    let named =
        span(named).ok_or_else(|| bad("the span is not `<top>-<bottom>` with top > bottom"))?;
    if let Some(at) = after.find("actually") {
        let tail = &after[at + "actually".len()..];
        let digits: String = tail
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == '-')
            .collect();
        let (top_cm, bottom_cm) =
            span(&digits).ok_or_else(|| bad("`actually` is not followed by `<top>-<bottom>`"))?;
        return Ok(ScanName {
            top_cm,
            bottom_cm,
            redo: redo_rank(tail).unwrap_or(0),
            named_span_cm: Some(named),
        });
    }
    Ok(ScanName {
        top_cm: named.0,
        bottom_cm: named.1,
        redo: redo_rank(after).unwrap_or(0),
        named_span_cm: None,
    })
}

/// One report in the layer table.
#[derive(Debug, Clone)]
pub struct Layer {
    /// File name.
    pub file: String,
    /// What the name says.
    pub name: ScanName,
    /// Whether this report gives the layer's values (false: superseded by a redo).
    pub used: bool,
    /// How the name was read and why the row is used or not.
    pub note: String,
    /// The report.
    pub report: CtanReport,
}

fn cm(v: f64) -> String {
    format!("{v}")
}

/// Reads every `*.txt` report of `dir` into the layer table (rules in the module docs), sorted
/// from the top of the snowpack down (then by file name).
pub fn layer_table(dir: &Path) -> Result<Vec<Layer>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "txt"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no CTAn reports (*.txt) in {}", dir.display());
    }
    let mut rows = Vec::new();
    for path in files {
        let file = path
            .file_name()
            .expect("a file")
            .to_string_lossy()
            .into_owned();
        let name = parse_scan_name(&file)?;
        let report = read_report(&path)?;
        rows.push(Layer {
            file,
            name,
            used: true,
            note: String::new(),
            report,
        });
    }
    let same_span = |a: &ScanName, b: &ScanName| a.top_cm == b.top_cm && a.bottom_cm == b.bottom_cm;
    for i in 0..rows.len() {
        let mut notes = Vec::new();
        let n = &rows[i].name;
        if let Some((t, b)) = n.named_span_cm {
            notes.push(format!(
                "named {}–{} cm, corrected by its name to {}–{} cm",
                cm(t),
                cm(b),
                cm(n.top_cm),
                cm(n.bottom_cm)
            ));
        }
        if n.redo > 0 {
            notes.push(format!("redo scan (rank {})", n.redo));
        }
        let others: Vec<&Layer> = rows
            .iter()
            .enumerate()
            .filter(|&(j, r)| j != i && same_span(&r.name, n))
            .map(|(_, r)| r)
            .collect();
        let best = others.iter().map(|r| r.name.redo).max();
        match best {
            Some(b) if b > n.redo => {
                let by: Vec<&str> = others
                    .iter()
                    .filter(|r| r.name.redo == b)
                    .map(|r| r.file.as_str())
                    .collect();
                notes.push(format!("superseded by the redo {}", by.join(" and ")));
                rows[i].used = false;
            }
            _ => {
                let repeats: Vec<&str> = others
                    .iter()
                    .filter(|r| r.name.redo == n.redo)
                    .map(|r| r.file.as_str())
                    .collect();
                if !repeats.is_empty() {
                    notes.push(format!(
                        "repeat scan of the span, kept beside {}",
                        repeats.join(" and ")
                    ));
                }
                let lower: Vec<&str> = others
                    .iter()
                    .filter(|r| r.name.redo < n.redo)
                    .map(|r| r.file.as_str())
                    .collect();
                if !lower.is_empty() {
                    notes.push(format!("supersedes {}", lower.join(" and ")));
                }
            }
        }
        rows[i].note = notes.join("; ");
    }
    rows.sort_by(|a, b| {
        b.name
            .top_cm
            .total_cmp(&a.name.top_cm)
            .then(b.name.bottom_cm.total_cmp(&a.name.bottom_cm))
            .then(a.file.cmp(&b.file))
    });
    Ok(rows)
}

/// Snow depth [mm] of each SMP file suffix (e.g. `1255`) of pit `pit` in the SnowEx SMP field
/// notes CSV (columns: date, pit, SMP, file suffix, orientation, snow depth [cm], …).
pub fn field_snow_depths_mm(path: &Path, pit: &str) -> Result<Vec<(String, f64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() < 6 || cells[1] != pit {
            continue;
        }
        if cells[5].is_empty() {
            continue;
        }
        let depth_cm: f64 = cells[5].parse().map_err(|_| {
            anyhow!(
                "{}:{}: snow depth `{}` of SMP file {} is not a number",
                path.display(),
                i + 1,
                cells[5],
                cells[3]
            )
        })?;
        out.push((cells[3].to_string(), depth_cm * 10.0));
    }
    if out.is_empty() {
        bail!("{}: no SMP row of pit {pit}", path.display());
    }
    Ok(out)
}

/// Optical SSA profile `(height [cm above ground], SSA [m² kg⁻¹])` from the SnowEx database CSV
/// (`depth` and `value` columns; the database counts depth up from the ground).
pub fn optical_ssa(path: &Path) -> Result<Vec<(f64, f64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    let (_, header) = lines
        .next()
        .ok_or_else(|| anyhow!("{}: empty", path.display()))?;
    let cols: Vec<&str> = header.split(',').collect();
    let col = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .ok_or_else(|| anyhow!("{}: no `{name}` column", path.display()))
    };
    let (depth, value) = (col("depth")?, col("value")?);
    let mut out = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != cols.len() {
            bail!(
                "{}:{}: {} cells, the header has {}",
                path.display(),
                i + 1,
                cells.len(),
                cols.len()
            );
        }
        let num = |k: usize, what: &str| {
            cells[k].parse::<f64>().map_err(|_| {
                anyhow!(
                    "{}:{}: {what} `{}` is not a number",
                    path.display(),
                    i + 1,
                    cells[k]
                )
            })
        };
        out.push((num(depth, "depth")?, num(value, "value")?));
    }
    Ok(out)
}

/// Surface and ground of one SMP profile and its snowpack.
#[derive(Debug, Clone)]
pub struct SmpSnowpack {
    /// Profile name (file stem).
    pub name: String,
    /// Surface used [mm of recorded distance]: the sustained rule's
    /// (`snowpen_smp::markers::detect_surface_sustained`).
    pub surface_mm: f64,
    /// Surface by snowmicropyn's rule (`snowpen_smp::markers::detect_surface`) [mm of recorded
    /// distance]; equal to `surface_mm` unless a force excursion in air comes first.
    pub surface_snowmicropyn_mm: f64,
    /// Detected ground [mm of recorded distance] (the last sample when not reached).
    pub ground_mm: f64,
    /// Whether the force reached the overload (the ground rule applied).
    pub ground_reached: bool,
    /// Field-note snow depth [mm].
    pub snow_depth_mm: f64,
    /// Depth below the surface of each snowpack sample [mm].
    pub z_mm: Vec<f64>,
    /// Force of each snowpack sample [N].
    pub force_n: Vec<f64>,
}

/// Reads a `.pnt` profile and cuts its snowpack (module docs).
pub fn smp_snowpack(pnt: &Path, snow_depth_mm: f64) -> Result<SmpSnowpack> {
    let p = Profile::from_pnt(pnt)?;
    let overload = match &p.source {
        snowpen_smp::profile::ProfileSource::Pnt(h) => h.overload_n as f64,
        _ => unreachable!("read from a .pnt"),
    };
    let surface = detect_surface_sustained(&p.distance_mm, &p.force_n)?
        .ok_or_else(|| anyhow!("{}: no surface found", pnt.display()))?;
    let surface_snowmicropyn = detect_surface(&p.distance_mm, &p.force_n)?
        .ok_or_else(|| anyhow!("{}: no surface found by snowmicropyn's rule", pnt.display()))?;
    let ground = detect_ground(&p.distance_mm, &p.force_n, overload)?;
    let reached = p.force_n.iter().cloned().fold(f64::NEG_INFINITY, f64::max) >= overload;
    let (mut z, mut f) = (Vec::new(), Vec::new());
    for (&d, &force) in p.distance_mm.iter().zip(&p.force_n) {
        if d >= surface && d < ground {
            z.push(d);
            f.push(force);
        }
    }
    let Some(&z0) = z.first() else {
        bail!(
            "{}: no sample between surface {surface} mm and ground {ground} mm",
            pnt.display()
        );
    };
    z.iter_mut().for_each(|v| *v -= z0);
    Ok(SmpSnowpack {
        name: p.name,
        surface_mm: surface,
        surface_snowmicropyn_mm: surface_snowmicropyn,
        ground_mm: ground,
        ground_reached: reached,
        snow_depth_mm,
        z_mm: z,
        force_n: f,
    })
}

/// The SMP statistics of one profile over one µCT layer (`None`: no sample or window there).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LayerStats {
    /// Depth range used below the SMP surface [mm] (the layer clipped to the snowpack).
    pub z_range_mm: Option<(f64, f64)>,
    /// Samples in the layer.
    pub samples: usize,
    /// Median force [N].
    pub median_force_n: Option<f64>,
    /// Mean force [N].
    pub mean_force_n: Option<f64>,
    /// Mean shot-noise intensity λ over the windows [mm⁻¹].
    pub lambda_per_mm: Option<f64>,
    /// Mean rupture force f₀ [N].
    pub f0_n: Option<f64>,
    /// Mean deflection δ [mm].
    pub delta_mm: Option<f64>,
    /// Mean P2015 density [kg m⁻³].
    pub p2015_density_kg_m3: Option<f64>,
    /// Mean P2015 SSA [m² kg⁻¹].
    pub p2015_ssa_m2_per_kg: Option<f64>,
    /// Mean CR2020 density [kg m⁻³].
    pub cr2020_density_kg_m3: Option<f64>,
    /// Mean CR2020 SSA [m² kg⁻¹].
    pub cr2020_ssa_m2_per_kg: Option<f64>,
}

fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.flatten().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The windowed analyses of a snowpack, computed once.
pub struct SmpAnalyses {
    shot_noise: Vec<snowpen_smp::ShotNoiseWindow>,
    p2015: Vec<snowpen_smp::DensitySsa>,
    cr2020: Vec<snowpen_smp::DensitySsa>,
}

/// Shot noise (2.5 mm, 50 %) and the two parameterisations over a snowpack.
pub fn analyse(s: &SmpSnowpack) -> Result<SmpAnalyses> {
    Ok(SmpAnalyses {
        shot_noise: shot_noise(&s.z_mm, &s.force_n, &ShotNoiseParams::default().check()?)?,
        p2015: Parameterization::P2015.compute(&s.z_mm, &s.force_n)?,
        cr2020: Parameterization::CR2020.compute(&s.z_mm, &s.force_n)?,
    })
}

/// Statistics of snowpack `s` (analyses `a`) over the layer `top_cm`..`bottom_cm` above ground.
pub fn layer_stats(s: &SmpSnowpack, a: &SmpAnalyses, top_cm: f64, bottom_cm: f64) -> LayerStats {
    let len = s.z_mm.last().copied().unwrap_or(0.0);
    let z0 = (s.snow_depth_mm - top_cm * 10.0).max(0.0);
    let z1 = (s.snow_depth_mm - bottom_cm * 10.0).min(len);
    if z1 <= z0 {
        return LayerStats::default();
    }
    let inside = |z: f64| z >= z0 && z < z1;
    let f: Vec<f64> = s
        .z_mm
        .iter()
        .zip(&s.force_n)
        .filter(|(&z, _)| inside(z))
        .map(|(_, &f)| f)
        .collect();
    let sn: Vec<_> = a
        .shot_noise
        .iter()
        .filter(|w| inside(w.distance_mm))
        .collect();
    let p = |rows: &[snowpen_smp::DensitySsa]| -> (Option<f64>, Option<f64>) {
        let r: Vec<_> = rows.iter().filter(|w| inside(w.distance_mm)).collect();
        (
            mean_of(r.iter().map(|w| w.density_kg_m3)),
            mean_of(r.iter().map(|w| w.ssa_m2_per_kg)),
        )
    };
    let (p15d, p15s) = p(&a.p2015);
    let (cr20d, cr20s) = p(&a.cr2020);
    LayerStats {
        z_range_mm: Some((z0, z1)),
        samples: f.len(),
        median_force_n: snowpen_core::median(&f),
        mean_force_n: (!f.is_empty()).then(|| f.iter().sum::<f64>() / f.len() as f64),
        lambda_per_mm: mean_of(sn.iter().map(|w| w.lambda_per_mm)),
        f0_n: mean_of(sn.iter().map(|w| w.f0_n)),
        delta_mm: mean_of(sn.iter().map(|w| w.delta_mm)),
        p2015_density_kg_m3: p15d,
        p2015_ssa_m2_per_kg: p15s,
        cr2020_density_kg_m3: cr20d,
        cr2020_ssa_m2_per_kg: cr20s,
    }
}

/// Mean, sample SD (n − 1; `None` below 2 values), min and max of the present values.
pub fn spread(values: &[Option<f64>]) -> Option<(f64, Option<f64>, f64, f64)> {
    let v: Vec<f64> = values.iter().flatten().copied().collect();
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.len() > 1)
        .then(|| (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    let min = v.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    Some((mean, sd, min, max))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_names_give_span_redo_rank_and_correction() {
        let n = parse_scan_name("2s7_12-10cm_20um_rec_voi_.batman.txt").unwrap();
        assert_eq!(
            (n.top_cm, n.bottom_cm, n.redo, n.named_span_cm),
            (12.0, 10.0, 0, None)
        );
        let n = parse_scan_name("2s7_18.5-16.5cm_20um_rec_voi_.batman.txt").unwrap();
        assert_eq!((n.top_cm, n.bottom_cm), (18.5, 16.5));
        assert_eq!(
            parse_scan_name("2s7_45-43cm_20um_redo_rec_voi_.batman.txt")
                .unwrap()
                .redo,
            1
        );
        assert_eq!(
            parse_scan_name("2s7_16-14cm_20um_redo3_rec_voi__voi_.batman.txt")
                .unwrap()
                .redo,
            3
        );
        let n = parse_scan_name("2s7_62-60cm_20um_rec_voi_.batman_actually50-48redo.txt").unwrap();
        assert_eq!(
            (n.top_cm, n.bottom_cm, n.redo, n.named_span_cm),
            (50.0, 48.0, 1, Some((62.0, 60.0)))
        );
        let n = parse_scan_name("2s7_80-78cm_20um_rec_voi_.ctan_actually78-76.txt").unwrap();
        assert_eq!((n.top_cm, n.bottom_cm, n.redo), (78.0, 76.0, 0));
        for bad in [
            "nounderscore.txt",
            "2s7_10-12cm_x.txt",
            "2s7_abc.txt",
            "2s7_5-3cm_actuallyX.txt",
        ] {
            let e = parse_scan_name(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn layer_stats_clip_to_the_snowpack_and_average_windows_inside() {
        // 1000 mm of snowpack at 0.1 mm, force = 1 N above z = 500 mm and 3 N below; snow
        // depth 800 mm: the layer 40–30 cm above ground is z = 400..500 mm (all 1 N), the
        // layer 90–70 cm is clipped to z = 0..100 mm, the layer 5–0 cm lies below the
        // recorded snowpack's z = 750..800 mm: all within, 3 N.
        let z: Vec<f64> = (0..10_000).map(|i| i as f64 * 0.1).collect();
        let f: Vec<f64> = z
            .iter()
            .map(|&z| if z < 500.0 { 1.0 } else { 3.0 })
            .collect();
        let s = SmpSnowpack {
            name: "t".into(),
            surface_mm: 0.0,
            surface_snowmicropyn_mm: 0.0,
            ground_mm: 1000.0,
            ground_reached: false,
            snow_depth_mm: 800.0,
            z_mm: z,
            force_n: f,
        };
        let a = SmpAnalyses {
            shot_noise: Vec::new(),
            p2015: vec![
                snowpen_smp::DensitySsa {
                    distance_mm: 450.0,
                    density_kg_m3: Some(100.0),
                    ssa_m2_per_kg: Some(20.0),
                },
                snowpen_smp::DensitySsa {
                    distance_mm: 460.0,
                    density_kg_m3: Some(200.0),
                    ssa_m2_per_kg: None,
                },
                snowpen_smp::DensitySsa {
                    distance_mm: 500.0,
                    density_kg_m3: Some(900.0),
                    ssa_m2_per_kg: Some(1.0),
                },
            ],
            cr2020: Vec::new(),
        };
        let l = layer_stats(&s, &a, 40.0, 30.0);
        assert_eq!(l.z_range_mm, Some((400.0, 500.0)));
        assert_eq!(l.samples, 1000);
        assert_eq!((l.median_force_n, l.mean_force_n), (Some(1.0), Some(1.0)));
        // Windows at 450 and 460 mm are inside; 500 mm is not (end excluded).
        assert_eq!(l.p2015_density_kg_m3, Some(150.0));
        assert_eq!(l.p2015_ssa_m2_per_kg, Some(20.0));
        assert_eq!((l.lambda_per_mm, l.cr2020_density_kg_m3), (None, None));
        assert_eq!(
            layer_stats(&s, &a, 90.0, 70.0).z_range_mm,
            Some((0.0, 100.0))
        );
        assert_eq!(layer_stats(&s, &a, 5.0, 0.0).mean_force_n, Some(3.0));
        assert_eq!(layer_stats(&s, &a, 100.0, 85.0), LayerStats::default());
        let (m, sd, lo, hi) = spread(&[Some(1.0), None, Some(3.0)]).unwrap();
        assert_eq!((m, sd, lo, hi), (2.0, Some(2f64.sqrt()), 1.0, 3.0));
        assert_eq!(spread(&[None]), None);
    }
}

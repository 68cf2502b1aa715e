//! Synthetic samples matched to the µCT layers of SnowEx pit 2S7 (issue #22 item 3; rules in
//! `snowpen_lab::synth_match`).
//!
//! `cargo run --release -p snowpen-lab --example synth_match -- calibrate [--n N]`: the ratio
//! g = SSA_measured / SSA_target of each preset on samples generated with the sphere radius
//! 3 / (ρ_ice SSA), and its fit (`ssa_ratio_coefficients`, from which `shape_factor` follows);
//! densities 150, 250, 350, 450 kg m⁻³, SSA 12, 18, 26 m² kg⁻¹, seeds 1–3.
//!
//! `cargo run --release -p snowpen-lab --example synth_match -- table [--n N] [--seeds S]
//! [--spans T-B,…] [--csv FILE] [--data DIR] [--docs DIR]`: every used layer (or those of
//! `--spans`) × seeds 1..=S (default 3) at the layer's pixel
//! size, N³ voxels (default 128); writes `DOCS/data/snowex_2s7_synth_match.csv` (one row per
//! layer and seed) and the tables between the `synth_match` markers of
//! `DOCS/validation-snowex.md` (with `--csv FILE`: only that CSV, no document).

use anyhow::{bail, Context, Result};
use nalgebra::{DMatrix, DVector};
use snowpen_core::NoProgress;
use snowpen_lab::snowex::layer_table;
use snowpen_lab::synth_match::{
    choose_preset, matched_params, measure, sphere_radius_m, LayerTarget,
};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};
use std::path::PathBuf;
use std::time::Instant;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// Margin [voxels] of the thickness statistics: the array faces cut the balls of the voxels
/// nearer than about one thickness, so twice the CTAn mean plus two SD is left out.
fn margin_vox(st_th_mm: f64, sd_mm: f64, voxel_um: f64) -> usize {
    ((st_th_mm + 2.0 * sd_mm) * 1e3 / voxel_um).ceil() as usize
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = arg(&args, "--n").map_or(Ok(128), |s| s.parse())?;
    match args.first().map(String::as_str) {
        Some("calibrate") => calibrate(n),
        Some("table") => {
            let seeds: u64 = arg(&args, "--seeds").map_or(Ok(3), |s| s.parse())?;
            if seeds == 0 {
                bail!("--seeds must be at least 1");
            }
            let data = PathBuf::from(
                arg(&args, "--data")
                    .unwrap_or_else(|| "../shared/data/snowex_2s7_smp_microct".into()),
            );
            let docs = PathBuf::from(arg(&args, "--docs").unwrap_or_else(|| "docs".into()));
            // `--spans 58-56,40-38`: only these layers (top-bottom in cm, as in the file names).
            let spans: Option<Vec<(f64, f64)>> = arg(&args, "--spans")
                .map(|s| {
                    s.split(',')
                        .map(|t| {
                            let (a, b) = t
                                .split_once('-')
                                .with_context(|| format!("--spans: `{t}` is not TOP-BOTTOM"))?;
                            Ok((a.parse()?, b.parse()?))
                        })
                        .collect::<Result<Vec<_>>>()
                })
                .transpose()?;
            let csv = arg(&args, "--csv").map(PathBuf::from);
            table(n, seeds, &data, &docs, spans.as_deref(), csv.as_deref())
        }
        _ => bail!(
            "usage: synth_match calibrate|table [--n N] [--seeds S] [--spans T-B,...] [--csv FILE] [--data DIR] [--docs DIR]"
        ),
    }
}

fn calibrate(n: usize) -> Result<()> {
    let voxel_um = 20.591385;
    println!("| preset | density [kg/m³] | target SSA [m²/kg] | r_sphere [µm] | seed | SSA measured | g = SSA_meas / SSA_target | wall s |");
    println!("|---|---|---|---|---|---|---|---|");
    for preset in Preset::ALL {
        let mut ks = Vec::new();
        for rho in [150.0, 250.0, 350.0, 450.0] {
            for ssa in [12.0, 18.0, 26.0] {
                for seed in 1..=3 {
                    let mut p = SynthParams::preset(preset);
                    p.shape_zyx_vox = [n; 3];
                    p.voxel_size_um = voxel_um;
                    p.density_kg_m3 = rho;
                    p.mean_grain_radius_um = sphere_radius_m(ssa) * 1e6;
                    p.seed = seed;
                    let t0 = Instant::now();
                    let micro = generate_microstructure(&p.check()?, &NoProgress)?;
                    let ice = micro.ice.data.mapv(|v| v > 0);
                    let (_, got) = snowpen_lab::synth_match::density_ssa(&ice, voxel_um * 1e-6);
                    let k = got / ssa;
                    ks.push((rho / 917.0, p.mean_grain_radius_um / voxel_um, k));
                    println!(
                        "| {} | {rho} | {ssa} | {:.1} | {seed} | {got:.2} | {k:.4} | {:.1} |",
                        preset.name(),
                        p.mean_grain_radius_um,
                        t0.elapsed().as_secs_f64()
                    );
                }
            }
        }
        let m = ks.iter().map(|s| s.2).sum::<f64>() / ks.len() as f64;
        let sd = (ks.iter().map(|s| (s.2 - m).powi(2)).sum::<f64>() / (ks.len() - 1) as f64).sqrt();
        // Least squares g = a + b φ + c / r_vox (φ ice fraction, r_vox the body radius in voxels).
        let a = DMatrix::from_fn(ks.len(), 3, |i, j| match j {
            0 => 1.0,
            1 => ks[i].0,
            _ => 1.0 / ks[i].1,
        });
        let y = DVector::from_iterator(ks.len(), ks.iter().map(|s| s.2));
        let coef = a
            .clone()
            .svd(true, true)
            .solve(&y, 1e-12)
            .map_err(anyhow::Error::msg)?;
        let res = &y - &a * &coef;
        let rsd = (res.norm_squared() / (ks.len() - 3) as f64).sqrt();
        let rmax = res.amax();
        eprintln!(
            "{}: g mean {m:.4} SD {sd:.4} (n = {}); fit g = {:.4} {:+.4} φ {:+.4} / r_vox, residual SD {rsd:.4}, max |residual| {rmax:.4}",
            preset.name(),
            ks.len(),
            coef[0],
            coef[1],
            coef[2]
        );
    }
    Ok(())
}

/// One generated sample against its layer.
struct Row {
    span: String,
    preset: Preset,
    target_rho: f64,
    rho: f64,
    target_ssa: f64,
    ssa: f64,
    target_th: f64,
    th: f64,
    target_sd: f64,
    sd: f64,
    l1: f64,
}

const BEGIN: &str = "<!-- generated by synth_match: begin -->";
const END: &str = "<!-- generated by synth_match: end -->";

fn table(
    n: usize,
    seeds: u64,
    data: &std::path::Path,
    docs: &std::path::Path,
    spans: Option<&[(f64, f64)]>,
    csv_only: Option<&std::path::Path>,
) -> Result<()> {
    let layers = layer_table(&data.join("microCT_CTAn"))?;
    let mut csv = String::from(
        "file,top_cm,bottom_cm,preset,shape_factor,seed,voxel_um,n_vox,mean_grain_radius_um,\
         target_density_kg_m3,density_kg_m3,target_ssa_m2_per_kg,ssa_m2_per_kg,\
         target_st_th_mm,st_th_mm,target_st_th_sd_mm,st_th_sd_mm,thickness_voxels,margin_vox,\
         hist_l1,wall_s\n",
    );
    let mut rows: Vec<Vec<Row>> = Vec::new();
    let t_all = Instant::now();
    let wanted = |top: f64, bottom: f64| {
        spans.is_none_or(|s| s.iter().any(|&(a, b)| a == top && b == bottom))
    };
    for l in layers
        .iter()
        .filter(|l| l.used && wanted(l.name.top_cm, l.name.bottom_cm))
    {
        let r = &l.report;
        let target = LayerTarget {
            density_kg_m3: r.density_kg_m3(),
            ssa_m2_per_kg: r.ssa_m2_per_kg(),
        };
        let preset = choose_preset(&target);
        // CTAn's histogram edges [m], and its fractions.
        let mut edges: Vec<f64> = r.thickness_bins.iter().map(|b| b.lo_mm * 1e-3).collect();
        edges.push(r.thickness_bins.last().context("no thickness bins")?.hi_mm * 1e-3);
        let ct_frac: Vec<f64> = r.thickness_bins.iter().map(|b| b.percent / 100.0).collect();
        let margin = margin_vox(r.st_th_mm, r.st_th_sd_mm, r.pixel_size_um);
        let mut layer_rows = Vec::new();
        for seed in 1..=seeds {
            let p = matched_params(&target, None, [n; 3], r.pixel_size_um, seed)
                .map_err(anyhow::Error::msg)?;
            let t0 = Instant::now();
            let micro = generate_microstructure(&p.check()?, &NoProgress)?;
            let a = measure(&micro, r.pixel_size_um * 1e-6, margin, &edges)
                .map_err(anyhow::Error::msg)?;
            let wall = t0.elapsed().as_secs_f64();
            // L1 distance between the two volume fractions per bin (0 = same, 2 = disjoint);
            // the synthetic voxels beyond CTAn's last bin count as mass outside.
            let inside: f64 = a.thickness.fractions.iter().sum();
            let l1: f64 = ct_frac
                .iter()
                .zip(&a.thickness.fractions)
                .map(|(c, s)| (c - s).abs())
                .sum::<f64>()
                + (1.0 - inside);
            csv.push_str(&format!(
                "{},{},{},{},{:.4},{seed},{},{n},{:.3},{},{},{},{},{},{},{},{},{},{margin},{l1:.4},{wall:.2}\n",
                l.file,
                l.name.top_cm,
                l.name.bottom_cm,
                preset.name(),
                p.mean_grain_radius_um / (sphere_radius_m(target.ssa_m2_per_kg) * 1e6),
                r.pixel_size_um,
                p.mean_grain_radius_um,
                target.density_kg_m3,
                a.density_kg_m3,
                target.ssa_m2_per_kg,
                a.ssa_m2_per_kg,
                r.st_th_mm,
                a.thickness.mean_m * 1e3,
                r.st_th_sd_mm,
                a.thickness.sd_m * 1e3,
                a.thickness.voxels,
            ));
            eprintln!(
                "{}–{} cm {} seed {seed}: SSA {:.2} → {:.2}, St.Th {:.3} → {:.3} mm ({wall:.1} s)",
                l.name.top_cm,
                l.name.bottom_cm,
                preset.name(),
                target.ssa_m2_per_kg,
                a.ssa_m2_per_kg,
                r.st_th_mm,
                a.thickness.mean_m * 1e3
            );
            layer_rows.push(Row {
                span: format!("{}–{}", l.name.top_cm, l.name.bottom_cm),
                preset,
                target_rho: target.density_kg_m3,
                rho: a.density_kg_m3,
                target_ssa: target.ssa_m2_per_kg,
                ssa: a.ssa_m2_per_kg,
                target_th: r.st_th_mm,
                th: a.thickness.mean_m * 1e3,
                target_sd: r.st_th_sd_mm,
                sd: a.thickness.sd_m * 1e3,
                l1,
            });
        }
        rows.push(layer_rows);
    }
    if rows.is_empty() {
        bail!("no used layer matches --spans");
    }
    if let Some(path) = csv_only {
        std::fs::write(path, csv).with_context(|| format!("writing {}", path.display()))?;
        return Ok(());
    }
    let path = docs.join("data/snowex_2s7_synth_match.csv");
    std::fs::create_dir_all(path.parent().expect("a parent"))?;
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;

    // Markdown: a summary per preset, then one row per layer (mean over seeds, min–max).
    let mut md = format!("{BEGIN}\n\n");
    md.push_str(&format!(
        "{n}³ voxels at the layer's pixel size, seeds 1–{seeds}; relative errors (achieved − \
         target) / target over every layer × seed: median [min, max]. Histogram L1 = Σ over \
         CTAn's bins of |fraction_CTAn − fraction_synthetic| (0 same, 2 disjoint).\n\n"
    ));
    md.push_str("| preset | layers | samples | density | SSA | St.Th mean | St.Th SD | histogram L1 |\n|---|---|---|---|---|---|---|---|\n");
    for preset in Preset::ALL {
        let sel: Vec<&Row> = rows
            .iter()
            .flatten()
            .filter(|r| r.preset == preset)
            .collect();
        if sel.is_empty() {
            continue;
        }
        let layers = rows.iter().filter(|l| l[0].preset == preset).count();
        let stat = |f: &dyn Fn(&Row) -> f64, pct: bool| {
            let mut v: Vec<f64> = sel.iter().map(|r| f(r)).collect();
            v.sort_by(f64::total_cmp);
            let med = v[v.len() / 2];
            let (lo, hi) = (v[0], v[v.len() - 1]);
            if pct {
                format!(
                    "{:+.1} % [{:+.1}, {:+.1}]",
                    med * 100.0,
                    lo * 100.0,
                    hi * 100.0
                )
            } else {
                format!("{med:.2} [{lo:.2}, {hi:.2}]")
            }
        };
        md.push_str(&format!(
            "| {} | {layers} | {} | {} | {} | {} | {} | {} |\n",
            preset.name(),
            sel.len(),
            stat(&|r| r.rho / r.target_rho - 1.0, true),
            stat(&|r| r.ssa / r.target_ssa - 1.0, true),
            stat(&|r| r.th / r.target_th - 1.0, true),
            stat(&|r| r.sd / r.target_sd - 1.0, true),
            stat(&|r| r.l1, false),
        ));
    }
    md.push_str("\n| span [cm] | preset | ρ target → achieved [kg/m³] | SSA target → achieved [m²/kg] | St.Th target → achieved [mm] | SD(St.Th) target → achieved [mm] | histogram L1 |\n|---|---|---|---|---|---|---|\n");
    let cell = |t: f64, v: Vec<f64>, d: usize| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let (lo, hi) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        format!("{t:.d$} → {m:.d$} ({lo:.d$}–{hi:.d$})")
    };
    for l in &rows {
        let f = &l[0];
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            f.span,
            f.preset.name(),
            cell(f.target_rho, l.iter().map(|r| r.rho).collect(), 1),
            cell(f.target_ssa, l.iter().map(|r| r.ssa).collect(), 2),
            cell(f.target_th, l.iter().map(|r| r.th).collect(), 3),
            cell(f.target_sd, l.iter().map(|r| r.sd).collect(), 3),
            {
                let v: Vec<f64> = l.iter().map(|r| r.l1).collect();
                format!("{:.2}", v.iter().sum::<f64>() / v.len() as f64)
            },
        ));
    }
    md.push_str(&format!("\n{END}"));
    let doc = docs.join("validation-snowex.md");
    let old =
        std::fs::read_to_string(&doc).with_context(|| format!("reading {}", doc.display()))?;
    let new = match (old.find(BEGIN), old.find(END)) {
        (Some(a), Some(b)) if b > a => format!("{}{}{}", &old[..a], md, &old[b + END.len()..]),
        _ => bail!("{} has no `{BEGIN}` … `{END}` block", doc.display()),
    };
    std::fs::write(&doc, new)?;
    eprintln!(
        "{} samples in {:.0} s",
        rows.iter().map(Vec::len).sum::<usize>(),
        t_all.elapsed().as_secs_f64()
    );
    Ok(())
}

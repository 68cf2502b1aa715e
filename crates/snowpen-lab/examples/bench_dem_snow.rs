//! Snow-like DEM benchmark scenes, and the speed and physics comparison with Yade (issue 14).
//!
//! `cargo xtask bench dem-snow -- [--size 5k|50k|500k] [--preset rg|df|fc] [--seed N] --out DIR`
//! builds a scene on the fly: a `snowpen-synth` volume (CT grey image) goes through the library
//! APIs of the real chain, segment → grains → packing, with packing parameters that give clumps
//! of a few spheres (`--d`, `--rmin-vox`), and is written as the external-packing CSVs
//! (`spheres.csv`: `x_m,y_m,z_m,r_m,clump`; `bonds.csv`: `clump_a,clump_b,area_m2`), plus
//! `clump_mass.csv` (`clump,mass_kg,i1_kg_m2,i2_kg_m2,i3_kg_m2`: the voxelised masses that
//! `snowpen penetrate` computes on import, so Yade can use the same masses) and `scene.json`
//! (what the scene is: counts, densities, voxel size, box, clump sizes, contacts, bond gaps).
//!
//! `cargo xtask bench dem-snow -- --compare --scenes DIR[,DIR…] --out DIR` runs, on each scene,
//! `snowpen penetrate` (release binary next to this example) and Yade
//! (`crates/snowpen-dem/bench/yade_snow.py`) at the same fixed time step, with 1 and 2 threads,
//! alternating snowpen/Yade, and prints ns per sphere-step and per contact-step of the stepping
//! loop and of the whole process (`/usr/bin/time -v`). Stepping loop: Yade's `O.run` alone;
//! snowpen's is the wall time of its DEM steps (`steps_wall_time_s` in the dem stage's
//! manifest: the push loop with its force log and progress, without assembly and outputs). The CSV import of
//! snowpen (voxelised clump masses) is cached across the runs of a scene and done by the first;
//! contacts per step are the scene's initial contacts (`scene.json`) for both codes; then the physics check on the first scene (mean and std of
//! the binned probe force after first contact, broken bond contacts) over several realisations
//! (start height perturbed by a few nm). See docs/BENCHMARKS.md.
use anyhow::{anyhow, bail, Context, Result};
use serde_json::{json, Value};
use snowpen_core::{NoProgress, Packing};
use snowpen_grains::GrainsParams;
use snowpen_packing::{DeletionRule, PackingInput, PackingParams};
use snowpen_segment::SegmentParams;
use snowpen_synth::{Preset, SynthParams};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Command-line options (hand-parsed: `cargo xtask` passes a leading `--` through).
#[derive(Debug, Clone)]
struct Opts {
    compare: bool,
    size: String,
    preset: Preset,
    seed: u64,
    out: Option<PathBuf>,
    density_kg_m3: Option<f64>,
    d: f64,
    rmin_vox: f64,
    /// Bond pair tolerance of the scene [voxels] (written to scene.json in metres).
    tolerance_vox: f64,
    scenes: Vec<PathBuf>,
    young_pa: f64,
    speed_steps: Vec<u64>,
    threads: Vec<usize>,
    repeats: usize,
    physics_depth_m: f64,
    realisations: usize,
    perturb_m: f64,
    physics_threads: usize,
    skip_speed: bool,
    skip_physics: bool,
    /// `--tile`: the scene to copy and the copies along x, y, z.
    tile: Option<PathBuf>,
    copies: [usize; 3],
}

impl Default for Opts {
    fn default() -> Self {
        Self {
            compare: false,
            size: "5k".into(),
            preset: Preset::Rg,
            seed: 1,
            out: None,
            density_kg_m3: None,
            d: 0.97,
            rmin_vox: 3.0,
            tolerance_vox: 0.5,
            scenes: Vec::new(),
            young_pa: 1e8,
            speed_steps: Vec::new(),
            threads: vec![1, 2],
            repeats: 2,
            physics_depth_m: 0.2e-3,
            realisations: 3,
            perturb_m: 3e-9,
            physics_threads: 2,
            skip_speed: false,
            skip_physics: false,
            tile: None,
            copies: [1, 1, 1],
        }
    }
}

const USAGE: &str = "usage:
  bench_dem_snow [--size 5k|50k|500k] [--preset rg|df|fc] [--seed N] [--density KG_M3]
                 [--d D] [--rmin-vox R] [--tolerance-vox T] --out DIR
  bench_dem_snow --compare --scenes DIR[,DIR…] --out DIR [--young-pa E] [--steps N[,N…]]
                 [--threads 1,2] [--repeats 2] [--physics-depth-m 2e-4] [--realisations 3]
                 [--perturb-m 3e-9] [--physics-threads 2] [--skip-speed] [--skip-physics]
  bench_dem_snow --tile SCENE_DIR --copies NX,NY,NZ --out DIR";

fn parse_opts() -> Result<Opts> {
    let mut o = Opts::default();
    let mut args = std::env::args().skip(1).filter(|a| a != "--");
    let num = |name: &str, v: Option<String>| -> Result<f64> {
        let v = v.ok_or_else(|| anyhow!("{name} needs a value\n{USAGE}"))?;
        v.parse::<f64>()
            .map_err(|_| anyhow!("{name}: `{v}` is not a number"))
    };
    let list = |name: &str, v: Option<String>| -> Result<Vec<String>> {
        let v = v.ok_or_else(|| anyhow!("{name} needs a value\n{USAGE}"))?;
        Ok(v.split(',').map(str::to_string).collect())
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--compare" => o.compare = true,
            "--size" => o.size = args.next().ok_or_else(|| anyhow!("--size needs a value"))?,
            "--preset" => {
                let v = args.next().unwrap_or_default();
                o.preset = match v.to_ascii_lowercase().as_str() {
                    "rg" => Preset::Rg,
                    "df" => Preset::Df,
                    "fc" => Preset::Fc,
                    _ => bail!("--preset: `{v}` is not one of rg, df, fc"),
                }
            }
            "--seed" => o.seed = num("--seed", args.next())? as u64,
            "--out" => o.out = args.next().map(PathBuf::from),
            "--density" => o.density_kg_m3 = Some(num("--density", args.next())?),
            "--d" => o.d = num("--d", args.next())?,
            "--rmin-vox" => o.rmin_vox = num("--rmin-vox", args.next())?,
            "--tolerance-vox" => o.tolerance_vox = num("--tolerance-vox", args.next())?,
            "--scenes" => {
                o.scenes = list("--scenes", args.next())?
                    .into_iter()
                    .map(PathBuf::from)
                    .collect()
            }
            "--young-pa" => o.young_pa = num("--young-pa", args.next())?,
            "--steps" => {
                o.speed_steps = list("--steps", args.next())?
                    .iter()
                    .map(|s| {
                        s.parse()
                            .map_err(|_| anyhow!("--steps: `{s}` is not a count"))
                    })
                    .collect::<Result<_>>()?
            }
            "--threads" => {
                o.threads = list("--threads", args.next())?
                    .iter()
                    .map(|s| {
                        s.parse()
                            .map_err(|_| anyhow!("--threads: `{s}` is not a count"))
                    })
                    .collect::<Result<_>>()?
            }
            "--repeats" => o.repeats = num("--repeats", args.next())? as usize,
            "--physics-depth-m" => o.physics_depth_m = num("--physics-depth-m", args.next())?,
            "--realisations" => o.realisations = num("--realisations", args.next())? as usize,
            "--perturb-m" => o.perturb_m = num("--perturb-m", args.next())?,
            "--physics-threads" => {
                o.physics_threads = num("--physics-threads", args.next())? as usize
            }
            "--skip-speed" => o.skip_speed = true,
            "--skip-physics" => o.skip_physics = true,
            "--tile" => o.tile = args.next().map(PathBuf::from),
            "--copies" => {
                let v = list("--copies", args.next())?;
                let n: Vec<usize> = v.iter().filter_map(|s| s.parse().ok()).collect();
                let [x, y, z] = n[..] else {
                    bail!("--copies: expected NX,NY,NZ (three counts), got {v:?}");
                };
                if x * y * z == 0 {
                    bail!("--copies: every count must be at least 1");
                }
                o.copies = [x, y, z];
            }
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}`\n{USAGE}"),
        }
    }
    Ok(o)
}

fn main() -> Result<()> {
    let o = parse_opts()?;
    let out = o
        .out
        .clone()
        .ok_or_else(|| anyhow!("--out DIR is required\n{USAGE}"))?;
    if o.compare {
        compare::run(&o, &out)
    } else if let Some(src) = &o.tile {
        let v = tile(src, o.copies, &out)?;
        println!("{}", serde_json::to_string_pretty(&v)?);
        Ok(())
    } else {
        let v = generate(&o, &out)?;
        println!("{}", serde_json::to_string_pretty(&v)?);
        Ok(())
    }
}

// ------------------------------------------------------------------------------------------
// Scene generation
// ------------------------------------------------------------------------------------------

/// Edge of the cubic synthetic volume [voxels] for a size label and preset. Chosen so that the
/// scene has about 5 k, 50 k or 500 k spheres with the default packing parameters (measured;
/// `scene.json` gives the exact count).
fn edge_vox(size: &str, preset: Preset) -> Result<usize> {
    // Spheres per voxel differ by preset (grain size, density); the edges scale as size^(1/3).
    // Measured for RG (seed 1: 5 040 spheres at 204³); DF and FC use the same edges.
    let _ = preset;
    let base = 204.0;
    let factor: f64 = match size {
        "5k" => 1.0,
        "50k" => 10f64.cbrt(),
        "500k" => 100f64.cbrt(),
        other => {
            let n: f64 = other
                .trim_end_matches('k')
                .parse()
                .map_err(|_| anyhow!("--size: `{other}` is not 5k, 50k, 500k or <N>k"))?;
            (n / 5.0).cbrt()
        }
    };
    Ok((base * factor).round() as usize)
}

/// Voxel edge [µm] of a preset's volume: 8 voxels per mean grain radius. Coarser grids split
/// many small grains off as one-sphere clumps (at 5 voxels per radius 45 % of the RG clumps had a
/// single sphere, at 8 voxels 26 %); finer ones make the 500 k scene too large to build.
fn voxel_um(preset: Preset) -> f64 {
    SynthParams::preset(preset).mean_grain_radius_um / 8.0
}

/// Cell-list search of all sphere pairs of different clumps with gap ≤ `reach` [m].
fn close_pairs(p: &Packing, reach: f64) -> Vec<(usize, usize, f64)> {
    let s = &p.spheres;
    let rmax = s.iter().map(|x| x.radius_m).fold(0.0, f64::max);
    let cell = 2.0 * rmax + reach;
    let mut lo = [f64::INFINITY; 3];
    for x in s {
        for (l, c) in lo.iter_mut().zip(&x.center_m) {
            *l = l.min(*c);
        }
    }
    let key =
        |c: &[f64; 3]| -> [i64; 3] { [0, 1, 2].map(|a| ((c[a] - lo[a]) / cell).floor() as i64) };
    let mut grid: BTreeMap<[i64; 3], Vec<usize>> = BTreeMap::new();
    for (i, x) in s.iter().enumerate() {
        grid.entry(key(&x.center_m)).or_default().push(i);
    }
    let mut out = Vec::new();
    for (i, x) in s.iter().enumerate() {
        let k = key(&x.center_m);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let Some(v) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else {
                        continue;
                    };
                    for &j in v {
                        if j <= i || s[j].clump == x.clump {
                            continue;
                        }
                        let d: f64 = (0..3)
                            .map(|a| (s[j].center_m[a] - x.center_m[a]).powi(2))
                            .sum::<f64>()
                            .sqrt();
                        let gap = d - x.radius_m - s[j].radius_m;
                        if gap <= reach {
                            out.push((i, j, gap));
                        }
                    }
                }
            }
        }
    }
    out.sort_by_key(|&(i, j, _)| (i, j));
    out
}

/// Writes `clump_mass.csv`: the clump masses and principal moments of a packing.
fn write_clump_mass(p: &Packing, path: &Path) -> Result<()> {
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?,
    );
    writeln!(w, "clump,mass_kg,i1_kg_m2,i2_kg_m2,i3_kg_m2")?;
    for c in &p.clumps {
        let m = c.principal_moments_kg_m2;
        writeln!(
            w,
            "{},{:?},{:?},{:?},{:?}",
            c.id, c.mass_kg, m[0], m[1], m[2]
        )?;
    }
    w.flush()?;
    Ok(())
}

/// Builds one scene into `final_out` and returns its description (also written as `scene.json`).
/// The files are written into `<final_out>.partial` first, which is renamed at the end, so a
/// reader polling `final_out` never sees a half-written scene.
fn generate(o: &Opts, final_out: &Path) -> Result<Value> {
    let t0 = Instant::now();
    if final_out.exists() {
        bail!(
            "{} exists already; remove it or choose another --out",
            final_out.display()
        );
    }
    let partial = PathBuf::from(format!("{}.partial", final_out.display()));
    let _ = std::fs::remove_dir_all(&partial);
    let out = partial.as_path();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let n = edge_vox(&o.size, o.preset)?;
    let mut sp = SynthParams::preset(o.preset);
    sp.shape_zyx_vox = [n, n, n];
    sp.voxel_size_um = voxel_um(o.preset);
    sp.seed = o.seed;
    if let Some(d) = o.density_kg_m3 {
        sp.density_kg_m3 = d;
    }
    let sample = snowpen_synth::generate(&sp.check()?, &NoProgress)?;
    let t_synth = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let seg = snowpen_segment::run(
        &sample.ct.grey,
        &SegmentParams::default().check()?,
        &NoProgress,
    )?;
    let t_seg = t1.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let grains = snowpen_grains::run(&seg.phases, &GrainsParams::default().check()?, &NoProgress)?;
    let t_grains = t1.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let pp = PackingParams {
        deletion_rate: o.d,
        r_min_vox: o.rmin_vox,
        rule: DeletionRule::Coverage,
        compute_metrics: false,
        ..PackingParams::default()
    };
    let packed = snowpen_packing::run(
        &PackingInput {
            labels: &grains.labels,
            grains: &grains.grains,
            bonds: &grains.bonds,
        },
        &pp.check()?,
        &NoProgress,
    )?;
    let t_pack = t1.elapsed().as_secs_f64();

    let voxel_m = sp.voxel_size_um * 1e-6;
    let tolerance_m = o.tolerance_vox * voxel_m;
    let spheres_csv = out.join("spheres.csv");
    let bonds_csv = out.join("bonds.csv");
    snowpen_packing::write_external_csv(&packed.packing, &spheres_csv, &bonds_csv)?;
    // What `snowpen penetrate --bond-tolerance-m T` makes of the files (and Yade must match).
    let t1 = Instant::now();
    let scene = snowpen_packing::read_external_csv(&spheres_csv, Some(&bonds_csv), tolerance_m)?;
    let t_read = t1.elapsed().as_secs_f64();
    write_clump_mass(&scene, &out.join("clump_mass.csv"))?;

    // Statistics of the scene as the DEM sees it.
    let ns = scene.spheres.len();
    let mut per_clump: BTreeMap<usize, usize> = BTreeMap::new();
    {
        let mut count: BTreeMap<u32, usize> = BTreeMap::new();
        for s in &scene.spheres {
            *count.entry(s.clump).or_default() += 1;
        }
        for (_, c) in count {
            *per_clump.entry(c).or_default() += 1;
        }
    }
    let nc = scene.clumps.len();
    let two_to_five: usize = (2..=5)
        .map(|k| per_clump.get(&k).copied().unwrap_or(0))
        .sum();
    let bond_pairs: usize = scene.bonds.iter().map(|b| b.sphere_pairs.len()).sum();
    // Bond pair gaps, from the packing stage's own pairs (tolerance 0.5 voxel, interface test).
    let packing_pairs: usize = packed
        .packing
        .bonds
        .iter()
        .map(|b| b.sphere_pairs.len())
        .sum();
    let reach = 2.0 * tolerance_m;
    let pairs = close_pairs(&scene, reach);
    let bonded: std::collections::BTreeSet<(usize, usize)> = scene
        .bonds
        .iter()
        .flat_map(|b| b.sphere_pairs.iter())
        .map(|&(i, j)| ((i as usize).min(j as usize), (i as usize).max(j as usize)))
        .collect();
    let touching_unbonded = pairs
        .iter()
        .filter(|&&(i, j, g)| g <= 0.0 && !bonded.contains(&(i, j)))
        .count();
    let contacts = bonded.len() + touching_unbonded;
    let mut gap_hist = BTreeMap::new();
    for &(i, j, g) in &pairs {
        if !bonded.contains(&(i, j)) {
            continue;
        }
        let label = if g < -1e-12 {
            "overlap (< -1e-12 m)"
        } else if g <= 1e-12 {
            "touching (|gap| <= 1e-12 m)"
        } else {
            "gap (> 1e-12 m)"
        };
        *gap_hist.entry(label).or_insert(0usize) += 1;
    }
    // Pairs whose gap lies within round-off of the tolerance would make the pair count depend on
    // how each code computes the gap.
    let ambiguous = pairs
        .iter()
        .filter(|&&(_, _, g)| (g - tolerance_m).abs() <= 1e-9 * tolerance_m)
        .count();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for s in &scene.spheres {
        for a in 0..3 {
            lo[a] = lo[a].min(s.center_m[a] - s.radius_m);
            hi[a] = hi[a].max(s.center_m[a] + s.radius_m);
        }
    }
    let box_volume: f64 = (0..3).map(|a| hi[a] - lo[a]).product();
    let mass: f64 = scene.clumps.iter().map(|c| c.mass_kg).sum();
    let radii: Vec<f64> = scene.spheres.iter().map(|s| s.radius_m).collect();
    let mean_r = radii.iter().sum::<f64>() / ns as f64;
    let v = json!({
        "size": o.size,
        "preset": o.preset.name(),
        "seed": o.seed,
        "shape_zyx_vox": [n, n, n],
        "voxel_size_m": voxel_m,
        "synth_density_kg_m3": sp.density_kg_m3,
        "segmented_density_kg_m3": seg.summary.density_kg_m3,
        "scene_density_kg_m3": mass / box_volume,
        "scene_density_note": "sum of the voxelised clump masses over the sphere bounding box",
        "box_lo_m": lo,
        "box_hi_m": hi,
        "packing": { "d": o.d, "r_min_vox": o.rmin_vox, "rule": "coverage", "bond_tolerance_vox": pp.bond_tolerance_vox, "radius_shrink_vox": pp.radius_shrink_vox },
        "spheres": ns,
        "clumps": nc,
        "spheres_per_clump_mean": ns as f64 / nc as f64,
        "clumps_by_sphere_count": per_clump.iter().map(|(k, v)| (k.to_string(), *v)).collect::<BTreeMap<_, _>>(),
        "fraction_of_clumps_with_2_to_5_spheres": two_to_five as f64 / nc as f64,
        "mean_sphere_radius_m": mean_r,
        "min_sphere_radius_m": radii.iter().copied().fold(f64::INFINITY, f64::min),
        "max_sphere_radius_m": radii.iter().copied().fold(0.0, f64::max),
        "bonds": scene.bonds.len(),
        "lost_bonds_at_tolerance": scene.lost_bonds.len(),
        "bond_tolerance_m": tolerance_m,
        "bond_tolerance_vox": o.tolerance_vox,
        "bond_contacts": bond_pairs,
        "packing_stage_bond_contacts": packing_pairs,
        "packing_stage_lost_bonds": packed.packing.lost_bonds.len(),
        "bond_contact_gaps": gap_hist,
        "pairs_with_gap_near_tolerance": ambiguous,
        "touching_unbonded_contacts": touching_unbonded,
        "contacts": contacts,
        "contacts_per_sphere": contacts as f64 / ns as f64,
        "grains_stage_bonds": grains.bonds.len(),
        "times_s": {
            "synth": t_synth, "segment": t_seg, "grains": t_grains, "packing": t_pack,
            "read_external_csv": t_read, "total": t0.elapsed().as_secs_f64(),
        },
        "files": ["spheres.csv", "bonds.csv", "clump_mass.csv", "scene.json"],
    });
    std::fs::write(out.join("scene.json"), serde_json::to_string_pretty(&v)?)?;
    std::fs::rename(out, final_out)
        .with_context(|| format!("cannot rename {} to {}", out.display(), final_out.display()))?;
    Ok(v)
}

/// Builds a large scene from copies of a generated one (`--tile`): NX × NY × NZ copies of its
/// spheres, bonds and clump masses, each shifted by the scene's sphere box plus one voxel so that
/// no two copies touch (no contact, and no bond, crosses a seam). Used for the 500 k scene, whose
/// chain at the 5 k scene's resolution needs a ≈ 950³ volume and about 20 GB (the 50 k chain
/// peaked at 2.0 GB for 440³ voxels).
fn tile(src: &Path, copies: [usize; 3], final_out: &Path) -> Result<Value> {
    if final_out.exists() {
        bail!(
            "{} exists already; remove it or choose another --out",
            final_out.display()
        );
    }
    let read = |name: &str| -> Result<Vec<String>> {
        let p = src.join(name);
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
        Ok(text.lines().map(str::to_string).collect())
    };
    let scene: Value = serde_json::from_str(&read("scene.json")?.join("\n"))?;
    let f3 = |k: &str| -> Result<[f64; 3]> {
        let v: Vec<f64> = scene[k]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        v.try_into()
            .map_err(|_| anyhow!("{}: scene.json has no 3-vector {k}", src.display()))
    };
    let (lo, hi) = (f3("box_lo_m")?, f3("box_hi_m")?);
    let voxel = scene["voxel_size_m"]
        .as_f64()
        .ok_or_else(|| anyhow!("scene.json: no voxel_size_m"))?;
    let shift = [0, 1, 2].map(|a| hi[a] - lo[a] + voxel);
    let spheres = read("spheres.csv")?;
    let bonds = read("bonds.csv")?;
    let masses = read("clump_mass.csv")?;
    let field = |line: &str, k: usize| -> Result<String> {
        line.split(',')
            .nth(k)
            .map(str::to_string)
            .ok_or_else(|| anyhow!("short CSV line `{line}`"))
    };
    let mut max_id = 0u64;
    for l in &spheres[1..] {
        max_id = max_id.max(field(l, 4)?.trim().parse()?);
    }
    let stride = max_id + 1;
    let partial = PathBuf::from(format!("{}.partial", final_out.display()));
    let _ = std::fs::remove_dir_all(&partial);
    std::fs::create_dir_all(&partial)?;
    let mut ws = std::io::BufWriter::new(std::fs::File::create(partial.join("spheres.csv"))?);
    let mut wb = std::io::BufWriter::new(std::fs::File::create(partial.join("bonds.csv"))?);
    let mut wm = std::io::BufWriter::new(std::fs::File::create(partial.join("clump_mass.csv"))?);
    writeln!(ws, "{}", spheres[0])?;
    writeln!(wb, "{}", bonds[0])?;
    writeln!(wm, "{}", masses[0])?;
    let mut copy = 0u64;
    for iz in 0..copies[2] {
        for iy in 0..copies[1] {
            for ix in 0..copies[0] {
                let off = [
                    ix as f64 * shift[0],
                    iy as f64 * shift[1],
                    iz as f64 * shift[2],
                ];
                let id = |s: &str| -> Result<u64> { Ok(s.trim().parse::<u64>()? + copy * stride) };
                for l in &spheres[1..] {
                    let v: Vec<&str> = l.split(',').collect();
                    let x: Vec<f64> = v[..3]
                        .iter()
                        .map(|t| t.trim().parse())
                        .collect::<Result<_, _>>()?;
                    writeln!(
                        ws,
                        "{:?},{:?},{:?},{},{}",
                        x[0] + off[0],
                        x[1] + off[1],
                        x[2] + off[2],
                        v[3].trim(),
                        id(v[4])?
                    )?;
                }
                for l in &bonds[1..] {
                    let v: Vec<&str> = l.split(',').collect();
                    writeln!(wb, "{},{},{}", id(v[0])?, id(v[1])?, v[2].trim())?;
                }
                for l in &masses[1..] {
                    let (c, rest) = l
                        .split_once(',')
                        .ok_or_else(|| anyhow!("short line `{l}`"))?;
                    writeln!(wm, "{},{rest}", id(c)?)?;
                }
                copy += 1;
            }
        }
    }
    for w in [&mut ws, &mut wb, &mut wm] {
        w.flush()?;
    }
    let counts = |k: &str| scene[k].as_u64().map(|v| v * copy);
    let mut v = scene.clone();
    let top = [0, 1, 2].map(|a| lo[a] + (copies[a] - 1) as f64 * shift[a] + (hi[a] - lo[a]));
    for k in [
        "spheres",
        "clumps",
        "bonds",
        "bond_contacts",
        "contacts",
        "touching_unbonded_contacts",
    ] {
        if let Some(c) = counts(k) {
            v[k] = json!(c);
        }
    }
    v["box_hi_m"] = json!(top);
    v["size"] = json!(format!(
        "{}x{}",
        copy,
        scene["size"].as_str().unwrap_or("?")
    ));
    v["tiled_from"] = json!({
        "scene": src.display().to_string(),
        "copies_xyz": copies,
        "shift_m": shift,
        "note": "copies of the source scene shifted by its sphere box plus one voxel: no contact or bond crosses a seam",
    });
    v["scene_density_kg_m3"] = Value::Null;
    v["scene_density_note"] =
        json!("not recomputed for a tiled scene (the one-voxel seams lower it slightly)");
    std::fs::write(
        partial.join("scene.json"),
        serde_json::to_string_pretty(&v)?,
    )?;
    std::fs::rename(&partial, final_out).with_context(|| {
        format!(
            "cannot rename {} to {}",
            partial.display(),
            final_out.display()
        )
    })?;
    Ok(v)
}

mod compare {
    //! The comparison runner: snowpen `penetrate` and Yade on the same scenes, A B A B.
    use super::*;

    /// SMP sample spacing [mm] used to bin both force signals.
    const SPACING_MM: f64 = 0.004134;

    /// One run of either code.
    #[derive(Debug, Clone, Default, serde::Serialize)]
    pub struct RunResult {
        code: &'static str,
        /// `dt` (the time-step run), `speed` or `physics`.
        kind: &'static str,
        scene: String,
        threads: usize,
        steps: u64,
        spheres: usize,
        contacts: usize,
        loop_s: f64,
        process_wall_s: f64,
        process_cpu_s: f64,
        max_rss_kib: u64,
        bond_contacts: usize,
        broken_bond_contacts: usize,
        dt_s: f64,
        start_gap_m: f64,
        /// Mean and std of the binned F_z after first contact [N], first-contact depth [mm].
        mean_force_n: Option<f64>,
        std_force_n: Option<f64>,
        first_contact_mm: Option<f64>,
        extra: Value,
    }

    impl RunResult {
        fn ns_sphere(&self) -> f64 {
            1e9 * self.loop_s / (self.steps as f64 * self.spheres as f64)
        }
        fn ns_contact(&self) -> f64 {
            1e9 * self.loop_s / (self.steps as f64 * self.contacts as f64)
        }
        /// CPU time per sphere-step: Yade's loop alone, snowpen's whole process (an upper bound
        /// for its loop: the CLI reports no CPU time of the loop).
        fn cpu_ns_sphere(&self) -> f64 {
            let cpu = match self.code {
                "yade" => self.extra["loop_cpu_s"].as_f64().unwrap_or(f64::NAN),
                _ => self.process_cpu_s,
            };
            1e9 * cpu / (self.steps as f64 * self.spheres as f64)
        }
        fn ns_sphere_process(&self) -> f64 {
            1e9 * self.process_wall_s / (self.steps as f64 * self.spheres as f64)
        }
    }

    /// Whole-process figures from `/usr/bin/time -v` (wall s, user+sys s, max RSS KiB).
    fn time_v(stderr: &str) -> (f64, f64, u64) {
        let field = |name: &str| -> Option<&str> {
            stderr
                .lines()
                .find_map(|l| l.trim().strip_prefix(name).map(str::trim))
        };
        let secs = |n: &str| {
            field(n)
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let wall = field("Elapsed (wall clock) time (h:mm:ss or m:ss):")
            .map(|v| {
                v.split(':').fold(0.0, |acc, p| {
                    acc * 60.0 + p.parse::<f64>().unwrap_or(f64::NAN)
                })
            })
            .unwrap_or(f64::NAN);
        let rss = field("Maximum resident set size (kbytes):")
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        (
            wall,
            secs("User time (seconds):") + secs("System time (seconds):"),
            rss,
        )
    }

    /// What both codes are told about the push.
    #[derive(Debug, Clone)]
    struct Push {
        young_pa: f64,
        tolerance_m: f64,
        start_gap_m: f64,
        target_depth_m: f64,
        /// Yade: the step count of the snowpen run (same push).
        steps: Option<u64>,
        /// Yade: the start tip height of the snowpen run [m] (the gap above the surface under
        /// the probe; None: the gap above the highest sphere top).
        start_tip_z_m: Option<f64>,
        dt_s: Option<f64>,
        force_csv: bool,
    }

    struct Tools {
        snowpen: PathBuf,
        yade_script: PathBuf,
        scratch: PathBuf,
    }

    fn mean_std_after_contact(
        distance_mm: &[f64],
        force_n: &[f64],
    ) -> (Option<f64>, Option<f64>, Option<f64>) {
        let Some(k) = force_n.iter().position(|&f| f != 0.0) else {
            return (None, None, None);
        };
        let s = snowpen_smp::signal::force_stats(&force_n[k..]);
        (
            s.as_ref().map(|s| s.mean_n),
            s.as_ref().map(|s| s.std_n),
            Some(distance_mm[k]),
        )
    }

    /// Keys of the dem stage entries in a run directory.
    fn dem_keys(wd: &Path) -> std::collections::BTreeSet<String> {
        std::fs::read_dir(wd.join("stages/dem"))
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    // Lock files and scratch directories of the cache start with a dot.
                    .filter(|n| !n.starts_with('.'))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Runs `snowpen penetrate`. The run directory is shared by the runs of one scene, so the
    /// import of the CSVs (voxelised clump masses: about 40 s at 5 k spheres) is done once, by
    /// the first run, and cached; every run gets its own dem stage through a distinct
    /// `moving_average_samples` (`run_index`; it only sets the window of the force plot).
    fn run_snowpen(
        t: &Tools,
        scene: &Path,
        threads: usize,
        push: &Push,
        tag: &str,
        run_index: usize,
    ) -> Result<RunResult> {
        let name = scene
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let wd = t.scratch.join(format!("snowpen-wd-{name}"));
        let out = t.scratch.join(format!("snowpen-out-{tag}"));
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&t.scratch)?;
        let before = dem_keys(&wd);
        let cfg = t.scratch.join(format!("snowpen-{tag}.toml"));
        // The time step Yade is given too (snowpen's own from the first run of the scene), so
        // both codes step alike even if the critical-step rule changes between runs.
        let dt_line = push
            .dt_s
            .map(|dt| format!("time_step_s = {dt:?}\n"))
            .unwrap_or_default();
        std::fs::write(
            &cfg,
            format!(
                "[dem]\nyoung_modulus_pa = {:?}\nstart_gap_m = {:?}\ntarget_depth_m = {:?}\nsnapshot_count = 0\ncheckpoint_interval_s = 0.0\nmoving_average_samples = {}\n{dt_line}",
                push.young_pa, push.start_gap_m, push.target_depth_m, 300 + run_index
            ),
        )?;
        let o = Command::new("/usr/bin/time")
            .arg("-v")
            .arg(&t.snowpen)
            .arg("--quiet")
            .arg("--workdir")
            .arg(&wd)
            .arg("penetrate")
            .arg("--spheres")
            .arg(scene.join("spheres.csv"))
            .arg("--bonds")
            .arg(scene.join("bonds.csv"))
            .arg("--bond-tolerance-m")
            .arg(format!("{:?}", push.tolerance_m))
            .arg("--out")
            .arg(&out)
            .arg("--config")
            .arg(&cfg)
            .env("RAYON_NUM_THREADS", threads.to_string())
            .output()
            .with_context(|| format!("cannot run {}", t.snowpen.display()))?;
        let stderr = String::from_utf8_lossy(&o.stderr);
        if !o.status.success() {
            bail!("snowpen penetrate failed ({}):\n{stderr}", o.status);
        }
        let (wall, cpu, rss) = time_v(&stderr);
        // The summary carries no wall-clock field; the dem stage's manifest has the stage's wall
        // time (assembly, steps, outputs) and that of the steps alone.
        let new: Vec<String> = dem_keys(&wd).difference(&before).cloned().collect();
        let [key] = new.as_slice() else {
            bail!(
                "{}: expected one new dem stage entry, found {new:?}",
                wd.display()
            );
        };
        let manifest_path = wd.join("stages/dem").join(key).join("manifest.json");
        let manifest: Value = serde_json::from_str(
            &std::fs::read_to_string(&manifest_path)
                .with_context(|| format!("cannot read {}", manifest_path.display()))?,
        )?;
        let dem_stage_s = manifest["wall_time_s"].as_f64().unwrap_or(f64::NAN);
        let steps_s = manifest["info"]["steps_wall_time_s"]
            .as_f64()
            .ok_or_else(|| anyhow!("{}: no info.steps_wall_time_s", manifest_path.display()))?;
        let sum_path = out.join("penetration_summary.json");
        let sum: Value = serde_json::from_str(
            &std::fs::read_to_string(&sum_path)
                .with_context(|| format!("cannot read {}", sum_path.display()))?,
        )?;
        let g = |k: &str| sum[k].as_f64().unwrap_or(f64::NAN);
        let mut r = RunResult {
            code: "snowpen",
            scene: scene.display().to_string(),
            threads,
            steps: sum["push_steps"].as_u64().unwrap_or(0),
            spheres: sum["spheres"].as_u64().unwrap_or(0) as usize,
            loop_s: steps_s,
            process_wall_s: wall,
            process_cpu_s: cpu,
            // snowpen's cache resets the kernel's peak-RSS counter at each stage, so the
            // process's maximum RSS that /usr/bin/time reports is only that of the last stage;
            // the dem stage's manifest has the peak of the stage that holds the scene.
            max_rss_kib: rss.max(manifest["peak_memory_bytes"].as_u64().unwrap_or(0) / 1024),
            bond_contacts: sum["bonds"].as_u64().unwrap_or(0) as usize,
            broken_bond_contacts: sum["broken_bonds"].as_u64().unwrap_or(0) as usize,
            dt_s: g("time_step_s"),
            start_gap_m: push.start_gap_m,
            extra: json!({
                "critical_time_step_s": g("critical_time_step_s"),
                "dem_stage_wall_s": dem_stage_s,
                "surface_z_m": g("surface_z_m"),
                "start_tip_z_m": g("surface_z_m") + push.start_gap_m,
            }),
            ..Default::default()
        };
        if push.force_csv {
            let p = snowpen_smp::Profile::from_csv(&out.join("probe_force_binned.csv"))?;
            (r.mean_force_n, r.std_force_n, r.first_contact_mm) =
                mean_std_after_contact(&p.distance_mm, &p.force_n);
            let keep = t.scratch.join(format!("force-{tag}.csv"));
            std::fs::copy(out.join("probe_force_binned.csv"), keep)?;
        }
        Ok(r)
    }

    fn run_yade(
        t: &Tools,
        scene: &Path,
        threads: usize,
        push: &Push,
        tag: &str,
    ) -> Result<RunResult> {
        let steps = push
            .steps
            .ok_or_else(|| anyhow!("Yade needs the step count"))?;
        let dt = push
            .dt_s
            .ok_or_else(|| anyhow!("Yade needs the time step"))?;
        let force_csv = t.scratch.join(format!("yade-force-{tag}.csv"));
        let mut cmd = Command::new("/usr/bin/time");
        cmd.arg("-v")
            .arg("yade")
            .arg(format!("-j{threads}"))
            .arg("-n")
            .arg("-x")
            .arg(&t.yade_script)
            .arg("--scene")
            .arg(scene)
            .arg("--dt")
            .arg(format!("{dt:?}"))
            .arg("--steps")
            .arg(steps.to_string())
            .arg("--tolerance-m")
            .arg(format!("{:?}", push.tolerance_m))
            .arg("--young-pa")
            .arg(format!("{:?}", push.young_pa))
            .arg("--start-gap-m")
            .arg(format!("{:?}", push.start_gap_m))
            .env("OMP_NUM_THREADS", threads.to_string());
        if let Some(z) = push.start_tip_z_m {
            cmd.arg("--start-tip-z-m").arg(format!("{z:?}"));
        }
        if push.force_csv {
            cmd.arg("--force-csv").arg(&force_csv);
        }
        let o = cmd.output().context("cannot run yade")?;
        let stdout = String::from_utf8_lossy(&o.stdout);
        let stderr = String::from_utf8_lossy(&o.stderr);
        let line = stdout
            .lines()
            .find_map(|l| l.strip_prefix("YADE_SNOW_JSON "))
            .ok_or_else(|| anyhow!("yade printed no result ({}):\n{stdout}\n{stderr}", o.status))?;
        let y: Value = serde_json::from_str(line)?;
        let (wall, cpu, rss) = time_v(&stderr);
        let g = |k: &str| y[k].as_f64().unwrap_or(f64::NAN);
        let u = |k: &str| y[k].as_u64().unwrap_or(0) as usize;
        let mut r = RunResult {
            code: "yade",
            scene: scene.display().to_string(),
            threads,
            steps: u("steps") as u64,
            spheres: u("spheres"),
            loop_s: g("loop_wall_s"),
            process_wall_s: wall,
            process_cpu_s: cpu,
            max_rss_kib: rss,
            bond_contacts: u("bonded_contacts_found"),
            broken_bond_contacts: u("broken_bond_contacts"),
            dt_s: g("dt_s"),
            start_gap_m: push.start_gap_m,
            extra: y.clone(),
            ..Default::default()
        };
        if push.force_csv {
            let text = std::fs::read_to_string(&force_csv)
                .with_context(|| format!("cannot read {}", force_csv.display()))?;
            let (mut d, mut f) = (Vec::new(), Vec::new());
            for (n, l) in text.lines().enumerate().skip(1) {
                let v: Vec<&str> = l.split(',').collect();
                let num = |i: usize| -> Result<f64> {
                    v.get(i).and_then(|x| x.parse().ok()).ok_or_else(|| {
                        anyhow!("{} line {}: bad field {i}", force_csv.display(), n + 1)
                    })
                };
                d.push(num(1)? * 1e3);
                f.push(num(4)?);
            }
            let b = snowpen_smp::signal::bin_to_spacing(&d, &f, SPACING_MM)?;
            (r.mean_force_n, r.std_force_n, r.first_contact_mm) =
                mean_std_after_contact(&b.distance_mm, &b.force_n);
            let _ = std::fs::remove_file(force_csv.with_extension("csv.raw"));
        }
        Ok(r)
    }

    fn median(v: &mut [f64]) -> f64 {
        snowpen_core::median(v).unwrap_or(f64::NAN)
    }

    fn cpu_model() -> String {
        std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| {
                t.lines().find_map(|l| {
                    l.strip_prefix("model name")
                        .map(|v| v.trim_start_matches([' ', '\t', ':']).to_string())
                })
            })
            .unwrap_or_else(|| "unknown".into())
    }

    fn load() -> String {
        std::fs::read_to_string("/proc/loadavg")
            .map(|t| t.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
            .unwrap_or_default()
    }

    fn default_steps(spheres: usize) -> u64 {
        match spheres {
            0..=20_000 => 3000,
            20_001..=200_000 => 600,
            _ => 100,
        }
    }

    pub fn run(o: &Opts, out: &Path) -> Result<()> {
        if o.scenes.is_empty() {
            bail!("--compare needs --scenes DIR[,DIR…] (scene directories written by this example)\n{USAGE}");
        }
        std::fs::create_dir_all(out)?;
        // The snowpen binary is built next to this example (same profile, same target dir).
        let exe = std::env::current_exe()?;
        let release = exe
            .parent()
            .and_then(Path::parent)
            .ok_or_else(|| anyhow!("cannot locate the target directory from {}", exe.display()))?;
        let snowpen = release.join("snowpen");
        if !snowpen.is_file() {
            bail!(
                "{} not found: build it first with `cargo build --release -p snowpen --bin snowpen`",
                snowpen.display()
            );
        }
        let tools = Tools {
            snowpen,
            yade_script: Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../snowpen-dem/bench/yade_snow.py"),
            scratch: out.join("runs"),
        };
        let yade_version = Command::new("yade")
            .arg("--version")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_else(|_| "yade not found".into());
        let header = json!({
            "cpu": cpu_model(),
            "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
            "yade": yade_version,
            "start_load": load(),
            "command": std::env::args().collect::<Vec<_>>().join(" "),
        });
        println!("{}", serde_json::to_string_pretty(&header)?);
        let mut all: Vec<RunResult> = Vec::new();
        let save = |all: &Vec<RunResult>| -> Result<()> {
            std::fs::write(
                out.join("results.json"),
                serde_json::to_string_pretty(&json!({ "header": header, "runs": all }))?,
            )?;
            Ok(())
        };
        for (si, scene) in o.scenes.iter().enumerate() {
            let info: Value = serde_json::from_str(
                &std::fs::read_to_string(scene.join("scene.json"))
                    .with_context(|| format!("{}: no scene.json", scene.display()))?,
            )?;
            let tol = info["bond_tolerance_m"].as_f64().ok_or_else(|| {
                anyhow!("{}: scene.json has no bond_tolerance_m", scene.display())
            })?;
            let contacts = info["contacts"].as_u64().unwrap_or(0) as usize;
            let spheres = info["spheres"].as_u64().unwrap_or(0) as usize;
            let mean_r = info["mean_sphere_radius_m"].as_f64().unwrap_or(f64::NAN);
            let name = scene
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            // The time step: snowpen's own (0.5 × its critical step), from a one-step run.
            let probe = Push {
                young_pa: o.young_pa,
                tolerance_m: tol,
                start_gap_m: 0.0,
                target_depth_m: 1e-12,
                steps: None,
                dt_s: None,
                force_csv: false,
                start_tip_z_m: None,
            };
            let mut first =
                run_snowpen(&tools, scene, 2, &probe, &format!("{name}-dt"), all.len())?;
            first.kind = "dt";
            all.push(first.clone());
            let dt = first.dt_s;
            println!("scene {name}: {spheres} spheres, {contacts} contacts, dt = {dt:e} s (0.5 × critical {:e} s), bond contacts {}", first.extra["critical_time_step_s"].as_f64().unwrap_or(f64::NAN), first.bond_contacts);
            if !o.skip_speed {
                let steps = o
                    .speed_steps
                    .get(si)
                    .copied()
                    .unwrap_or_else(|| default_steps(spheres));
                let v = 0.02;
                let push = Push {
                    young_pa: o.young_pa,
                    tolerance_m: tol,
                    start_gap_m: 0.0,
                    // steps − ½ so that rounding gives `steps` steps.
                    target_depth_m: (steps as f64 - 0.5) * v * dt,
                    steps: None,
                    dt_s: Some(dt),
                    force_csv: false,
                    start_tip_z_m: None,
                };
                for rep in 0..o.repeats {
                    for &th in &o.threads {
                        let tag = format!("{name}-speed-t{th}-r{rep}");
                        let mut a = run_snowpen(&tools, scene, th, &push, &tag, all.len())?;
                        a.contacts = contacts;
                        a.kind = "speed";
                        let mut p = push.clone();
                        p.steps = Some(a.steps);
                        let mut b = run_yade(&tools, scene, th, &p, &tag)?;
                        b.contacts = contacts;
                        b.kind = "speed";
                        println!(
                            "{name} threads {th} rep {rep}: snowpen {:.1} ns/sphere-step ({} steps, loop {:.2} s, process {:.2} s, RSS {} MiB) | yade {:.1} ns/sphere-step (loop {:.2} s, process {:.2} s, bonded contacts {}, live contacts at end {}) | ratio {:.2} | load {}",
                            a.ns_sphere(), a.steps, a.loop_s, a.process_wall_s, a.max_rss_kib / 1024,
                            b.ns_sphere(), b.loop_s, b.process_wall_s, b.bond_contacts, b.extra["contacts_end"],
                            b.ns_sphere() / a.ns_sphere(), load()
                        );
                        all.push(a);
                        all.push(b);
                        save(&all)?;
                    }
                }
            }
            if si == 0 && !o.skip_physics {
                let gap0 = 0.05 * mean_r;
                for k in 0..o.realisations {
                    let push = Push {
                        young_pa: o.young_pa,
                        tolerance_m: tol,
                        start_gap_m: gap0 + k as f64 * o.perturb_m,
                        target_depth_m: o.physics_depth_m,
                        steps: None,
                        dt_s: Some(dt),
                        force_csv: true,
                        start_tip_z_m: None,
                    };
                    let tag = format!("{name}-physics-{k}");
                    let th = o.physics_threads;
                    let mut a = run_snowpen(&tools, scene, th, &push, &tag, all.len())?;
                    a.contacts = contacts;
                    a.kind = "physics";
                    let mut p = push.clone();
                    p.steps = Some(a.steps);
                    // Same start as snowpen: the gap above the surface under the probe.
                    p.start_tip_z_m = a.extra["start_tip_z_m"].as_f64().filter(|z| z.is_finite());
                    let mut b = run_yade(&tools, scene, th, &p, &tag)?;
                    b.contacts = contacts;
                    b.kind = "physics";
                    for r in [&a, &b] {
                        println!(
                            "{name} physics {k} {}: gap {:.3e} m, {} steps, first contact {:?} mm, mean F {:?} N, std {:?} N, broken bond contacts {} of {}",
                            r.code, r.start_gap_m, r.steps, r.first_contact_mm, r.mean_force_n, r.std_force_n, r.broken_bond_contacts, r.bond_contacts
                        );
                    }
                    all.push(a);
                    all.push(b);
                    save(&all)?;
                }
            }
        }
        summarise(&all, o, out)
    }

    /// Prints (and writes `summary.md`) the speed table and the physics comparison.
    fn summarise(all: &[RunResult], o: &Opts, out: &Path) -> Result<()> {
        let mut md = String::new();
        md.push_str("| scene | spheres | contacts | threads | snowpen ns/sphere-step | Yade ns/sphere-step | ratio (median, range) | snowpen ns/contact-step | Yade ns/contact-step | whole process ns/sphere-step snowpen / Yade | CPU ns/sphere-step snowpen process / Yade loop |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
        let mut scenes: Vec<&str> = all.iter().map(|r| r.scene.as_str()).collect();
        scenes.dedup();
        for sc in &scenes {
            for &th in &o.threads {
                let pick = |code: &str| -> Vec<&RunResult> {
                    all.iter()
                        .filter(|r| {
                            r.scene == *sc && r.threads == th && r.code == code && r.kind == "speed"
                        })
                        .collect()
                };
                let (a, b) = (pick("snowpen"), pick("yade"));
                if a.is_empty() || a.len() != b.len() {
                    continue;
                }
                let m = |v: &[&RunResult], f: fn(&RunResult) -> f64| -> f64 {
                    let mut x: Vec<f64> = v.iter().map(|r| f(r)).collect();
                    median(&mut x)
                };
                let mut ratios: Vec<f64> = a
                    .iter()
                    .zip(&b)
                    .map(|(a, b)| b.ns_sphere() / a.ns_sphere())
                    .collect();
                let (rmin, rmax) = ratios
                    .iter()
                    .fold((f64::INFINITY, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
                let rmed = median(&mut ratios);
                md.push_str(&format!(
                    "| {} | {} | {} | {th} | {:.1} | {:.1} | {:.2} ({:.2}–{:.2}) | {:.1} | {:.1} | {:.1} / {:.1} | {:.1} / {:.1} |\n",
                    Path::new(sc).file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
                    a[0].spheres, a[0].contacts,
                    m(&a, RunResult::ns_sphere), m(&b, RunResult::ns_sphere), rmed, rmin, rmax,
                    m(&a, RunResult::ns_contact), m(&b, RunResult::ns_contact),
                    m(&a, RunResult::ns_sphere_process), m(&b, RunResult::ns_sphere_process),
                    m(&a, RunResult::cpu_ns_sphere), m(&b, RunResult::cpu_ns_sphere),
                ));
            }
        }
        let phys: Vec<&RunResult> = all.iter().filter(|r| r.kind == "physics").collect();
        if !phys.is_empty() {
            md.push_str("\n| code | realisation gap [m] | steps | first contact [mm] | mean F [N] | std F [N] | broken bond contacts | bond contacts |\n|---|---|---|---|---|---|---|---|\n");
            for r in &phys {
                md.push_str(&format!(
                    "| {} | {:.4e} | {} | {} | {} | {} | {} | {} |\n",
                    r.code,
                    r.start_gap_m,
                    r.steps,
                    r.first_contact_mm
                        .map(|x| format!("{x:.4}"))
                        .unwrap_or("-".into()),
                    r.mean_force_n
                        .map(|x| format!("{x:.4e}"))
                        .unwrap_or("-".into()),
                    r.std_force_n
                        .map(|x| format!("{x:.4e}"))
                        .unwrap_or("-".into()),
                    r.broken_bond_contacts,
                    r.bond_contacts
                ));
            }
            for code in ["snowpen", "yade"] {
                let v: Vec<&&RunResult> = phys.iter().filter(|r| r.code == code).collect();
                let n = v.len() as f64;
                let mean = |f: &dyn Fn(&RunResult) -> f64| v.iter().map(|r| f(r)).sum::<f64>() / n;
                md.push_str(&format!(
                    "\n{code}: over {} realisations, mean F {:.4e} N, std F {:.4e} N, broken bond contacts {:.1}",
                    v.len(),
                    mean(&|r| r.mean_force_n.unwrap_or(f64::NAN)),
                    mean(&|r| r.std_force_n.unwrap_or(f64::NAN)),
                    mean(&|r| r.broken_bond_contacts as f64),
                ));
            }
            md.push('\n');
        }
        println!("\n{md}");
        std::fs::write(out.join("summary.md"), &md)?;
        Ok(())
    }
}

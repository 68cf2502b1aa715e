//! Grains on a real segmented snow µCT slice (issue 21 item 3): the SnowEx 2020 slice of pit 2N13
//! (139–137 cm, 20 µm pixels, binary, ice white) split by `snowpen_grains` as a 2D analogue (one
//! slice) and as a 3D stack made by extruding it, with the CTAn structure thickness of the same
//! campaign (pit 2S7, 55 sub-samples) as a sanity range for the grain sizes.
//!
//! `cargo run --release -p snowpen-lab --example grains_snowex -- [--data DIR] [--crop 360]
//! [--extrude 16] [--pixel-um 20] [--png DIR] [--round-ct C_R --round-area K [--round-volume M]]`
//!
//! `--data` defaults to `../shared/data/snowex_2s7_smp_microct`. The slice's ice lies in a
//! circular volume of interest, pore outside it, so the split runs on the central `--crop` square
//! (inside the circle) with `Border::Ice` (the cut faces are not surfaces). `--png DIR` writes
//! `DIR/grains_snowex_{default,v1}.png` (the default split and that of c_t alone). Prints Markdown tables.

use std::path::{Path, PathBuf};

use ndarray::{s, Array3};
use snowpen_core::{NoProgress, Volume};
use snowpen_grains::eval::score;
use snowpen_grains::{run, GrainsOutput, GrainsParams};
use snowpen_lab::ctan::read_report;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// The slice as `true` = ice (palette grey ≥ 128), row-major, with its width and height.
fn read_slice(path: &Path) -> (Vec<bool>, usize, usize) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(file).read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    let (w, h) = (info.width as usize, info.height as usize);
    assert_eq!(
        (info.color_type, info.bit_depth),
        (png::ColorType::Indexed, png::BitDepth::Eight),
        "expected an 8-bit palette PNG"
    );
    let pal = reader.info().palette.as_deref().expect("PLTE").to_vec();
    let grey = |i: u8| {
        let c = &pal[3 * i as usize..3 * i as usize + 3];
        assert!(
            c[0] == c[1] && c[1] == c[2],
            "palette entry {i} is not grey"
        );
        c[0]
    };
    let ice = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .map(|(i, j)| grey(buf[j * info.line_size + i]) >= 128)
        .collect();
    (ice, w, h)
}

/// Per-slice 2D rows of a CTAn report: the values of the columns `abbrev` (by the abbreviation
/// row under the `File name,Z position,…` header), one row per slice; empty cells are skipped.
fn ctan_slice_columns(path: &Path, abbrev: &[&str]) -> Vec<Vec<f64>> {
    // The reports are Latin-1 (degree signs): read bytes, keep the ASCII numbers.
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let text = String::from_utf8_lossy(&bytes);
    let lines: Vec<&str> = text.lines().collect();
    let head = lines
        .iter()
        .position(|l| l.starts_with("File name,Z position"))
        .unwrap_or_else(|| panic!("{}: no per-slice 2D table", path.display()));
    let abbr: Vec<&str> = lines[head + 1].split(',').collect();
    let cols: Vec<usize> = abbrev
        .iter()
        .map(|a| {
            abbr.iter()
                .position(|c| c.trim() == *a)
                .unwrap_or_else(|| panic!("{}: no column {a}", path.display()))
        })
        .collect();
    let mut out = vec![Vec::new(); abbrev.len()];
    // Header, abbreviations, units, then one row per slice until the first empty line.
    for line in lines[head + 3..]
        .iter()
        .take_while(|l| !l.trim().is_empty())
    {
        let cells: Vec<&str> = line.split(',').collect();
        for (o, &c) in out.iter_mut().zip(&cols) {
            if let Some(v) = cells.get(c).and_then(|v| v.trim().parse::<f64>().ok()) {
                o.push(v);
            }
        }
    }
    out
}

/// CTAn's 2D descriptors of a binary slice (`ice[j * n + i]`, n × n, pixel `px_mm`): ice area
/// fraction, structure thickness of the plate model 2·Obj.Ar / Obj.Pm [mm] with the perimeter
/// from a four-direction Cauchy–Crofton count of ice–pore transitions (the crop's sides are not
/// perimeter), and the number of 8-connected objects.
fn slice_2d(ice: &[u8], n: usize, px_mm: f64) -> (f64, f64, usize) {
    let at = |i: usize, j: usize| ice[j * n + i] == 1;
    let area = ice.iter().filter(|&&v| v == 1).count() as f64 * px_mm * px_mm;
    let (mut axis, mut diag) = (0usize, 0usize);
    for j in 0..n {
        for i in 0..n {
            if i + 1 < n && at(i, j) != at(i + 1, j) {
                axis += 1;
            }
            if j + 1 < n && at(i, j) != at(i, j + 1) {
                axis += 1;
            }
            if i + 1 < n && j + 1 < n && at(i, j) != at(i + 1, j + 1) {
                diag += 1;
            }
            if i >= 1 && j + 1 < n && at(i, j) != at(i - 1, j + 1) {
                diag += 1;
            }
        }
    }
    // P = ½ Σ_θ Δθ · (crossings per unit length of lines) · …: four directions of Δθ = π/4, line
    // spacing δ (axes) and δ/√2 (diagonals).
    let perimeter = 0.5
        * std::f64::consts::FRAC_PI_4
        * (axis as f64 * px_mm + diag as f64 * px_mm / std::f64::consts::SQRT_2);
    let mut seen = vec![false; n * n];
    let mut objects = 0;
    for start in 0..n * n {
        if ice[start] != 1 || seen[start] {
            continue;
        }
        objects += 1;
        seen[start] = true;
        let mut stack = vec![start];
        while let Some(p) = stack.pop() {
            let (i, j) = ((p % n) as i64, (p / n) as i64);
            for dj in -1..=1 {
                for di in -1..=1 {
                    let (a, b) = (i + di, j + dj);
                    if a < 0 || b < 0 || a >= n as i64 || b >= n as i64 {
                        continue;
                    }
                    let q = b as usize * n + a as usize;
                    if ice[q] == 1 && !seen[q] {
                        seen[q] = true;
                        stack.push(q);
                    }
                }
            }
        }
    }
    (
        area / (n * n) as f64 / (px_mm * px_mm),
        2.0 * area / perimeter,
        objects,
    )
}

fn quantiles(v: &mut [f64]) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    [q(0.25), q(0.5), q(0.75)]
}

/// Grain-size statistics of a split [mm]: interior grains (not cut by the crop's sides).
struct Sizes {
    grains: usize,
    interior: usize,
    bonds: usize,
    coordination: f64,
    /// Equivalent-circle diameter 2√(A/π) of the interior grains' section, quartiles.
    ecd_mm: [f64; 3],
    /// Largest inscribed diameter 2R of the interior grains (raw distance map − ½ pixel).
    inscribed_mm: [f64; 3],
    /// Bond neck diameter 2 r_n (raw − ½ pixel), quartiles over all bonds.
    neck_mm: [f64; 3],
}

fn sizes(out: &GrainsOutput, px_mm: f64, layers: usize) -> Sizes {
    // Grains cut by the crop's side faces (x or y); every grain of the stack meets its z faces.
    let l = &out.labels.data;
    let (_, ny, nx) = l.dim();
    let mut cut = std::collections::HashSet::new();
    for ((_, j, i), &g) in l.indexed_iter() {
        if j == 0 || i == 0 || j + 1 == ny || i + 1 == nx {
            cut.insert(g);
        }
    }
    let interior: Vec<_> = out.grains.iter().filter(|g| !cut.contains(&g.id)).collect();
    // A grain of the extruded stack spans all its layers; its section is voxels / layers.
    let mut ecd: Vec<f64> = interior
        .iter()
        .map(|g| 2.0 * (g.voxel_count as f64 / layers as f64 / std::f64::consts::PI).sqrt() * px_mm)
        .collect();
    let mut ins: Vec<f64> = interior
        .iter()
        .map(|g| 2.0 * (g.max_inscribed_radius_m * 1e3 - 0.5 * px_mm))
        .collect();
    let mut neck: Vec<f64> = out
        .bonds
        .iter()
        .map(|b| 2.0 * (b.neck_radius_m * 1e3 - 0.5 * px_mm))
        .collect();
    Sizes {
        grains: out.grains.len(),
        interior: interior.len(),
        bonds: out.bonds.len(),
        coordination: out.summary.mean_coordination,
        ecd_mm: quantiles(&mut ecd),
        inscribed_mm: quantiles(&mut ins),
        neck_mm: quantiles(&mut neck),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let data = arg(&args, "--data").map_or(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/snowex_2s7_smp_microct"),
        PathBuf::from,
    );
    let data = data.canonicalize().unwrap_or(data);
    let crop: usize = arg(&args, "--crop").map_or(360, |s| s.parse().expect("--crop N"));
    let extrude: usize = arg(&args, "--extrude").map_or(16, |s| s.parse().expect("--extrude N"));
    let px_um: f64 = arg(&args, "--pixel-um").map_or(20.0, |s| s.parse().expect("--pixel-um"));
    let png_dir = arg(&args, "--png").map(PathBuf::from);
    let px_mm = px_um * 1e-3;

    let slice = data.join("2n13_139-137cm_20um_redo_rec_voi_0253.png");
    let (ice, w, h) = read_slice(&slice);
    // The circular volume of interest: the farthest ice pixel from the image centre.
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let r_voi = (0..w * h)
        .filter(|&p| ice[p])
        .map(|p| ((p % w) as f64 - cx).hypot((p / w) as f64 - cy))
        .fold(0.0, f64::max);
    let half_diag = crop as f64 / std::f64::consts::SQRT_2;
    assert!(
        half_diag < r_voi,
        "--crop {crop}: the square's corners (at {half_diag:.1} px) leave the VOI (radius {r_voi:.1} px)"
    );
    let (x0, y0) = ((w - crop) / 2, (h - crop) / 2);
    // Row 0 of the PNG is y = crop − 1 (y up in the volume, like the other figures).
    let cropped = Array3::from_shape_fn((1, crop, crop), |(_, j, i)| {
        ice[(y0 + crop - 1 - j) * w + x0 + i] as u8
    });
    let ice_fraction = cropped.iter().filter(|&&v| v == 1).count() as f64 / (crop * crop) as f64;
    let voxel_m = px_um * 1e-6;

    let mut variants = vec![
        ("default", GrainsParams::default()),
        (
            "c_t alone (version 1)",
            GrainsParams {
                round_neck_max_constriction_ratio: 0.0,
                ..GrainsParams::default()
            },
        ),
        (
            "plain watershed",
            GrainsParams {
                max_constriction_ratio: 2.0,
                ..GrainsParams::default()
            },
        ),
    ];
    if let (Some(c), Some(k)) = (arg(&args, "--round-ct"), arg(&args, "--round-area")) {
        variants.push((
            "round necks",
            GrainsParams {
                round_neck_max_constriction_ratio: c.parse().expect("--round-ct"),
                round_neck_max_area_ratio: k.parse().expect("--round-area"),
                round_neck_max_volume_ratio: arg(&args, "--round-volume")
                    .map_or(0.0, |m| m.parse().expect("--round-volume")),
                ..GrainsParams::default()
            },
        ));
    }

    println!("## grains on the SnowEx µCT slice\n");
    println!("- slice: `{}` ({w} × {h} px, VOI radius {r_voi:.1} px), central {crop} × {crop} px = {:.2} × {:.2} mm, {px_um} µm pixels, ice fraction {ice_fraction:.3}", slice.display(), crop as f64 * px_mm, crop as f64 * px_mm);
    println!(
        "- command: `cargo run --release -p snowpen-lab --example grains_snowex -- {}`\n",
        args.join(" ")
    );
    println!("| input | method | grains | interior grains | bonds | coordination | equivalent-circle diameter q25 / q50 / q75 [mm] | inscribed diameter 2R q25 / q50 / q75 [mm] | neck diameter q25 / q50 / q75 [mm] | ARI of the stack's slices vs the 2D split |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (name, p) in &variants {
        let valid = p.check().expect("params");
        let flat = Volume::new(cropped.clone(), voxel_m).expect("volume");
        let out2 = run(&flat, &valid, &NoProgress).expect("grains 2D");
        let stack = Volume::new(
            cropped
                .broadcast((extrude, crop, crop))
                .expect("extrude")
                .to_owned(),
            voxel_m,
        )
        .expect("volume");
        let out3 = run(&stack, &valid, &NoProgress).expect("grains 3D");
        // Does the stack split each layer like the 2D analogue? ARI of every layer against it.
        let aris: Vec<f64> = (0..extrude)
            .map(|z| {
                let layer = out3.labels.data.slice(s![z..z + 1, .., ..]);
                score(out2.labels.data.view(), &[], layer, &[]).ari
            })
            .collect();
        let ari_min = aris.iter().copied().fold(f64::INFINITY, f64::min);
        let fmt = |q: [f64; 3]| format!("{:.3} / {:.3} / {:.3}", q[0], q[1], q[2]);
        for (input, out, layers, ari) in [
            ("2D (one slice)", &out2, 1, "–".to_string()),
            (
                &*format!("3D, {extrude} layers"),
                &out3,
                extrude,
                format!("min {ari_min:.4}"),
            ),
        ] {
            let sz = sizes(out, px_mm, layers);
            println!(
                "| {input} | {name} | {} | {} | {} | {:.2} | {} | {} | {} | {ari} |",
                sz.grains,
                sz.interior,
                sz.bonds,
                sz.coordination,
                fmt(sz.ecd_mm),
                fmt(sz.inscribed_mm),
                fmt(sz.neck_mm),
            );
        }
        if let Some(dir) = &png_dir {
            std::fs::create_dir_all(dir).expect("png dir");
            // Row 0 of the picture at the top: flip y back.
            let labels: Vec<u32> = (0..crop)
                .rev()
                .flat_map(|j| {
                    let l = &out2.labels.data;
                    (0..crop).map(move |i| l[[0, j, i]])
                })
                .collect();
            let file = match *name {
                "default" => "grains_snowex_default.png",
                "c_t alone (version 1)" => "grains_snowex_v1.png",
                _ => continue,
            };
            let title = format!(
                "2N13, {:.1} mm: {} grains ({name})",
                crop as f64 * px_mm,
                out2.grains.len()
            );
            snowpen_viz::plot::grain_slice_png(&dir.join(file), &labels, crop, crop, &title)
                .expect("png");
        }
    }

    // CTAn structure thickness of the same campaign (pit 2S7), every sub-sample.
    let ctan_dir = data.join("microCT_CTAn");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&ctan_dir)
        .unwrap_or_else(|e| panic!("{}: {e}", ctan_dir.display()))
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .collect();
    files.sort();
    let reports: Vec<_> = files
        .iter()
        .map(|f| read_report(f).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let mut th: Vec<f64> = reports.iter().map(|r| r.st_th_mm).collect();
    let mut sd: Vec<f64> = reports.iter().map(|r| r.st_th_sd_mm).collect();
    let mut phi: Vec<f64> = reports.iter().map(|r| r.obj_v_tv_percent).collect();
    let n = th.len();
    let [t25, t50, t75] = quantiles(&mut th);
    let [s25, s50, s75] = quantiles(&mut sd);
    let [p25, p50, p75] = quantiles(&mut phi);
    println!(
        "\nCTAn 3D analysis, pit 2S7, {n} sub-samples (`{}`):\n",
        ctan_dir.display()
    );
    println!("| quantity | min | q25 | median | q75 | max |\n|---|---|---|---|---|---|");
    println!(
        "| structure thickness St.Th [mm] | {:.3} | {t25:.3} | {t50:.3} | {t75:.3} | {:.3} |",
        th[0],
        th[n - 1]
    );
    println!(
        "| St.Th SD [mm] | {:.3} | {s25:.3} | {s50:.3} | {s75:.3} | {:.3} |",
        sd[0],
        sd[n - 1]
    );
    println!(
        "| ice fraction Obj.V/TV [%] | {:.1} | {p25:.1} | {p50:.1} | {p75:.1} | {:.1} |",
        phi[0],
        phi[n - 1]
    );
    let row = |name: &str, v: &mut Vec<f64>, ours: String| {
        let m = v.len();
        let [a, b, c] = quantiles(v);
        println!(
            "| {name} | {:.3} | {a:.3} | {b:.3} | {c:.3} | {:.3} | {ours} |",
            v[0],
            v[m - 1]
        );
    };
    let mut th2 = Vec::new();
    let mut frac2 = Vec::new();
    for f in &files {
        let c = ctan_slice_columns(f, &["St.Th(pl)", "Obj.Ar/T.Ar"]);
        th2.extend(&c[0]);
        frac2.extend(c[1].iter().map(|p| p / 100.0));
    }
    let (frac, th_pl, objects) = slice_2d(cropped.as_slice().expect("contiguous"), crop, px_mm);
    println!(
        "\nCTAn 2D analysis, every slice of the {n} sub-samples ({} slices), against the same \
         descriptors of our {crop} × {crop} crop ({objects} 8-connected ice objects):\n",
        th2.len()
    );
    println!(
        "| quantity | min | q25 | median | q75 | max | this slice |\n|---|---|---|---|---|---|---|"
    );
    row(
        "structure thickness, plate model St.Th(pl) [mm]",
        &mut th2,
        format!("{th_pl:.3}"),
    );
    row(
        "ice area fraction Obj.Ar/T.Ar",
        &mut frac2,
        format!("{frac:.3}"),
    );
}

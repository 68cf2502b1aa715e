//! Ground-truth properties of the synthetic generator, checked by brute force.

use std::collections::{BTreeMap, BTreeSet};

use ndarray::{s, Array3};
use snowpen_core::voxel::{edt, label_components, Connectivity, Outside, CROFTON_26};
use snowpen_core::NoProgress;
use snowpen_synth::{
    generate, generate_microstructure, Preset, SampleStats, SynthError, SynthParams, SynthSample,
};

fn small(preset: Preset, n: usize, radius_vox: f64, seed: u64) -> SynthParams {
    let mut p = SynthParams::preset(preset);
    p.shape_zyx_vox = [n; 3];
    p.mean_grain_radius_um = radius_vox * p.voxel_size_um;
    p.seed = seed;
    p
}

fn sample(p: &SynthParams) -> SynthSample {
    generate(&p.check().unwrap(), &NoProgress).unwrap()
}

fn fingerprint(s: &SynthSample) -> (Vec<u16>, Vec<u32>, Vec<u8>, String) {
    (
        s.ct.grey.data.iter().copied().collect(),
        s.micro.labels.data.iter().copied().collect(),
        s.ct.phases.data.iter().copied().collect(),
        format!("{:?}{:?}", s.micro.bonds, s.micro.grains),
    )
}

#[test]
fn same_seed_same_bytes_for_any_thread_count() {
    let p = small(Preset::Rg, 40, 4.0, 11);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| fingerprint(&sample(&p)))
    };
    let one = run(1);
    let two = run(2);
    assert!(one == two, "1 and 2 threads differ");
    assert!(one == run(2), "two runs differ");
    let mut q = p.clone();
    q.seed = 12;
    assert!(
        fingerprint(&sample(&q)).0 != one.0,
        "a different seed gave the same image"
    );
}

#[test]
fn density_within_five_percent_for_all_presets_and_extremes() {
    for preset in Preset::ALL {
        for density in [100.0, 300.0, 450.0] {
            let mut p = small(preset, 56, 4.0, 3);
            p.density_kg_m3 = density;
            let m = generate_microstructure(&p.check().unwrap(), &NoProgress).unwrap();
            let got = SampleStats::measure(&m).density_kg_m3;
            assert!(
                (got / density - 1.0).abs() < 0.05,
                "{preset:?}: requested {density} kg/m³, got {got}"
            );
        }
    }
}

#[test]
fn grain_size_within_five_percent_of_requested() {
    for (preset, radius) in [(Preset::Rg, 6.0), (Preset::Df, 4.0), (Preset::Fc, 6.0)] {
        let p = small(preset, 96, radius, 5);
        let m = generate_microstructure(&p.check().unwrap(), &NoProgress).unwrap();
        let s = SampleStats::measure(&m);
        assert!(
            s.interior_grain_count > 100,
            "{preset:?}: too few grains for a 5 % test"
        );
        let requested = p.mean_grain_radius_um;
        // Measured on the labelled voxels (after overlaps and smoothing), not on the bodies.
        let got = s.mean_equivalent_radius_um;
        assert!(
            (got / requested - 1.0).abs() < 0.05,
            "{preset:?}: requested {requested} µm, got {got}"
        );
        // The spread follows the requested coefficient of variation (loosely: digitisation adds some).
        assert!(
            (s.equivalent_radius_cv - p.grain_radius_cv).abs() < 0.1,
            "{preset:?}: cv {} vs {}",
            s.equivalent_radius_cv,
            p.grain_radius_cv
        );
    }
}

#[test]
fn every_ice_voxel_labelled_and_every_grain_one_26_component() {
    for preset in Preset::ALL {
        let m = generate_microstructure(&small(preset, 56, 5.0, 8).check().unwrap(), &NoProgress)
            .unwrap();
        let lab = &m.labels.data;
        assert!(lab
            .iter()
            .zip(m.ice.data.iter())
            .all(|(&l, &i)| (l > 0) == (i == 1)));
        // Grains are sintered into one network: the largest ice component holds ≥ 99 % of the ice.
        let (comp, n) =
            label_components(m.ice.data.mapv(|v| v == 1).view(), Connectivity::TwentySix);
        let mut sizes = vec![0u64; n as usize + 1];
        comp.iter().for_each(|&c| sizes[c as usize] += 1);
        let largest = *sizes[1..].iter().max().unwrap();
        assert!(
            largest as f64 >= 0.99 * sizes[1..].iter().sum::<u64>() as f64,
            "{preset:?}: ice network falls apart ({n} components)"
        );
        let mut counts = vec![0u64; m.grains.len() + 1];
        lab.iter().for_each(|&l| counts[l as usize] += 1);
        for g in &m.grains {
            assert_eq!(counts[g.id as usize], g.voxel_count);
            assert!(g.voxel_count > 0);
            let [z0, y0, x0] = g.bbox_min_zyx;
            let [z1, y1, x1] = g.bbox_max_zyx;
            let sub = lab.slice(s![z0..=z1, y0..=y1, x0..=x1]).mapv(|l| l == g.id);
            let (_, n) = label_components(sub.view(), Connectivity::TwentySix);
            assert_eq!(n, 1, "{preset:?}: grain {} has {n} components", g.id);
        }
    }
}

/// All 26-neighbour label pairs and their rim-corrected Crofton area [δ²], by brute force over
/// every voxel and both signs of each direction: a cut pair (labels a ≠ b, both ≥ 1) counts its
/// weight (half from each end); a rim pair (a voxel of grain a, a pore voxel at a diagonal step,
/// and a voxel of another grain b on a lattice path between them, the first in the order of the
/// axis masks z, y, zy, x, zx, yx) counts half its weight for (a, b).
fn brute_force_bonds(lab: &Array3<u32>) -> BTreeMap<(u32, u32), f64> {
    let (nz, ny, nx) = lab.dim();
    let at = |k: isize, j: isize, i: isize| {
        let inside =
            k >= 0 && j >= 0 && i >= 0 && k < nz as isize && j < ny as isize && i < nx as isize;
        inside.then(|| lab[[k as usize, j as usize, i as usize]])
    };
    let mut out = BTreeMap::new();
    for ((k, j, i), &a) in lab.indexed_iter() {
        if a == 0 {
            continue;
        }
        let (k, j, i) = (k as isize, j as isize, i as isize);
        for (o, w) in CROFTON_26 {
            for sign in [1isize, -1] {
                let s = o.map(|c| sign * c);
                let Some(b) = at(k + s[0], j + s[1], i + s[2]) else {
                    continue;
                };
                if b != 0 && b != a {
                    // Each pair is visited from both ends.
                    *out.entry((a.min(b), a.max(b))).or_insert(0.0) += 0.5 * w;
                }
                if b != 0 {
                    continue;
                }
                for mask in 1..7usize {
                    let m: Vec<isize> = (0..3)
                        .map(|x| if mask & (1 << x) != 0 { s[x] } else { 0 })
                        .collect();
                    if m == s || m == [0, 0, 0] {
                        continue;
                    }
                    let c = at(k + m[0], j + m[1], i + m[2]).unwrap();
                    if c != 0 && c != a {
                        *out.entry((a.min(c), a.max(c))).or_insert(0.0) += 0.5 * w;
                        break;
                    }
                }
            }
        }
    }
    out
}

#[test]
fn every_true_bond_joins_two_touching_grains_with_the_right_area() {
    for preset in Preset::ALL {
        let m = generate_microstructure(&small(preset, 48, 5.0, 9).check().unwrap(), &NoProgress)
            .unwrap();
        let truth = brute_force_bonds(&m.labels.data);
        let delta2 = m.labels.voxel_size_m[0].powi(2);
        let got: BTreeSet<(u32, u32)> = m.bonds.iter().map(|b| (b.a, b.b)).collect();
        assert_eq!(
            got,
            truth.keys().copied().collect::<BTreeSet<_>>(),
            "{preset:?}: bond sets differ"
        );
        assert!(
            m.bonds.len() >= m.grains.len() / 2,
            "{preset:?}: suspiciously few bonds"
        );
        for b in &m.bonds {
            assert!(b.a < b.b);
            let expect = truth[&(b.a, b.b)] * delta2;
            assert!(
                (b.area_m2 - expect).abs() <= 1e-9 * expect,
                "{preset:?}: bond area {} vs {expect}",
                b.area_m2
            );
            let n = b.normal;
            assert!(((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-9);
            // The centroid of the interface lies inside the volume.
            for c in 0..3 {
                assert!(b.centroid_m[c] > 0.0 && b.centroid_m[c] < 48.0 * m.labels.voxel_size_m[c]);
            }
        }
    }
}

#[test]
fn necks_are_narrower_than_grains() {
    let m = generate_microstructure(&small(Preset::Rg, 64, 6.0, 4).check().unwrap(), &NoProgress)
        .unwrap();
    let ice = m.ice.data.mapv(|v| v == 1);
    let d = edt(ice.view(), [1.0; 3], Outside::Background);
    // Largest inscribed radius per grain [voxels].
    let mut rmax = vec![0.0f32; m.grains.len() + 1];
    for (&l, &dv) in m.labels.data.iter().zip(d.iter()) {
        rmax[l as usize] = rmax[l as usize].max(dv);
    }
    let voxel = m.labels.voxel_size_m[0];
    // Grains cut by the border can be slivers thinner than their neck: judge interior pairs.
    let interior: Vec<_> = m
        .bonds
        .iter()
        .filter(|b| {
            !m.grains[b.a as usize - 1].touches_boundary
                && !m.grains[b.b as usize - 1].touches_boundary
        })
        .collect();
    assert!(interior.len() > 30);
    let narrower = interior
        .iter()
        .filter(|b| {
            b.neck_radius_m / voxel < 0.9 * rmax[b.a as usize].min(rmax[b.b as usize]) as f64
        })
        .count();
    assert!(
        narrower as f64 >= 0.9 * interior.len() as f64,
        "only {narrower} of {} necks are narrower than their grains",
        interior.len()
    );
}

#[test]
fn phases_consistent_and_bubbles_only_in_pore_space() {
    let mut p = small(Preset::Rg, 64, 5.0, 6);
    p.ct.bubble_pore_fraction = 0.05;
    p.ct.mean_bubble_radius_um = 30.0;
    let s = sample(&p);
    let ph = &s.ct.phases.data;
    let (nz, ny, nx) = ph.dim();
    let mut bubble = 0;
    for ((k, j, i), &v) in ph.indexed_iter() {
        assert_eq!(
            v == 1,
            s.micro.ice.data[[k, j, i]] == 1,
            "phase/ice mismatch at {k},{j},{i}"
        );
        if v != 2 {
            continue;
        }
        bubble += 1;
        // With bubble_ice_gap_vox = 1, no ice within 1 voxel along an axis, nor diagonally.
        for dk in -1..=1isize {
            for dj in -1..=1isize {
                for di in -1..=1isize {
                    let (kk, jj, ii) = (k as isize + dk, j as isize + dj, i as isize + di);
                    if kk < 0
                        || jj < 0
                        || ii < 0
                        || kk >= nz as isize
                        || jj >= ny as isize
                        || ii >= nx as isize
                    {
                        continue;
                    }
                    assert_ne!(
                        ph[[kk as usize, jj as usize, ii as usize]],
                        1,
                        "bubble voxel next to ice"
                    );
                }
            }
        }
    }
    assert!(bubble > 0);
    let f = s.ct.report.bubble_pore_fraction;
    assert!(f > 0.03 && f <= 0.051, "bubble fraction of pores {f}");
}

#[test]
fn grey_levels_and_noise_follow_the_snr_definition() {
    let mut p = small(Preset::Rg, 64, 5.0, 2);
    p.density_kg_m3 = 150.0;
    p.ct.bubble_pore_fraction = 0.0;
    let s = sample(&p);
    // Liquid voxels at least 4 voxels from any ice voxel: the PSF (σ = 1, truncated at 3σ) does not
    // reach them, so their grey values are grey_liquid + noise.
    let liquid = s.ct.phases.data.mapv(|v| v == 0);
    let d = edt(liquid.view(), [1.0; 3], Outside::Foreground);
    let vals: Vec<f64> =
        s.ct.grey
            .data
            .iter()
            .zip(d.iter())
            .filter(|(_, &dv)| dv >= 4.0)
            .map(|(&g, _)| g as f64)
            .collect();
    assert!(vals.len() > 10_000, "{}", vals.len());
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64).sqrt();
    let ct = &p.ct;
    let sigma = (ct.grey_liquid as f64 - ct.grey_ice as f64).abs() / ct.snr.unwrap();
    assert!(
        (mean - ct.grey_liquid as f64).abs() < 0.05 * sigma,
        "mean {mean}"
    );
    assert!((sd / sigma - 1.0).abs() < 0.03, "noise sd {sd} vs {sigma}");
    assert!((s.ct.report.noise_sigma - sigma).abs() < 1e-9);
    // The ice mean (deep inside ice is rare at this size: use all ice voxels) lies between the
    // liquid and bubble levels, pulled towards the liquid by the blur.
    let ice: Vec<f64> =
        s.ct.grey
            .data
            .iter()
            .zip(s.ct.phases.data.iter())
            .filter(|(_, &v)| v == 1)
            .map(|(&g, _)| g as f64)
            .collect();
    let ice_mean = ice.iter().sum::<f64>() / ice.len() as f64;
    assert!(
        ice_mean > ct.grey_ice as f64 && ice_mean < ct.grey_liquid as f64,
        "ice mean {ice_mean}"
    );
}

#[test]
fn bad_parameters_are_named() {
    let mut p = SynthParams::preset(Preset::Rg);
    p.density_kg_m3 = 800.0;
    match p.check() {
        Err(SynthError::InvalidParameter { name, .. }) => assert_eq!(name, "density_kg_m3"),
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
    let mut p = SynthParams::preset(Preset::Rg);
    p.mean_grain_radius_um = 5.0; // half a voxel
    assert!(matches!(
        p.check(),
        Err(SynthError::InvalidParameter {
            name: "mean_grain_radius_um",
            ..
        })
    ));
    let mut p = SynthParams::preset(Preset::Rg);
    p.ct.snr = Some(f64::NAN);
    assert!(matches!(
        p.check(),
        Err(SynthError::InvalidParameter { name: "ct.snr", .. })
    ));
    let mut p = SynthParams::preset(Preset::Rg);
    p.shape_zyx_vox = [128, 2, 128];
    let e = p.check().unwrap_err().to_string();
    assert!(
        e.contains("shape_zyx_vox") && e.contains("[128, 2, 128]"),
        "{e}"
    );
}

#[test]
fn params_round_trip_through_json() {
    let p = SynthParams::preset(Preset::Fc);
    let s = serde_json::to_string(&p).unwrap();
    assert!(s.contains("\"FC\""));
    let q: SynthParams = serde_json::from_str(&s).unwrap();
    assert_eq!(p, q);
}

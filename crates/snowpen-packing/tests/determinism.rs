//! Same inputs → same packing bits, for 1 and 2 rayon threads; accuracy against synth truth.

use snowpen_core::NoProgress;
use snowpen_packing::rigid::grain_props_from_labels;
use snowpen_packing::{run, ConnectMode, DeletionRule, PackingInput, PackingOutput, PackingParams};
use snowpen_synth::{generate_microstructure, Microstructure, Preset, SynthParams};

fn sample(preset: Preset, n: usize) -> Microstructure {
    let mut sp = SynthParams::preset(preset);
    sp.shape_zyx_vox = [n, n, n];
    generate_microstructure(&sp.check().unwrap(), &NoProgress).unwrap()
}

fn pack(micro: &Microstructure, params: &PackingParams) -> PackingOutput {
    let grains = grain_props_from_labels(&micro.labels).unwrap();
    let input = PackingInput {
        labels: &micro.labels,
        grains: &grains,
        bonds: &micro.bonds,
    };
    run(&input, &params.check().unwrap(), &NoProgress).unwrap()
}

/// Same packing bits with 1, 2 and 3 threads. Every parallel loop of the packing runs over
/// grains (thinning, bond-sphere repair, metrics), bonds (sphere pairs) or z-slices
/// (interfaces), with one item per task at least: a sample with ≥ 4 × 3 of each splits each
/// loop into ≥ 4 tasks for 2 and 3 threads.
#[test]
fn identical_packing_for_one_two_and_three_threads() {
    // 64³ voxels of 10 µm with 40 µm grains: dozens of grains and bonds.
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [64, 64, 64];
    sp.mean_grain_radius_um = 40.0;
    let micro = generate_microstructure(&sp.check().unwrap(), &NoProgress).unwrap();
    let params = PackingParams::default();
    let in_pool = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| pack(&micro, &params))
    };
    let a = in_pool(1);
    assert!(
        a.packing.clumps.len() >= 12
            && a.packing.bonds.len() >= 12
            && micro.labels.data.dim().0 >= 12,
        "{} clumps, {} bonds",
        a.packing.clumps.len(),
        a.packing.bonds.len()
    );
    eprintln!(
        "{} clumps, {} bonds, {} spheres",
        a.packing.clumps.len(),
        a.packing.bonds.len(),
        a.packing.spheres.len()
    );
    for threads in [2, 3] {
        let b = in_pool(threads);
        // Debug formatting of floats round-trips exactly: equal strings = equal bits.
        assert_eq!(
            format!("{:?}", a.packing),
            format!("{:?}", b.packing),
            "{threads} threads"
        );
        let mut ra = a.report.clone();
        let mut rb = b.report.clone();
        (ra.runtime_s, rb.runtime_s) = (0.0, 0.0);
        (ra.timings_s, rb.timings_s) = (Default::default(), Default::default());
        assert_eq!(format!("{ra:?}"), format!("{rb:?}"), "{threads} threads");
    }
}

/// Spheres per grain over a (R_min × D) grid; `table[r][d][grain]`.
fn counts_grid(
    micro: &Microstructure,
    rule: DeletionRule,
    connect: ConnectMode,
) -> Vec<Vec<Vec<usize>>> {
    let mut table = Vec::new();
    for r_min in [1.0, 2.0, 4.0] {
        let mut row = Vec::new();
        for d in [0.0, 0.3, 0.5, 0.7, 0.9, 1.0] {
            let p = PackingParams {
                deletion_rate: d,
                r_min_vox: r_min,
                rule,
                connect,
                keep_bonds: false, // bond re-insertion is a separate, reported addition
                compute_metrics: false,
                ..PackingParams::default()
            };
            row.push(
                pack(micro, &p)
                    .report
                    .grains
                    .iter()
                    .map(|g| g.spheres)
                    .collect(),
            );
        }
        table.push(row);
    }
    table
}

fn assert_monotone(table: &[Vec<Vec<usize>>], what: &str) {
    for (ri, row) in table.iter().enumerate() {
        for (di, counts) in row.iter().enumerate() {
            for (g, &n) in counts.iter().enumerate() {
                if di > 0 {
                    assert!(
                        n <= row[di - 1][g],
                        "{what}: grain {g}: more spheres at larger D"
                    );
                }
                if ri > 0 {
                    assert!(
                        n <= table[ri - 1][di][g],
                        "{what}: grain {g}: more spheres at larger R_min"
                    );
                }
            }
        }
    }
    let total = |v: &Vec<usize>| v.iter().sum::<usize>();
    assert!(
        total(&table[0][5]) < total(&table[0][0]),
        "{what}: D must delete something"
    );
    assert!(
        total(&table[2][0]) < total(&table[0][0]),
        "{what}: R_min must delete something"
    );
}

#[test]
fn larger_d_or_r_min_never_gives_more_spheres() {
    // Per grain, over D ∈ {0, .3, .5, .7, .9, 1} × R_min ∈ {1, 2, 4}: the nested rule with
    // detached parts dropped (exactly nested sets), and the coverage rule before any
    // connectivity repair (its kept count is ⌈(1 − D)·n(R_min)⌉).
    let micro = sample(Preset::Rg, 48);
    assert_monotone(
        &counts_grid(&micro, DeletionRule::Nested, ConnectMode::DropDetached),
        "nested",
    );
    assert_monotone(
        &counts_grid(&micro, DeletionRule::Coverage, ConnectMode::Off),
        "coverage",
    );
}

#[test]
fn union_never_leaves_its_grain_by_more_than_one_voxel() {
    let micro = sample(Preset::Df, 48);
    let out = pack(
        &micro,
        &PackingParams {
            deletion_rate: 0.3,
            r_min_vox: 1.0,
            ..PackingParams::default()
        },
    );
    let labels = &micro.labels;
    let vox = labels.voxel_size_m[0];
    let (nz, ny, nx) = labels.data.dim();
    for s in &out.packing.spheres {
        // Every voxel centre strictly inside the sphere must be within one voxel (26-neighbourhood)
        // of a voxel of the sphere's own grain.
        let c = [
            s.center_m[0] / vox,
            s.center_m[1] / vox,
            s.center_m[2] / vox,
        ];
        let r = s.radius_m / vox;
        let lo = |a: usize| (c[a] - r).floor().max(0.0) as usize;
        for k in lo(2)..((c[2] + r).ceil() as usize).min(nz) {
            for j in lo(1)..((c[1] + r).ceil() as usize).min(ny) {
                for i in lo(0)..((c[0] + r).ceil() as usize).min(nx) {
                    let q = [i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5];
                    let d2: f64 = (0..3).map(|a| (q[a] - c[a]).powi(2)).sum();
                    if d2 >= r * r {
                        continue;
                    }
                    let mut near = false;
                    for dk in -1i64..=1 {
                        for dj in -1i64..=1 {
                            for di in -1i64..=1 {
                                let (kk, jj, ii) = (k as i64 + dk, j as i64 + dj, i as i64 + di);
                                if kk >= 0
                                    && jj >= 0
                                    && ii >= 0
                                    && (kk as usize) < nz
                                    && (jj as usize) < ny
                                    && (ii as usize) < nx
                                {
                                    near |= labels.data[[kk as usize, jj as usize, ii as usize]]
                                        == s.clump;
                                }
                            }
                        }
                    }
                    assert!(
                        near,
                        "sphere {s:?} reaches voxel {:?} far from its grain",
                        (k, j, i)
                    );
                }
            }
        }
    }
    // On the label grid the union is inside the grain exactly (r = EDT), so Δ = missed only.
    let r = &out.report;
    assert_eq!(r.symmetric_difference_error, r.volume_error);
}

#[test]
fn default_packing_meets_accuracy_goals_on_synthetic_rg() {
    // Goals of the issue at the documented default: volume error ≤ 5 %, bond coverage ≥ 98 %.
    let micro = sample(Preset::Rg, 64);
    let out = pack(&micro, &PackingParams::default());
    let r = &out.report;
    assert_eq!(r.bond_count, micro.bonds.len());
    assert!(r.bond_coverage >= 0.98, "coverage {}", r.bond_coverage);
    let ve = r.volume_error.unwrap();
    assert!(ve <= 0.05, "volume error {ve}");
    assert!(
        r.disconnected_grains.is_empty(),
        "{:?}",
        r.disconnected_grains
    );
    // Clumps carry the voxel mass of their grain: total = 917 × ice voxels × δ³.
    let ice = micro.labels.data.iter().filter(|&&l| l > 0).count() as f64;
    let m: f64 = out.packing.clumps.iter().map(|c| c.mass_kg).sum();
    let expect = 917.0 * ice * 1e-15;
    assert!((m - expect).abs() < 1e-9 * expect);
}

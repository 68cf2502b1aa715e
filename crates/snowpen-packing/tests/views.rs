//! `run_view` on borrowed labels of any memory layout gives the bits of `run` on the owned grid,
//! with and without fragments to merge (the relabelled grid is then the stage's own).

use ndarray::{s, Array3, ShapeBuilder};
use snowpen_core::{NoProgress, VolumeView};
use snowpen_packing::rigid::grain_props_from_labels;
use snowpen_packing::{run, run_view, PackingInput, PackingOutput, PackingParams};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};

/// The packing and the report without its wall times, as text: Debug formatting of floats
/// round-trips exactly, so equal strings are equal bits.
fn fingerprint(out: &PackingOutput) -> String {
    let mut report = out.report.clone();
    report.timings_s = Default::default();
    report.runtime_s = 0.0;
    format!("{:?}\n{:?}", out.packing, report)
}

#[test]
fn views_in_c_fortran_reversed_and_strided_layouts_give_the_owned_grid_s_packing() {
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [40, 36, 44];
    sp.mean_grain_radius_um = 40.0;
    let micro = generate_microstructure(&sp.check().unwrap(), &NoProgress).unwrap();
    let labels = &micro.labels;
    let grains = grain_props_from_labels(labels).unwrap();
    let data = &labels.data;
    let (nz, ny, nx) = data.dim();
    let mut fortran = Array3::<u32>::zeros((nz, ny, nx).f());
    fortran.assign(data);
    let flipped = data.slice(s![..;-1, .., ..]).to_owned();
    let mut doubled = Array3::<u32>::zeros((nz, 2 * ny, nx));
    doubled.slice_mut(s![.., ..;2, ..]).assign(data);
    // No fragment rule, and a threshold that merges the smaller grains into their neighbours.
    for min_grain_volume_vox in [0.0, 300.0] {
        let params = PackingParams {
            min_grain_volume_vox: Some(min_grain_volume_vox),
            ..PackingParams::default()
        }
        .check()
        .unwrap();
        let input = PackingInput {
            labels,
            grains: &grains,
            bonds: &micro.bonds,
        };
        let owned = run(&input, &params, &NoProgress).unwrap();
        let merged = owned.report.fragments.merged.len();
        assert!(
            owned.packing.clumps.len() >= 10
                && owned.packing.bonds.len() >= 10
                && (merged > 0) == (min_grain_volume_vox > 0.0),
            "{} clumps, {} bonds, {merged} merged",
            owned.packing.clumps.len(),
            owned.packing.bonds.len()
        );
        let reference = fingerprint(&owned);
        let views = [
            ("C order", data.view()),
            ("Fortran order", fortran.view()),
            ("negative z stride", flipped.slice(s![..;-1, .., ..])),
            ("y stride 2", doubled.slice(s![.., ..;2, ..])),
        ];
        for (name, view) in views {
            assert_eq!(view, data.view(), "{name}: same logical contents");
            let v = VolumeView::with_geometry(view, labels.voxel_size_m, labels.origin_m).unwrap();
            let out = run_view(&v, &grains, &micro.bonds, &params, &NoProgress).unwrap();
            assert!(
                fingerprint(&out) == reference,
                "{name}, threshold {min_grain_volume_vox}: packing differs"
            );
        }
    }
}

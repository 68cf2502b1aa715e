//! `run_view` on borrowed phases of any memory layout gives the bits of `run` on the owned grid.

use ndarray::{s, Array3, ShapeBuilder};
use snowpen_core::{NoProgress, Volume, VolumeView};
use snowpen_grains::{GrainsOutput, GrainsParams};
use snowpen_synth::{generate_microstructure, Preset, SynthParams};

/// Everything the stage outputs, as text: Debug formatting of floats round-trips exactly, so
/// equal strings are equal bits.
fn fingerprint(out: &GrainsOutput) -> String {
    format!(
        "{:?}\n{:?}\n{:?}\n{:?}",
        out.labels, out.grains, out.bonds, out.summary
    )
}

#[test]
fn views_in_c_fortran_reversed_and_strided_layouts_give_the_owned_grid_s_output() {
    let mut sp = SynthParams::preset(Preset::Rg);
    sp.shape_zyx_vox = [40, 36, 44];
    sp.mean_grain_radius_um = 40.0;
    let micro = generate_microstructure(&sp.check().unwrap(), &NoProgress).unwrap();
    let phases: &Volume<u8> = &micro.ice;
    let params = GrainsParams::default().check().unwrap();
    let owned = snowpen_grains::run(phases, &params, &NoProgress).unwrap();
    assert!(
        owned.summary.grains >= 10 && owned.summary.bonds >= 10,
        "{:?}",
        owned.summary
    );
    let reference = fingerprint(&owned);

    let data = &phases.data;
    let (nz, ny, nx) = data.dim();
    let mut fortran = Array3::<u8>::zeros((nz, ny, nx).f());
    fortran.assign(data);
    let flipped = data.slice(s![.., ..;-1, ..]).to_owned();
    let mut doubled = Array3::<u8>::zeros((nz, ny, 2 * nx));
    doubled.slice_mut(s![.., .., ..;2]).assign(data);
    let views = [
        ("C order", data.view()),
        ("Fortran order", fortran.view()),
        ("negative y stride", flipped.slice(s![.., ..;-1, ..])),
        ("x stride 2", doubled.slice(s![.., .., ..;2])),
    ];
    for (name, view) in views {
        assert_eq!(view, data.view(), "{name}: same logical contents");
        let v = VolumeView::with_geometry(view, phases.voxel_size_m, phases.origin_m).unwrap();
        let out = snowpen_grains::run_view(&v, &params, &NoProgress).unwrap();
        assert!(fingerprint(&out) == reference, "{name}: output differs");
    }
}

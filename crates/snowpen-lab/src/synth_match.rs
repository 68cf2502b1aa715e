//! Synthetic samples matched to a µCT layer (issue #22 item 3): a layer's density, SSA and
//! structure thickness → a snow-type preset and `snowpen_synth` parameters, and the same three
//! quantities measured on the generated microstructure.
//!
//! - **Preset** ([`choose_preset`]): SSA ≥ 25 m² kg⁻¹ → DF (small, branched fragments);
//!   SSA < 16 m² kg⁻¹ → FC (large faceted grains); otherwise RG. The thresholds split the pit's
//!   SSA range (9.6–27 m² kg⁻¹) where its morphometry changes (docs/validation-snowex.md).
//! - **Density** is the generator's own parameter (it stops at the ice voxel count).
//! - **Grain radius**: spheres of radius r have SSA = 3 / (ρ_ice r); the generator's grains are
//!   sintered, overlapping, non-spherical bodies, so its mean equivalent radius is
//!   r = k · 3 / (ρ_ice SSA) with a shape factor k ([`shape_factor`]) that depends on the
//!   preset, the ice fraction and the radius in voxels, fitted to SSA measured on generated
//!   volumes with the project's SSA estimator (Crofton area of the ice surface,
//!   `snowpen_core::voxel::boundary_area_m2`) by `synth_match calibrate`.
//! - The **thickness** is not fitted: it follows from the shape and the radius, and is measured
//!   ([`crate::thickness`]) to be compared with CTAn's St.Th distribution.

use ndarray::Array3;
use snowpen_core::voxel::boundary_area_m2;
use snowpen_core::ICE_DENSITY_KG_M3;
use snowpen_synth::{Microstructure, Preset, SynthParams};

use crate::thickness::{local_thickness_vox, thickness_stats, ThicknessStats};

/// What a µCT layer asks of a synthetic sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerTarget {
    /// Snow density [kg m⁻³].
    pub density_kg_m3: f64,
    /// Specific surface area [m² kg⁻¹].
    pub ssa_m2_per_kg: f64,
}

/// SSA at or above which a layer is matched with DF [m² kg⁻¹].
pub const DF_MIN_SSA_M2_PER_KG: f64 = 25.0;
/// SSA below which a layer is matched with FC [m² kg⁻¹].
pub const FC_MAX_SSA_M2_PER_KG: f64 = 16.0;

/// The preset of a layer (rule in the module docs).
pub fn choose_preset(target: &LayerTarget) -> Preset {
    if target.ssa_m2_per_kg >= DF_MIN_SSA_M2_PER_KG {
        Preset::Df
    } else if target.ssa_m2_per_kg < FC_MAX_SSA_M2_PER_KG {
        Preset::Fc
    } else {
        Preset::Rg
    }
}

/// Radius [m] of the spheres with this SSA [m² kg⁻¹]: 3 / (ρ_ice · SSA).
pub fn sphere_radius_m(ssa_m2_per_kg: f64) -> f64 {
    3.0 / (ICE_DENSITY_KG_M3 * ssa_m2_per_kg)
}

/// Coefficients `(a, b, c)` of the measured ratio g = SSA_measured / (3 / (ρ_ice r)) of a
/// preset's samples generated with mean radius r: g = a + b φ + c / r_vox (φ ice fraction,
/// r_vox = r / voxel). Least squares over densities 150–450 kg m⁻³, sphere radii of SSA 12, 18 and 26 m² kg⁻¹ and seeds 1–3, 128³ at
/// 20.59 µm: `cargo run --release -p snowpen-lab --example synth_match -- calibrate` (table and
/// residuals in docs/validation-snowex.md).
pub fn ssa_ratio_coefficients(preset: Preset) -> [f64; 3] {
    match preset {
        Preset::Rg => [0.8485, -0.2383, -0.5155],
        Preset::Df => [0.9902, -0.1969, -0.5439],
        Preset::Fc => [1.1569, -0.2963, -0.5891],
    }
}

/// Shape factor k: the mean equivalent radius that gives SSA `ssa_m2_per_kg` at ice fraction
/// `ice_fraction` with voxel `voxel_m` [m] is k × [`sphere_radius_m`]. It solves
/// k = g(φ, k r_s / voxel) ([`ssa_ratio_coefficients`]) by fixed-point iteration (the
/// resolution term changes k by < 1 % per iteration at the pit's radii).
pub fn shape_factor(preset: Preset, ice_fraction: f64, ssa_m2_per_kg: f64, voxel_m: f64) -> f64 {
    let [a, b, c] = ssa_ratio_coefficients(preset);
    let rs_vox = sphere_radius_m(ssa_m2_per_kg) / voxel_m;
    let mut k = a + b * ice_fraction;
    for _ in 0..50 {
        k = a + b * ice_fraction + c / (k * rs_vox);
    }
    k
}

/// Generator parameters matched to `target`: the preset of [`choose_preset`] (unless `preset`
/// is given), the target density, the radius k · 3 / (ρ_ice SSA), the preset's other defaults,
/// `shape_zyx_vox`, `voxel_size_um` and `seed`. Errors when the target is not finite and
/// positive; the generator's own checks (radius against box, density range) apply after.
pub fn matched_params(
    target: &LayerTarget,
    preset: Option<Preset>,
    shape_zyx_vox: [usize; 3],
    voxel_size_um: f64,
    seed: u64,
) -> Result<SynthParams, String> {
    if !(target.density_kg_m3.is_finite() && target.density_kg_m3 > 0.0) {
        return Err(format!(
            "target density must be a finite value > 0 kg/m³, got {}",
            target.density_kg_m3
        ));
    }
    if !(target.ssa_m2_per_kg.is_finite() && target.ssa_m2_per_kg > 0.0) {
        return Err(format!(
            "target SSA must be a finite value > 0 m²/kg, got {}",
            target.ssa_m2_per_kg
        ));
    }
    let preset = preset.unwrap_or_else(|| choose_preset(target));
    let mut p = SynthParams::preset(preset);
    p.shape_zyx_vox = shape_zyx_vox;
    p.voxel_size_um = voxel_size_um;
    p.density_kg_m3 = target.density_kg_m3;
    let k = shape_factor(
        preset,
        target.density_kg_m3 / ICE_DENSITY_KG_M3,
        target.ssa_m2_per_kg,
        voxel_size_um * 1e-6,
    );
    p.mean_grain_radius_um = k * sphere_radius_m(target.ssa_m2_per_kg) * 1e6;
    p.seed = seed;
    Ok(p)
}

/// Density, SSA and thickness measured on a generated microstructure.
#[derive(Debug, Clone, PartialEq)]
pub struct Achieved {
    /// Ice fraction × 917 [kg m⁻³].
    pub density_kg_m3: f64,
    /// Crofton area of the ice surface inside the box / ice mass [m² kg⁻¹].
    pub ssa_m2_per_kg: f64,
    /// Local-thickness statistics (interior voxels, see [`measure`]).
    pub thickness: ThicknessStats,
}

/// Density and SSA of an ice mask with voxel edge `voxel_m` [m] (SSA 0 without ice).
pub fn density_ssa(ice: &Array3<bool>, voxel_m: f64) -> (f64, f64) {
    let n_ice = ice.iter().filter(|&&b| b).count() as f64;
    let rho = n_ice / ice.len() as f64 * ICE_DENSITY_KG_M3;
    let ssa = if n_ice > 0.0 {
        boundary_area_m2(ice.view(), voxel_m) / (n_ice * voxel_m.powi(3) * ICE_DENSITY_KG_M3)
    } else {
        0.0
    };
    (rho, ssa)
}

/// Measures `micro` (voxel edge `voxel_m` [m]): density, SSA and the local thickness over ice
/// voxels at least `margin_vox` from every face, binned on `edges_m` [m].
pub fn measure(
    micro: &Microstructure,
    voxel_m: f64,
    margin_vox: usize,
    edges_m: &[f64],
) -> Result<Achieved, String> {
    let ice = micro.ice.data.mapv(|v| v > 0);
    let (density_kg_m3, ssa_m2_per_kg) = density_ssa(&ice, voxel_m);
    let t = local_thickness_vox(ice.view());
    let thickness = thickness_stats(t.view(), voxel_m, margin_vox, edges_m)?;
    Ok(Achieved {
        density_kg_m3,
        ssa_m2_per_kg,
        thickness,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use snowpen_core::NoProgress;
    use snowpen_synth::generate_microstructure;

    const VOXEL_UM: f64 = 20.591385;

    /// Density, SSA and the density of the largest body's volume in the box [kg m⁻³].
    fn generated(p: &SynthParams) -> (f64, f64, f64) {
        let micro = generate_microstructure(&p.check().unwrap(), &NoProgress).unwrap();
        let (d, s) = density_ssa(&micro.ice.data.mapv(|v| v > 0), p.voxel_size_um * 1e-6);
        let r_max = micro
            .grains
            .iter()
            .map(|g| g.nominal_equivalent_radius_m)
            .fold(0.0, f64::max);
        let box_m3 = 64f64.powi(3) * (p.voxel_size_um * 1e-6).powi(3);
        let body = 4.0 / 3.0 * std::f64::consts::PI * r_max.powi(3) / box_m3 * ICE_DENSITY_KG_M3;
        (d, s, body)
    }

    /// Targets of the pit's three kinds of layer, matched on 64³ (the calibration used 128³):
    /// density within 0.5 % for RG and DF (their smoothing re-thresholds to the exact ice voxel
    /// count), and for FC (no smoothing) above the target by less than the largest body; SSA
    /// within 8 % (the fit's largest residual at 128³ is 11 % for FC, 3 % for RG); without the
    /// shape factor RG misses its SSA by more than 20 %.
    #[test]
    fn matched_samples_hit_density_and_ssa() {
        for (rho, ssa, preset, seed) in [
            (250.0, 18.0, Preset::Rg, 4),
            (400.0, 20.0, Preset::Rg, 5),
            (185.0, 13.0, Preset::Fc, 4),
            (185.0, 27.0, Preset::Df, 4),
        ] {
            let t = LayerTarget {
                density_kg_m3: rho,
                ssa_m2_per_kg: ssa,
            };
            assert_eq!(choose_preset(&t), preset);
            let p = matched_params(&t, None, [64; 3], VOXEL_UM, seed).unwrap();
            assert_eq!(p.preset, preset);
            let (d, s, body) = generated(&p);
            if preset == Preset::Fc {
                assert!(
                    d >= rho && d - rho < body,
                    "FC: density {d} for {rho}, body {body}"
                );
            } else {
                assert!(
                    (d - rho).abs() / rho < 0.005,
                    "{preset:?}: density {d} for {rho}"
                );
            }
            assert!(
                (s - ssa).abs() / ssa < 0.08,
                "{preset:?} ρ {rho}: SSA {s} for {ssa} (radius {} µm)",
                p.mean_grain_radius_um
            );
            if preset == Preset::Rg {
                let mut spheres = p.clone();
                spheres.mean_grain_radius_um = sphere_radius_m(ssa) * 1e6;
                let (_, s1, _) = generated(&spheres);
                assert!(
                    (s1 - ssa).abs() / ssa > 0.2,
                    "uncorrected SSA {s1} for {ssa}"
                );
            }
        }
    }

    #[test]
    fn preset_rule_boundaries() {
        let t = |ssa| LayerTarget {
            density_kg_m3: 200.0,
            ssa_m2_per_kg: ssa,
        };
        assert_eq!(choose_preset(&t(25.0)), Preset::Df);
        assert_eq!(choose_preset(&t(24.99)), Preset::Rg);
        assert_eq!(choose_preset(&t(16.0)), Preset::Rg);
        assert_eq!(choose_preset(&t(15.99)), Preset::Fc);
    }

    #[test]
    fn sphere_radius_and_shape_factor() {
        // 3 / (917 × 20) m = 163.6 µm.
        assert!((sphere_radius_m(20.0) - 3.0 / 18340.0).abs() < 1e-15);
        // The fixed point satisfies its equation.
        for preset in Preset::ALL {
            let k = shape_factor(preset, 0.3, 15.0, VOXEL_UM * 1e-6);
            let [a, b, c] = ssa_ratio_coefficients(preset);
            let r_vox = k * sphere_radius_m(15.0) / (VOXEL_UM * 1e-6);
            assert!((k - (a + b * 0.3 + c / r_vox)).abs() < 1e-12, "{preset:?}");
        }
    }

    #[test]
    fn bad_targets_are_refused() {
        for (rho, ssa, what) in [
            (f64::NAN, 20.0, "density"),
            (-1.0, 20.0, "density"),
            (200.0, 0.0, "SSA"),
            (200.0, f64::INFINITY, "SSA"),
        ] {
            let t = LayerTarget {
                density_kg_m3: rho,
                ssa_m2_per_kg: ssa,
            };
            let e = matched_params(&t, None, [64; 3], VOXEL_UM, 1).unwrap_err();
            assert!(e.contains(what), "{e}");
        }
    }
}

//! Plain data types the stages hand to each other.
//!
//! Stage crates produce and consume these; only the driver (`snowpen`) knows how they are stored
//! in the stage cache (NPY for grids, CSV for tables, JSON for metadata). Positions are `[x, y, z]`
//! in metres in the frame of the source volume (see the crate docs).

use serde::{Deserialize, Serialize};

/// One grain of the `grains` artifact, with its rigid-body properties computed from its voxels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrainProps {
    /// Grain label in the label grid (≥ 1; 0 means "not ice").
    pub id: u32,
    /// Number of voxels of the grain.
    pub voxel_count: u64,
    /// Volume [m³] = voxel count × voxel volume.
    pub volume_m3: f64,
    /// Mass [kg] = ρ_ice × volume.
    pub mass_kg: f64,
    /// Centre of mass `[x, y, z]` [m].
    pub center_of_mass_m: [f64; 3],
    /// Inertia tensor about the centre of mass [kg m²], row-major, world axes, including each
    /// voxel's own (cube) inertia.
    pub inertia_kg_m2: [[f64; 3]; 3],
    /// Principal moments of inertia [kg m²], ascending.
    pub principal_moments_kg_m2: [f64; 3],
    /// Principal axes as unit column vectors in world coordinates: `principal_axes[c]` is the axis
    /// of `principal_moments_kg_m2[c]`; the frame is right-handed.
    pub principal_axes: [[f64; 3]; 3],
    /// Radius [m] of the largest ball inscribed in the grain (max of its distance map).
    pub max_inscribed_radius_m: f64,
    /// True if the grain touches the border of the volume (it is cut, its shape incomplete).
    pub touches_boundary: bool,
}

/// An intergranular bond (neck) between two grains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bond {
    /// Smaller grain id of the pair.
    pub a: u32,
    /// Larger grain id of the pair (`a < b`).
    pub b: u32,
    /// Area of the separating surface inside the ice [m²] (unbiased Crofton estimate).
    pub area_m2: f64,
    /// Centroid of the separating surface `[x, y, z]` [m].
    pub centroid_m: [f64; 3],
    /// Unit normal of the separating surface, pointing from grain `a` to grain `b`.
    pub normal: [f64; 3],
    /// Radius [m] of the largest ball that passes through the neck from `a` to `b`.
    pub neck_radius_m: f64,
}

/// Header of the bond table's CSV form (units in the column names).
pub const BONDS_CSV_HEADER: &str =
    "a,b,area_m2,centroid_x_m,centroid_y_m,centroid_z_m,normal_x,normal_y,normal_z,neck_radius_m";

/// The bond table as CSV text: [`BONDS_CSV_HEADER`], then one row per bond with every number
/// in Rust's shortest round-trip form (`{}`), so that the text reads back to the same bits.
/// The one writer of `bonds.csv` (the grains stage, the committed fixtures).
pub fn bonds_csv(bonds: &[Bond]) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(BONDS_CSV_HEADER);
    s.push('\n');
    for b in bonds {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{}",
            b.a,
            b.b,
            b.area_m2,
            b.centroid_m[0],
            b.centroid_m[1],
            b.centroid_m[2],
            b.normal[0],
            b.normal[1],
            b.normal[2],
            b.neck_radius_m
        );
    }
    s
}

/// One sphere of a packing, a member of a clump (grain).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sphere {
    /// Centre `[x, y, z]` [m].
    pub center_m: [f64; 3],
    /// Radius [m].
    pub radius_m: f64,
    /// Id of the clump (grain) it belongs to.
    pub clump: u32,
}

/// A rigid clump: one grain's rigid-body properties, as the DEM needs them.
///
/// Mass and inertia come from the grain's voxels (not from its overlapping spheres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clump {
    /// Clump id (= grain id).
    pub id: u32,
    /// Mass [kg].
    pub mass_kg: f64,
    /// Centre of mass `[x, y, z]` [m].
    pub center_of_mass_m: [f64; 3],
    /// Principal moments of inertia [kg m²].
    pub principal_moments_kg_m2: [f64; 3],
    /// Principal axes as unit column vectors in world coordinates (right-handed).
    pub principal_axes: [[f64; 3]; 3],
}

/// A bond of the grains stage re-expressed on the spheres of a packing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PackingBond {
    /// Smaller clump id.
    pub a: u32,
    /// Larger clump id.
    pub b: u32,
    /// Bond area [m²] (from the grains stage); the bond holds σ·A in total.
    pub area_m2: f64,
    /// Sphere index pairs `(i in a, j in b)` across the bond that touch or lie within the
    /// detection tolerance at t = 0. N = its length; each carries strength σ·A/N.
    pub sphere_pairs: Vec<(u32, u32)>,
}

/// The `packing` artifact: spheres, clumps and bonds ready for the DEM scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Packing {
    /// All spheres, grouped by clump.
    pub spheres: Vec<Sphere>,
    /// One entry per clump.
    pub clumps: Vec<Clump>,
    /// Bonds with at least one sphere pair.
    pub bonds: Vec<PackingBond>,
    /// Bonds `(a, b)` of the grains stage that got no sphere pair (a modelling error to report).
    pub lost_bonds: Vec<(u32, u32)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every number of `bonds_csv` parses back to the same bits, under the header.
    #[test]
    fn bonds_csv_reads_back_bit_for_bit() {
        let bonds = vec![
            Bond {
                a: 1,
                b: 7,
                area_m2: 1.234_567_890_123e-10,
                centroid_m: [1e-3 / 3.0, 2.5e-4, 0.0],
                normal: [0.6, -0.8, 1e-300],
                neck_radius_m: 7.0e-6,
            },
            Bond {
                a: 2,
                b: 3,
                area_m2: f64::MIN_POSITIVE,
                centroid_m: [-1.0, 1e20, 5e-324],
                normal: [0.0, 0.0, -1.0],
                neck_radius_m: 0.1 + 0.2,
            },
        ];
        let text = bonds_csv(&bonds);
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(BONDS_CSV_HEADER));
        for (line, b) in lines.zip(&bonds) {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f.len(), 10, "{line}");
            assert_eq!(f[0].parse::<u32>().unwrap(), b.a);
            assert_eq!(f[1].parse::<u32>().unwrap(), b.b);
            let want = [
                b.area_m2,
                b.centroid_m[0],
                b.centroid_m[1],
                b.centroid_m[2],
                b.normal[0],
                b.normal[1],
                b.normal[2],
                b.neck_radius_m,
            ];
            for (s, w) in f[2..].iter().zip(want) {
                assert_eq!(s.parse::<f64>().unwrap().to_bits(), w.to_bits(), "{s}");
            }
        }
        assert_eq!(text.lines().count(), 3);
    }
}

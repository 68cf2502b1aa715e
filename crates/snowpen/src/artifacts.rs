//! The artifacts the stages hand to each other through the cache, each read and written in one
//! place: the file names, the storage form (grids as `.npy` + geometry JSON via [`store`], tables
//! as CSV, records as JSON) and the checks on reading.
//!
//! | artifact        | written by        | files                                          |
//! |-----------------|-------------------|------------------------------------------------|
//! | grey volume     | import, synth     | `volume.npy` (u8, u16 or f32) + `volume.json`  |
//! | synth truth     | synth             | `truth_phases.npy`, `truth_labels.npy`, `truth_bonds.json` |
//! | phases          | segment           | `phases.npy` (u8) + `phases.json`              |
//! | grain labels    | grains            | `grains.npy` (u32) + `grains.json`             |
//! | grain table     | grains            | `grain_props.json`                             |
//! | bond table      | grains            | `bonds.json` (exact) and `bonds.csv` (for people, [`snowpen_core::bonds_csv`]) |
//! | packing         | packing, penetrate| the directory form of `snowpen_packing::io`    |
//! | force curve     | dem               | `probe_force_binned.csv` (`distance_mm,force_N`) |
//! | stage report    | every stage       | JSON without wall-clock fields ([`store::write_report`]) |

use crate::store;
use anyhow::{bail, Context, Result};
use ndarray_npy::{ReadableElement, WritableElement};
use snowpen_core::{Bond, GrainProps, Packing, Volume};
use snowpen_volume::AnyVolume;
use std::path::Path;

/// A voxel type a grid artifact may hold, with its numpy dtype name.
pub trait GridElement: ReadableElement + WritableElement {
    /// numpy dtype name stored in the geometry sidecar.
    const DTYPE: &'static str;
}

impl GridElement for u8 {
    const DTYPE: &'static str = "uint8";
}
impl GridElement for u16 {
    const DTYPE: &'static str = "uint16";
}
impl GridElement for u32 {
    const DTYPE: &'static str = "uint32";
}
impl GridElement for f32 {
    const DTYPE: &'static str = "float32";
}

/// Writes the grid `dir/<name>.npy` with its geometry, the dtype named by its element type.
pub fn write_grid<T: GridElement>(dir: &Path, name: &str, v: &Volume<T>) -> Result<()> {
    store::write_grid(dir, name, v, T::DTYPE)
}

/// Reads the grid `dir/<name>.npy`; its stored dtype must be `T`'s.
pub fn read_grid<T: GridElement>(dir: &Path, name: &str) -> Result<Volume<T>> {
    store::read_grid(dir, name, T::DTYPE)
}

/// Grey volume (`volume.npy`): the source of the chain, from `import` or `synth`.
pub mod volume {
    use super::*;

    /// Base name of the grid.
    pub const NAME: &str = "volume";

    /// Writes the grey volume of any voxel type.
    pub fn write<T: GridElement>(dir: &Path, v: &Volume<T>) -> Result<()> {
        write_grid(dir, NAME, v)
    }

    /// Writes an imported volume (its voxel type as read).
    pub fn write_any(dir: &Path, v: &AnyVolume) -> Result<()> {
        match v {
            AnyVolume::U8(v) => write(dir, v),
            AnyVolume::U16(v) => write(dir, v),
            AnyVolume::F32(v) => write(dir, v),
        }
    }

    /// Reads the grey volume in the voxel type it was stored with (u8, u16 or f32).
    pub fn read(dir: &Path) -> Result<AnyVolume> {
        let meta = store::read_grid_meta(dir, NAME)?;
        Ok(match meta.dtype.as_str() {
            "uint8" => AnyVolume::U8(read_grid(dir, NAME)?),
            "uint16" => AnyVolume::U16(read_grid(dir, NAME)?),
            "float32" => AnyVolume::F32(read_grid(dir, NAME)?),
            other => bail!(
                "{}: volume dtype {other} is not a grey volume (uint8, uint16 or float32)",
                dir.display()
            ),
        })
    }
}

/// The synth stage's ground truth: phases, grain labels and bonds of the generated sample.
pub mod truth {
    use super::*;

    /// Writes `truth_phases`, `truth_labels` and `truth_bonds.json`.
    pub fn write(
        dir: &Path,
        phases: &Volume<u8>,
        labels: &Volume<u32>,
        bonds: &[Bond],
    ) -> Result<()> {
        write_grid(dir, "truth_phases", phases)?;
        write_grid(dir, "truth_labels", labels)?;
        store::write_json(&dir.join("truth_bonds.json"), bonds)
    }
}

/// Phases (`phases.npy`, u8: 0 pore, 1 ice, 2 bubble), from `segment`.
pub mod phases {
    use super::*;

    /// Base name of the grid.
    pub const NAME: &str = "phases";

    /// Writes the phase grid.
    pub fn write(dir: &Path, v: &Volume<u8>) -> Result<()> {
        write_grid(dir, NAME, v)
    }

    /// Reads the phase grid.
    pub fn read(dir: &Path) -> Result<Volume<u8>> {
        read_grid(dir, NAME)
    }
}

/// Grain labels (`grains.npy`, u32, 0 = not ice), grain table and bond table, from `grains`.
pub mod grains {
    use super::*;

    /// Base name of the label grid.
    pub const LABELS: &str = "grains";
    /// The grain table (`Vec<GrainProps>`, JSON).
    pub const GRAIN_PROPS: &str = "grain_props.json";
    /// The bond table (`Vec<Bond>`, JSON, exact).
    pub const BONDS_JSON: &str = "bonds.json";
    /// The bond table as CSV (the same numbers, for people).
    pub const BONDS_CSV: &str = "bonds.csv";

    /// Writes the labels, the grain table and the bond table (JSON and CSV).
    pub fn write(
        dir: &Path,
        labels: &Volume<u32>,
        grains: &[GrainProps],
        bonds: &[Bond],
    ) -> Result<()> {
        write_grid(dir, LABELS, labels)?;
        store::write_json(&dir.join(GRAIN_PROPS), grains)?;
        store::write_json(&dir.join(BONDS_JSON), bonds)?;
        let csv = dir.join(BONDS_CSV);
        std::fs::write(&csv, snowpen_core::bonds_csv(bonds))
            .with_context(|| format!("cannot write {}", csv.display()))
    }

    /// Reads the grain labels.
    pub fn read_labels(dir: &Path) -> Result<Volume<u32>> {
        read_grid(dir, LABELS)
    }

    /// Reads the grain table.
    pub fn read_grain_props(dir: &Path) -> Result<Vec<GrainProps>> {
        store::read_json(&dir.join(GRAIN_PROPS))
    }

    /// Reads the bond table.
    pub fn read_bonds(dir: &Path) -> Result<Vec<Bond>> {
        store::read_json(&dir.join(BONDS_JSON))
    }
}

/// The packing (spheres, clumps, bond pairs), in the directory form of `snowpen_packing::io`.
pub mod packing {
    use super::*;

    /// Writes the packing (exact round trip).
    pub fn write(dir: &Path, p: &Packing) -> Result<()> {
        snowpen_packing::write_packing(dir, p)?;
        Ok(())
    }

    /// Reads the packing stored by the packing stage (or by `penetrate`'s external import).
    pub fn read(dir: &Path) -> Result<Packing> {
        snowpen_packing::read_packing(dir)
            .with_context(|| format!("cannot read the packing in {}", dir.display()))
    }
}

/// The dem stage's binned force curve (`distance_mm,force_N`), read by `post`.
pub mod force_curve {
    use super::*;
    use snowpen_smp::Profile;

    /// File name.
    pub const FILE: &str = snowpen_penetration::run::files::FORCE_BINNED;

    /// Reads the curve as a profile named `name`.
    pub fn read(dir: &Path, name: &str) -> Result<Profile> {
        let path = dir.join(FILE);
        let loaded =
            Profile::from_csv(&path).with_context(|| format!("cannot read {}", path.display()))?;
        Ok(Profile::from_samples(
            name,
            loaded.distance_mm,
            loaded.force_n,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// The grey volume keeps its voxel type through a write and a read; a grid of another
    /// artifact is refused with the dtype named.
    #[test]
    fn grey_volume_round_trips_in_its_own_type() {
        let dir = tempfile::tempdir().unwrap();
        let data = Array3::from_shape_fn((2, 3, 4), |(k, j, i)| (k * 12 + j * 4 + i) as f32 * 0.5);
        let v = Volume::with_geometry(data, [1e-5; 3], [0.0; 3]).unwrap();
        volume::write(dir.path(), &v).unwrap();
        match volume::read(dir.path()).unwrap() {
            AnyVolume::F32(back) => assert_eq!(back, v),
            other => panic!("read back as {:?}", other.sample_type()),
        }
        let labels =
            Volume::with_geometry(Array3::<u32>::zeros((2, 2, 2)), [1e-5; 3], [0.0; 3]).unwrap();
        write_grid(dir.path(), volume::NAME, &labels).unwrap();
        let e = volume::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("uint32"), "{e}");
    }
}

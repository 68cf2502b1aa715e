//! How artifacts are stored in a stage directory: grids as `.npy` (little-endian, C order) with a
//! JSON geometry sidecar, tables as CSV with a header, metadata as JSON.

use anyhow::{bail, Context, Result};
use ndarray::Array3;
use ndarray_npy::{ReadableElement, WritableElement};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use snowpen_core::Volume;
use std::path::Path;

/// The geometry sidecar `<name>.json` of a stored grid `<name>.npy`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridMeta {
    /// Shape `(z, y, x)`.
    pub shape_zyx: [usize; 3],
    /// Voxel edges `[δx, δy, δz]` [m].
    pub voxel_size_m: [f64; 3],
    /// Corner of voxel (0, 0, 0) `[x, y, z]` [m].
    pub origin_m: [f64; 3],
    /// numpy dtype name (`uint8`, `uint16`, `uint32`, `float32`).
    pub dtype: String,
}

/// Writes `dir/<name>.npy` and its geometry `dir/<name>.json`.
pub fn write_grid<T: WritableElement>(
    dir: &Path,
    name: &str,
    v: &Volume<T>,
    dtype: &str,
) -> Result<()> {
    let npy = dir.join(format!("{name}.npy"));
    ndarray_npy::write_npy(&npy, &v.data)
        .with_context(|| format!("cannot write {}", npy.display()))?;
    let meta = GridMeta {
        shape_zyx: v.shape(),
        voxel_size_m: v.voxel_size_m,
        origin_m: v.origin_m,
        dtype: dtype.to_string(),
    };
    write_json(&dir.join(format!("{name}.json")), &meta)
}

/// Reads the geometry sidecar of a stored grid.
pub fn read_grid_meta(dir: &Path, name: &str) -> Result<GridMeta> {
    read_json(&dir.join(format!("{name}.json")))
}

/// Reads `dir/<name>.npy` with its geometry; the dtype must be `dtype`.
pub fn read_grid<T: ReadableElement>(dir: &Path, name: &str, dtype: &str) -> Result<Volume<T>> {
    let meta = read_grid_meta(dir, name)?;
    if meta.dtype != dtype {
        bail!(
            "{}: grid `{name}` holds {}, expected {dtype}",
            dir.display(),
            meta.dtype
        );
    }
    let npy = dir.join(format!("{name}.npy"));
    let data: Array3<T> = ndarray_npy::read_npy(&npy)
        .with_context(|| format!("cannot read {} as 3-D {dtype}", npy.display()))?;
    let s = data.shape();
    if [s[0], s[1], s[2]] != meta.shape_zyx {
        bail!(
            "{}: shape {:?} differs from its sidecar's {:?}",
            npy.display(),
            s,
            meta.shape_zyx
        );
    }
    Volume::with_geometry(data, meta.voxel_size_m, meta.origin_m)
        .with_context(|| format!("{}: bad geometry", npy.display()))
}

/// Writes pretty JSON.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// Writes a stage report as JSON without its wall-clock fields (`runtime_s`, `elapsed_s`,
/// `wall_time_s`, `timings_s`, at any depth), so that a report is a deterministic artifact like the others
/// (the manifest keeps the wall time). Returns the value written.
pub fn write_report<T: Serialize + ?Sized>(path: &Path, report: &T) -> Result<serde_json::Value> {
    let v = report_value(report)?;
    write_json(path, &v)?;
    Ok(v)
}

/// A stage report as the JSON value [`write_report`] writes (wall-clock fields removed).
pub fn report_value<T: Serialize + ?Sized>(report: &T) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(report)?;
    strip_timings(&mut v);
    Ok(v)
}

/// Keys holding wall-clock measurements.
fn is_timing_key(k: &str) -> bool {
    [
        "runtime_s",
        "elapsed_s",
        "wall_time_s",
        "timings_s",
        "wall_s",
    ]
    .iter()
    .any(|t| k.ends_with(t))
}

fn strip_timings(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !is_timing_key(k));
            m.values_mut().for_each(strip_timings);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip_timings),
        _ => {}
    }
}

/// Reads JSON, naming the file on error.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not the expected JSON", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_round_trip_keeps_bits_and_geometry() {
        let dir = tempfile::tempdir().unwrap();
        let data = Array3::from_shape_fn((3, 4, 5), |(k, j, i)| (k * 100 + j * 10 + i) as u16);
        let v = Volume::with_geometry(data, [1e-5, 2e-5, 3e-5], [0.5, 0.25, 0.125]).unwrap();
        write_grid(dir.path(), "volume", &v, "uint16").unwrap();
        let back: Volume<u16> = read_grid(dir.path(), "volume", "uint16").unwrap();
        assert_eq!(back, v);
        let e = read_grid::<u8>(dir.path(), "volume", "uint8")
            .unwrap_err()
            .to_string();
        assert!(e.contains("uint16"), "{e}");
    }
}

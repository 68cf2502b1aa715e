//! HDF5 volumes (cargo feature `hdf5`, system library libhdf5).
//!
//! One 3-D dataset `(z, y, x)` of u8, u16 or f32. The voxel size comes from an attribute of the
//! dataset: `voxel_size_m` (3 × f64, `[δx, δy, δz]` in metres, what [`write_hdf5`] writes) or
//! `element_size_um` (3 × f64 in micrometres in `(z, y, x)` order, the ilastik/Fiji
//! convention). `origin_m` (3 × f64, `[x, y, z]`, corner of the first voxel) is optional.
//! Data is read through raw `Vec` buffers (one allocation, turned into the array without copy).

use std::path::Path;

use ndarray::Array3;

use crate::atomic::temp_sibling;
use crate::error::{Result, VolumeIoError};
use crate::sample::{AnyVolume, Sample};
use crate::{HeaderGeometry, RawImport, Volume};
use snowpen_core::Progress;

/// Name of the dataset [`write_hdf5`] writes.
pub const HDF5_DATASET: &str = "volume";

fn h5err<'a>(path: &'a Path, what: &str) -> impl Fn(hdf5::Error) -> VolumeIoError + 'a {
    let what = what.to_string();
    move |e| VolumeIoError::Hdf5 {
        path: path.to_path_buf(),
        detail: format!("{what}: {e}"),
    }
}

/// All datasets in the file (recursively), as full paths.
fn list_datasets(group: &hdf5::Group, prefix: &str, out: &mut Vec<String>) -> hdf5::Result<()> {
    for name in group.member_names()? {
        let full = format!("{prefix}/{name}");
        if group.dataset(&name).is_ok() {
            out.push(full);
        } else if let Ok(g) = group.group(&name) {
            list_datasets(&g, &full, out)?;
        }
    }
    Ok(())
}

fn read_attr3(ds: &hdf5::Dataset, name: &str, path: &Path) -> Result<Option<[f64; 3]>> {
    let names = ds.attr_names().map_err(h5err(path, "list attributes"))?;
    if !names.iter().any(|n| n == name) {
        return Ok(None);
    }
    let v: Vec<f64> = ds
        .attr(name)
        .and_then(|a| a.read_raw::<f64>())
        .map_err(h5err(path, &format!("read attribute {name}")))?;
    match v.as_slice() {
        [a, b, c] => Ok(Some([*a, *b, *c])),
        _ => Err(VolumeIoError::Header {
            path: path.to_path_buf(),
            detail: format!("attribute {name} has {} values, expected 3", v.len()),
        }),
    }
}

/// Reads one 3-D dataset (`dataset`, or the only 3-D dataset in the file).
pub(crate) fn read_hdf5(
    path: &Path,
    dataset: Option<&str>,
    progress: &dyn Progress,
) -> Result<RawImport> {
    let file = hdf5::File::open(path).map_err(h5err(path, "open"))?;
    let name = match dataset {
        Some(d) => d.to_string(),
        None => {
            let mut all = Vec::new();
            list_datasets(&file, "", &mut all).map_err(h5err(path, "list datasets"))?;
            let three: Vec<&String> = all
                .iter()
                .filter(|n| file.dataset(n).map(|d| d.ndim() == 3).unwrap_or(false))
                .collect();
            match three.as_slice() {
                [one] => one.to_string(),
                [] => {
                    return Err(VolumeIoError::NotThreeD {
                        path: path.to_path_buf(),
                        detail: format!("no 3-D dataset in the file (datasets: {all:?})"),
                    })
                }
                many => {
                    return Err(VolumeIoError::Header {
                        path: path.to_path_buf(),
                        detail: format!(
                            "several 3-D datasets {many:?}: choose one (ReadOptions::hdf5_dataset)"
                        ),
                    })
                }
            }
        }
    };
    let ds = file
        .dataset(&name)
        .map_err(h5err(path, &format!("open dataset {name}")))?;
    let shape = ds.shape();
    if shape.len() != 3 {
        return Err(VolumeIoError::NotThreeD {
            path: path.to_path_buf(),
            detail: format!("dataset {name} has shape {shape:?}"),
        });
    }
    let shape3 = [shape[0], shape[1], shape[2]];
    let elem = ds.dtype().map(|t| t.size() as u64).unwrap_or(1);
    let bytes = shape3
        .iter()
        .try_fold(elem, |a, &b| a.checked_mul(b as u64))
        .unwrap_or(u64::MAX);
    crate::sample::ensure_available(path, bytes)?;
    use hdf5::types::{FloatSize, IntSize, TypeDescriptor};
    let td = ds
        .dtype()
        .and_then(|t| t.to_descriptor())
        .map_err(h5err(path, "read dataset type"))?;
    progress.begin("read HDF5", shape3[0] as u64);
    let volume = match td {
        TypeDescriptor::Unsigned(IntSize::U1) => {
            AnyVolume::U8(read_typed::<u8>(&ds, path, shape3)?)
        }
        TypeDescriptor::Unsigned(IntSize::U2) => {
            AnyVolume::U16(read_typed::<u16>(&ds, path, shape3)?)
        }
        TypeDescriptor::Float(FloatSize::U4) => {
            AnyVolume::F32(read_typed::<f32>(&ds, path, shape3)?)
        }
        other => {
            return Err(VolumeIoError::UnsupportedSampleFormat {
                path: path.to_path_buf(),
                found: format!("HDF5 dataset {name} of type {other:?}"),
            })
        }
    };
    progress.advance(shape3[0] as u64);
    let mut notes = Vec::new();
    let header = if let Some(v) = read_attr3(&ds, "voxel_size_m", path)? {
        Some(("voxel_size_m", v))
    } else if let Some(zyx_um) = read_attr3(&ds, "element_size_um", path)? {
        notes.push("HDF5 attribute element_size_um read as (z, y, x) micrometres (ilastik/Fiji convention)".into());
        Some((
            "element_size_um",
            [zyx_um[2] * 1e-6, zyx_um[1] * 1e-6, zyx_um[0] * 1e-6],
        ))
    } else {
        None
    };
    let origin = read_attr3(&ds, "origin_m", path)?;
    let header = match header {
        Some((field, v)) => {
            if v.iter().any(|x| !x.is_finite() || *x <= 0.0) {
                return Err(VolumeIoError::Header {
                    path: path.to_path_buf(),
                    detail: format!(
                        "attribute {field} = {v:?}: voxel sizes must be finite and > 0"
                    ),
                });
            }
            Some(HeaderGeometry {
                voxel_size_m: v,
                origin_m: origin,
                file: path.to_path_buf(),
                field: format!("{name} attribute {field}"),
            })
        }
        None => None,
    };
    Ok(RawImport {
        volume,
        header,
        imagej: None,
        byte_order: None,
        files: vec![path.to_path_buf()],
        notes,
    })
}

fn read_typed<T: Sample + hdf5::H5Type>(
    ds: &hdf5::Dataset,
    path: &Path,
    shape: [usize; 3],
) -> Result<Volume<T>> {
    let raw: Vec<T> = ds.read_raw::<T>().map_err(h5err(path, "read dataset"))?;
    let data = Array3::from_shape_vec((shape[0], shape[1], shape[2]), raw).map_err(|e| {
        VolumeIoError::Hdf5 {
            path: path.to_path_buf(),
            detail: format!("dataset size does not match its shape: {e}"),
        }
    })?;
    Ok(Volume {
        data,
        voxel_size_m: [1.0; 3],
        origin_m: [0.0; 3],
    })
}

/// Writes `volume` as dataset `volume` of a new HDF5 file `path`, with attributes
/// `voxel_size_m` and `origin_m` (3 × f64, `[x, y, z]` metres), atomically.
pub fn write_hdf5<T: Sample + hdf5::H5Type>(
    path: impl AsRef<Path>,
    volume: &Volume<T>,
) -> Result<()> {
    let path = path.as_ref();
    let tmp = temp_sibling(path);
    let result = (|| {
        let file = hdf5::File::create(&tmp).map_err(h5err(path, "create"))?;
        let [nz, ny, nx] = volume.shape();
        let std = volume.data.as_standard_layout();
        let flat = std.as_slice().expect("standard layout");
        let ds = file
            .new_dataset::<T>()
            .shape([nz, ny, nx])
            .create(HDF5_DATASET)
            .map_err(h5err(path, "create dataset"))?;
        ds.write_raw(flat).map_err(h5err(path, "write dataset"))?;
        for (name, v) in [
            ("voxel_size_m", volume.voxel_size_m),
            ("origin_m", volume.origin_m),
        ] {
            ds.new_attr::<f64>()
                .shape([3])
                .create(name)
                .and_then(|a| a.write_raw(&v))
                .map_err(h5err(path, &format!("write attribute {name}")))?;
        }
        file.close().map_err(h5err(path, "close"))?;
        crate::atomic::sync_file(&tmp)?;
        std::fs::rename(&tmp, path).map_err(crate::error::io_err(
            path,
            "rename temporary file into place",
        ))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

//! `import` stage: reads a user volume with `snowpen-volume` and stores it as `volume.npy`.

use super::StageDecl;
use crate::artifacts;
use crate::cache::{Resolved, StageContext};
use crate::config::{canonical_value, Config};
use crate::pipeline::{BuildContext, Source};
use crate::store;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use snowpen_volume::{read_volume, ImportedVolume, ReadOptions, VoxelSizeChoice, VoxelSizeSource};
use std::path::{Path, PathBuf};

/// `[import]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ImportParams {
    /// Voxel edge length [µm] (isotropic). No default: when absent, the file's header (MHD,
    /// NRRD, NPY sidecar, HDF5 attribute) must state it, otherwise the import refuses to run.
    pub voxel_size_um: Option<f64>,
    /// Accept a TIFF's ImageJ calibration as the voxel size (default false: it is often wrong).
    pub trust_imagej: bool,
    /// Crop: first voxel `(z, y, x)` of the sub-volume to keep (default: whole volume).
    pub crop_start_zyx_vox: Option<[usize; 3]>,
    /// Crop: size `(z, y, x)` [voxels] of the sub-volume (needs `crop_start_zyx_vox`).
    pub crop_size_zyx_vox: Option<[usize; 3]>,
}

impl crate::config::SectionKeys for ImportParams {
    const UNSET_KEYS: &'static [(&'static str, &'static str)] = &[
        (
            "voxel_size_um",
            "from the file's header; refused if the header has none",
        ),
        ("crop_start_zyx_vox", "no crop: the whole volume"),
        ("crop_size_zyx_vox", "no crop: the whole volume"),
    ];
}

/// The `[import]` parameters of a configuration.
pub fn params(config: &Config) -> Result<ImportParams> {
    let p: ImportParams = config.section("import")?;
    if let Some(v) = p.voxel_size_um {
        if !(v.is_finite() && v > 0.0) {
            bail!("import.voxel_size_um must be a positive number of micrometres, got {v}");
        }
    }
    if p.crop_size_zyx_vox.is_some() != p.crop_start_zyx_vox.is_some() {
        bail!("import.crop_start_zyx_vox and import.crop_size_zyx_vox must be given together");
    }
    Ok(p)
}

/// Reads `input` as the import stage does: the voxel size from `params` or the file's header,
/// then the crop (applied to the returned volume).
pub fn read_input(input: &Path, params: &ImportParams) -> Result<ImportedVolume> {
    let choice = match params.voxel_size_um {
        Some(um) => VoxelSizeChoice::user_isotropic_m(um * 1e-6),
        None => VoxelSizeChoice::FromHeader {
            trust_imagej: params.trust_imagej,
        },
    };
    let mut imported = read_volume(input, &ReadOptions::new(choice)).map_err(|e| {
        let hint = if matches!(e, snowpen_volume::VolumeIoError::MissingVoxelSize { .. }) {
            " (give it with --voxel-size-um or import.voxel_size_um)"
        } else {
            ""
        };
        anyhow::anyhow!("{e}{hint}")
    })?;
    if let (Some(start), Some(size)) = (params.crop_start_zyx_vox, params.crop_size_zyx_vox) {
        imported.volume = imported.volume.crop(start, size).context("import crop")?;
    }
    Ok(imported)
}

/// The import stage.
pub struct Import;

/// The checked import of one input: its path, the digest of its files and the parameters.
pub struct ImportJob {
    input: PathBuf,
    input_digest: String,
    params: ImportParams,
}

/// blake3 over the sorted file names and contents under `path` (a file or a directory).
pub fn digest_input(path: &Path) -> Result<String> {
    let mut files = Vec::new();
    if path.is_dir() {
        for e in
            std::fs::read_dir(path).with_context(|| format!("cannot list {}", path.display()))?
        {
            let p = e?.path();
            if p.is_file() {
                files.push(p);
            }
        }
        files.sort();
    } else {
        files.push(path.to_path_buf());
        // MHD/NRRD headers point at a data file next to them: include the siblings it may name.
        if let Some(ext) = path.extension().and_then(|e| e.to_str()) {
            if matches!(ext.to_ascii_lowercase().as_str(), "mhd" | "nhdr") {
                if let Ok(text) = std::fs::read_to_string(path) {
                    for line in text.lines() {
                        let l = line.trim();
                        let value = l
                            .strip_prefix("ElementDataFile")
                            .or_else(|| l.strip_prefix("data file"))
                            .or_else(|| l.strip_prefix("datafile"))
                            .and_then(|r| r.split_once(['=', ':']).map(|x| x.1.trim()));
                        if let (Some(v), Some(dir)) = (value, path.parent()) {
                            let f = dir.join(v);
                            if f.is_file() {
                                files.push(f);
                            }
                        }
                    }
                }
            }
        }
        // NPY sidecar.
        let side = snowpen_volume::sidecar_path(path);
        if side.is_file() {
            files.push(side);
        }
    }
    let mut h = blake3::Hasher::new();
    for f in &files {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        h.update(name.as_bytes());
        h.update(&[0]);
        let file =
            std::fs::File::open(f).with_context(|| format!("cannot read input {}", f.display()))?;
        h.update_reader(std::io::BufReader::with_capacity(1 << 20, file))
            .with_context(|| format!("cannot read input {}", f.display()))?;
    }
    Ok(h.finalize().to_hex().to_string())
}

impl StageDecl for Import {
    const NAME: &'static str = "import";
    const INPUTS: &'static [&'static str] = &[];
    const OUTPUTS: &'static [&'static str] = &["volume.npy", "import.json"];
    type Params = ImportParams;
    type Valid = ImportJob;
    fn crate_version() -> u32 {
        snowpen_volume::STAGE_VERSION
    }
    fn params(ctx: &BuildContext) -> Result<ImportParams> {
        params(ctx.config)
    }
    /// Digests the input files now, so that edits to them invalidate the cache.
    fn check(params: &ImportParams, ctx: &BuildContext) -> Result<ImportJob> {
        let Source::File { path } = ctx.source else {
            bail!("the import stage needs an input file");
        };
        Ok(ImportJob {
            input: path.clone(),
            input_digest: digest_input(path)?,
            params: params.clone(),
        })
    }
    fn key(params: &ImportParams, job: &ImportJob) -> Value {
        json!({
            "input_blake3": job.input_digest,
            "import": canonical_value(params).unwrap_or(Value::Null),
        })
    }
    fn run(job: &ImportJob, _inputs: &[Resolved], ctx: &StageContext) -> Result<Value> {
        ctx.progress.begin("read volume", 0);
        let imported = read_input(&job.input, &job.params)?;
        let volume = &imported.volume;
        let out = ctx.out_dir;
        artifacts::volume::write_any(out, volume)?;
        let voxel_size_source = match &imported.voxel_size_source {
            VoxelSizeSource::User => "user (--voxel-size-um / import.voxel_size_um)".to_string(),
            VoxelSizeSource::Header { file, field } => {
                format!("header {} field {field}", file.display())
            }
        };
        let info = json!({
            "input": job.input,
            "format": imported.format.name(),
            "files": imported.files.len(),
            "shape_zyx": volume.shape(),
            "voxel_size_m": volume.voxel_size_m(),
            "voxel_size_source": voxel_size_source,
            "sample_type": format!("{:?}", volume.sample_type()),
            "notes": imported.notes,
        });
        store::write_json(&out.join("import.json"), &info)?;
        Ok(info)
    }
}

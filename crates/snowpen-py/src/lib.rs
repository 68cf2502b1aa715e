//! Python bindings of snowpen (`import snowpen`): a thin layer over the stage crates.
//!
//! Every function converts its numpy arrays and keyword parameters, calls the stage crate's
//! `run` (or the driver's cached pipeline), and converts the result back. Parameters go through
//! the driver's [`snowpen::config::Config`] as the `[section]` of a TOML file would, so the
//! names, defaults, checks and error messages are the CLI's (`snowpen config` lists them; so
//! does `snowpen.defaults(section)`). Long calls run without the GIL on a worker thread (see
//! [`worker`]); errors arrive as `snowpen.SnowpenError` / `snowpen.ParameterError` carrying the
//! Rust message. Arrays returned are moved into numpy without a copy.

use numpy::{
    Element, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray3, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use snowpen::config::Config;
use snowpen::pipeline::{ExternalProgress, RunOptions, Source};
use snowpen::stages;
use snowpen::store::report_value;
use snowpen_core::{Packing, Sphere, VolumeView};
use snowpen_volume::AnyVolume;
use std::path::{Path, PathBuf};

mod convert;
mod errors;
mod smp;
mod tables;
mod worker;

use convert::{json_to_py, section_config, to_py, ColumnReader, Table};
use errors::{OrRaise, ParameterError, SnowpenError};
use tables::{
    bonds_table, grains_table, packing_tables, read_bonds, read_grains, read_packing, read_spheres,
};
use worker::interruptible;

/// Voxel edge [m] from `voxel_size_um` [µm], checked.
fn voxel_m(voxel_size_um: f64) -> PyResult<f64> {
    if voxel_size_um.is_finite() && voxel_size_um > 0.0 {
        Ok(voxel_size_um * 1e-6)
    } else {
        Err(ParameterError::new_err(format!(
            "voxel_size_um must be a positive number of micrometres, got {voxel_size_um}"
        )))
    }
}

/// `arr` as a 3-D numpy array (anything `numpy.asarray` accepts).
fn as_array<'py>(arr: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    let np = arr.py().import("numpy")?;
    let a = np.call_method1("asarray", (arr,))?;
    let a = a
        .cast_into::<PyUntypedArray>()
        .map_err(|_| PyTypeError::new_err("expected an array"))?;
    Ok(a)
}

/// Describes an array for error messages: `float64 array of shape (3, 4)`.
fn describe(a: &Bound<'_, PyUntypedArray>) -> String {
    let dtype = a
        .dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into());
    let dims: Vec<String> = a.shape().iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    format!("{dtype} array of shape {shape}")
}

/// A 3-D array of element type `T` borrowed for reading (`name` in errors): its
/// [`PyReadonlyArray3::as_array`] is a view of numpy's memory, not a copy.
fn borrow3<'py, T: Element>(
    a: &Bound<'py, PyUntypedArray>,
    name: &str,
) -> PyResult<PyReadonlyArray3<'py, T>> {
    a.cast::<PyArray3<T>>()
        .map_err(|_| PyTypeError::new_err("internal: dtype dispatch"))?
        .try_readonly()
        .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

fn check_3d(name: &str, a: &Bound<'_, PyUntypedArray>, dtypes: &str) -> PyResult<()> {
    if a.ndim() != 3 {
        return Err(PyValueError::new_err(format!(
            "{name} must be a 3-D array indexed (z, y, x) of {dtypes}, got a {}",
            describe(a)
        )));
    }
    Ok(())
}

fn is<T: Element>(a: &Bound<'_, PyUntypedArray>) -> bool {
    a.dtype().is_equiv_to(&numpy::dtype::<T>(a.py()))
}

/// The voxel size of a volume as µm: a float when isotropic, else `(x, y, z)`.
fn voxel_size_um_py<'py>(py: Python<'py>, v: [f64; 3]) -> PyResult<Bound<'py, PyAny>> {
    if v[0] == v[1] && v[1] == v[2] {
        Ok((v[0] * 1e6).into_pyobject(py)?.into_any())
    } else {
        Ok((v[0] * 1e6, v[1] * 1e6, v[2] * 1e6)
            .into_pyobject(py)?
            .into_any())
    }
}

/// Reads a µCT volume (TIFF stack or file, PNG slices, MHD/NRRD, NPY) as the `import` stage does.
///
/// Keyword parameters are those of the `[import]` section (`trust_imagej`,
/// `crop_start_zyx_vox`, `crop_size_zyx_vox`); `voxel_size_um` overrides the file's header and is
/// required when the header states none. Returns `(grey, voxel_size_um)`: the grey levels as a
/// `(z, y, x)` array of uint8, uint16 or float32, and the voxel edge [µm] (a tuple `(x, y, z)`
/// if the voxels are not cubes).
///
/// >>> import snowpen
/// >>> grey, voxel_um = snowpen.read_volume("fixtures/synth64/ct.tif", voxel_size_um=10.0)
/// >>> grey.shape, grey.dtype.name, voxel_um
/// ((64, 64, 64), 'uint16', 10.0)
#[pyfunction]
#[pyo3(signature = (path, voxel_size_um=None, *, progress=true, **params))]
fn read_volume<'py>(
    py: Python<'py>,
    path: PathBuf,
    voxel_size_um: Option<f64>,
    progress: bool,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let mut config = section_config("import", params)?;
    if let Some(v) = voxel_size_um {
        voxel_m(v)?;
        config
            .set_value("import.voxel_size_um", toml::Value::Float(v))
            .or_param()?;
    }
    let p = stages::import::params(&config).or_param()?;
    let imported = interruptible(py, progress, move |pr| {
        snowpen_core::Progress::begin(pr.as_ref(), "read volume", 0);
        stages::import::read_input(&path, &p)
    })?;
    let voxel = imported.volume.voxel_size_m();
    let grey = match imported.volume {
        AnyVolume::U8(v) => PyArray3::from_owned_array(py, v.data).into_any(),
        AnyVolume::U16(v) => PyArray3::from_owned_array(py, v.data).into_any(),
        AnyVolume::F32(v) => PyArray3::from_owned_array(py, v.data).into_any(),
    };
    Ok((grey, voxel_size_um_py(py, voxel)?))
}

/// Segments a grey-level volume into pore (0), ice (1) and air bubbles (2) (the `segment` stage).
///
/// `grey`: `(z, y, x)` array of uint8, uint16 or float32; `voxel_size_um`: voxel edge [µm].
/// Keyword parameters are those of the `[segment]` section (see `snowpen.defaults("segment")`).
/// Returns `(phases, summary)`: a uint8 array of the same shape, and the stage's summary (phase
/// fractions, density, SSA, grey-level model, solver statistics) as written to `summary.json`.
/// A C-contiguous `grey` is read in place, without a copy: do not change it from another thread
/// during the call.
///
/// >>> import snowpen
/// >>> grey, voxel_um = snowpen.read_volume("fixtures/synth64/ct.tif", voxel_size_um=10.0)
/// >>> phases, summary = snowpen.segment(grey, voxel_um)
/// >>> phases.shape, phases.dtype.name, 0.1 < summary["fraction_ice"] < 0.6
/// ((64, 64, 64), 'uint8', True)
#[pyfunction]
#[pyo3(signature = (grey, voxel_size_um, *, progress=true, **params))]
fn segment<'py>(
    py: Python<'py>,
    grey: &Bound<'py, PyAny>,
    voxel_size_um: f64,
    progress: bool,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyArray3<u8>>, Bound<'py, PyAny>)> {
    let vm = voxel_m(voxel_size_um)?;
    let p = stages::segment::params(&section_config("segment", params)?).or_param()?;
    let valid = p.check().context_param("section [segment]")?;
    let a = as_array(grey)?;
    check_3d("grey", &a, "uint8, uint16 or float32")?;
    // Borrowed, not copied, when C-contiguous (numpy's default layout); other layouts are
    // copied into C order first.
    macro_rules! go {
        ($t:ty) => {{
            let arr = borrow3::<$t>(&a, "grey")?;
            let view = arr.as_array();
            let data = view.as_standard_layout();
            let v = VolumeView::with_geometry(data.view(), [vm; 3], [0.0; 3]).or_param()?;
            interruptible(py, progress, move |pr| {
                let out = snowpen_segment::run_view(&v, &valid, pr.as_ref())?;
                Ok((out.phases.data, report_value(&out.summary)?))
            })?
        }};
    }
    let (phases, summary) = if is::<u8>(&a) {
        go!(u8)
    } else if is::<u16>(&a) {
        go!(u16)
    } else if is::<f32>(&a) {
        go!(f32)
    } else {
        return Err(PyTypeError::new_err(format!(
            "grey must hold uint8, uint16 or float32 grey levels, got a {} (convert with .astype)",
            describe(&a)
        )));
    };
    Ok((
        PyArray3::from_owned_array(py, phases),
        json_to_py(py, &summary)?,
    ))
}

trait ContextParam<T> {
    fn context_param(self, what: &str) -> PyResult<T>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> ContextParam<T> for Result<T, E> {
    fn context_param(self, what: &str) -> PyResult<T> {
        self.map_err(|e| errors::parameter_error(&anyhow::Error::new(e).context(what.to_string())))
    }
}

/// Labels, grain table and bond table.
type GrainsResult<'py> = (
    Bound<'py, PyArray3<u32>>,
    Bound<'py, PyDict>,
    Bound<'py, PyDict>,
);

/// Splits the ice phase into grains at geometric necks (the `grains` stage).
///
/// `phases`: `(z, y, x)` array of phase codes (0 pore, 1 ice, 2 bubble; any integer dtype, e.g.
/// a boolean or 0/1 PoreSpy segmentation with ice = 1); `voxel_size_um`: voxel edge [µm]. Keyword
/// parameters are those of the `[grains]` section. Returns `(labels, grains, bonds)`: uint32
/// grain labels (0 = not ice), the grain table and the bond table as dicts of 1-D arrays
/// (`pandas.DataFrame(grains)` works; units in the column names, as in the CLI's `bonds.csv`).
/// A C-contiguous uint8 `phases` is read in place, without a copy (do not change it from another
/// thread during the call); another integer dtype is converted to uint8 and another layout
/// copied into C order first (same result).
///
/// >>> import numpy as np, snowpen
/// >>> ice = np.zeros((20, 20, 40), np.uint8)
/// >>> z, y, x = np.ogrid[:20, :20, :40]
/// >>> ice[(z - 10)**2 + (y - 10)**2 + (x - 12)**2 <= 36] = 1
/// >>> ice[(z - 10)**2 + (y - 10)**2 + (x - 26)**2 <= 36] = 1
/// >>> ice[8:13, 8:13, 12:27] = 1  # a neck joining the two balls
/// >>> labels, grains, bonds = snowpen.split_grains(ice, 10.0)
/// >>> len(grains["id"]), len(bonds["a"]), int(labels.max())
/// (2, 1, 2)
#[pyfunction]
#[pyo3(signature = (phases, voxel_size_um, *, progress=true, **params))]
fn split_grains<'py>(
    py: Python<'py>,
    phases: &Bound<'py, PyAny>,
    voxel_size_um: f64,
    progress: bool,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<GrainsResult<'py>> {
    let vm = voxel_m(voxel_size_um)?;
    let p = stages::grains::params(&section_config("grains", params)?).or_param()?;
    let valid = p.check().context_param("section [grains]")?;
    let mut a = as_array(phases)?;
    check_3d("phases", &a, "phase codes (uint8)")?;
    if !is::<u8>(&a) {
        let kind = a.dtype().kind();
        if !matches!(kind, b'b' | b'i' | b'u') {
            return Err(PyTypeError::new_err(format!(
                "phases must hold integer phase codes (0 pore, 1 ice, 2 bubble), got a {}",
                describe(&a)
            )));
        }
        // Other integer types (PoreSpy's bool or int arrays): checked conversion to uint8.
        let np = py.import("numpy")?;
        let (lo, hi): (i64, i64) = (
            np.call_method1("min", (&a,))?
                .call_method0("__int__")?
                .extract()?,
            np.call_method1("max", (&a,))?
                .call_method0("__int__")?
                .extract()?,
        );
        if lo < 0 || hi > 2 {
            return Err(PyValueError::new_err(format!(
                "phases must hold the codes 0 (pore), 1 (ice), 2 (bubble); values range over {lo}..={hi}"
            )));
        }
        a = as_array(&a.call_method1("astype", ("uint8",))?)?;
    }
    let arr = borrow3::<u8>(&a, "phases")?;
    let view = arr.as_array();
    let data = view.as_standard_layout();
    let v = VolumeView::with_geometry(data.view(), [vm; 3], [0.0; 3]).or_param()?;
    let out = interruptible(py, progress, move |pr| {
        Ok(snowpen_grains::run_view(&v, &valid, pr.as_ref())?)
    })?;
    Ok((
        PyArray3::from_owned_array(py, out.labels.data),
        grains_table(py, &out.grains)?,
        bonds_table(py, &out.bonds)?,
    ))
}

/// Packs each grain with spheres on its medial axis (the `packing` stage).
///
/// `labels`, `grains`, `bonds`: the output of `split_grains` (the tables may be DataFrames);
/// `voxel_size_um`: voxel edge [µm]. Keyword parameters are those of the `[packing]` section.
/// Returns `(packing, report)`: `packing` is a dict of tables (dicts of 1-D arrays) named as the
/// files of the CLI's packing directory: `spheres` (`x_m, y_m, z_m, r_m, clump`), `bonds`
/// (`clump_a, clump_b, area_m2`), `clumps` (mass, centre of mass, principal moments and axes),
/// `bond_pairs` (`clump_a, clump_b, sphere_i, sphere_j`) and `lost_bonds`; `report` is the stage's
/// `report.json`. A C-contiguous uint32 `labels` is read in place, without a copy (do not change
/// it from another thread during the call); another layout is copied into C order first (same
/// result).
///
/// >>> import snowpen
/// >>> grey, voxel_um = snowpen.read_volume("fixtures/synth64/ct.tif", voxel_size_um=10.0)
/// >>> phases, _ = snowpen.segment(grey, voxel_um)
/// >>> labels, grains, bonds = snowpen.split_grains(phases, voxel_um)
/// >>> packing, report = snowpen.pack(labels, grains, bonds, voxel_um, r_min_vox=3.0)
/// >>> report["sphere_count"] == len(packing["spheres"]["r_m"]) > 0
/// True
#[pyfunction]
#[pyo3(signature = (labels, grains, bonds, voxel_size_um, *, progress=true, **params))]
fn pack<'py>(
    py: Python<'py>,
    labels: &Bound<'py, PyAny>,
    grains: &Bound<'py, PyAny>,
    bonds: &Bound<'py, PyAny>,
    voxel_size_um: f64,
    progress: bool,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyAny>)> {
    let vm = voxel_m(voxel_size_um)?;
    let p = stages::packing::params(&section_config("packing", params)?).or_param()?;
    let valid = p.check().context_param("section [packing]")?;
    let a = as_array(labels)?;
    check_3d("labels", &a, "uint32 grain labels")?;
    if !is::<u32>(&a) {
        return Err(PyTypeError::new_err(format!(
            "labels must be the uint32 grain labels of split_grains, got a {}",
            describe(&a)
        )));
    }
    let grains = read_grains(grains)?;
    let bonds = read_bonds(bonds)?;
    let arr = borrow3::<u32>(&a, "labels")?;
    let view = arr.as_array();
    let data = view.as_standard_layout();
    let labels = VolumeView::with_geometry(data.view(), [vm; 3], [0.0; 3]).or_param()?;
    let out = interruptible(py, progress, move |pr| {
        let out = snowpen_packing::run_view(&labels, &grains, &bonds, &valid, pr.as_ref())?;
        Ok((out.packing, report_value(&out.report)?))
    })?;
    Ok((packing_tables(py, &out.0)?, json_to_py(py, &out.1)?))
}

/// An external packing (sphere table, optional bond table) read as `snowpen penetrate` reads its
/// CSV files: the tables are written in that CSV form into `dir` and read back with the same
/// checks (errors name the row's line in `dir/input_spheres.csv` / `dir/input_bonds.csv`).
fn external_packing(
    dir: &Path,
    spheres: &[Sphere],
    bonds: Option<&Bound<'_, PyAny>>,
    tolerance_m: f64,
    allow_lost_bonds: bool,
) -> PyResult<Packing> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir).or_raise()?;
    let mut text = String::from("x_m,y_m,z_m,r_m,clump\n");
    for s in spheres {
        let _ = writeln!(
            text,
            "{:?},{:?},{:?},{:?},{}",
            s.center_m[0], s.center_m[1], s.center_m[2], s.radius_m, s.clump
        );
    }
    let spheres_csv = dir.join("input_spheres.csv");
    std::fs::write(&spheres_csv, text).or_raise()?;
    let bonds_csv = match bonds {
        None => None,
        Some(t) => {
            let mut r = ColumnReader::new(t, "bond table");
            let (a, b, area) = (r.u32("clump_a")?, r.u32("clump_b")?, r.f64("area_m2")?);
            let mut text = String::from("clump_a,clump_b,area_m2\n");
            for k in 0..a.len() {
                let _ = writeln!(text, "{},{},{:?}", a[k], b[k], area[k]);
            }
            let p = dir.join("input_bonds.csv");
            std::fs::write(&p, text).or_raise()?;
            Some(p)
        }
    };
    let packing =
        snowpen_packing::read_external_csv(&spheres_csv, bonds_csv.as_deref(), tolerance_m)
            .or_raise()?;
    if let (Some(b), false) = (&bonds_csv, allow_lost_bonds) {
        snowpen_packing::require_all_bonds(&packing, b).or_raise()?;
    }
    Ok(packing)
}

/// Pushes the SMP cone into a packing (the `dem` stage) and returns the force curve.
///
/// `spheres`: either the `packing` dict of `pack` (then `bonds` is left out and the packing is
/// used exactly, as the pipeline's `dem` stage does), or a sphere table
/// (`x_m, y_m, z_m, r_m, clump`) made elsewhere with an optional bond table
/// (`clump_a, clump_b, area_m2`), read as `snowpen penetrate` reads its CSV files (clump mass from
/// the spheres, sphere pairs within `bond_tolerance_m`; a bond without a pair is an error unless
/// `allow_lost_bonds`). Keyword parameters are those of the `[dem]` section. The run's files
/// (force log, VTU series, plots, summary) go to `workdir` (kept) or a temporary directory.
/// Returns `(force, summary)`: `force` is `{"distance_mm", "force_N"}` (the curve binned to the
/// SMP spacing, as in `probe_force_binned.csv`), `summary` the run's summary.
///
/// >>> import snowpen
/// >>> spheres = {"x_m": [0.0], "y_m": [0.0], "z_m": [0.0], "r_m": [-1.0], "clump": [1]}
/// >>> snowpen.penetrate(spheres)
/// Traceback (most recent call last):
/// ...
/// snowpen.SnowpenError: ...radius must be > 0...
#[pyfunction]
#[pyo3(signature = (spheres, bonds=None, *, workdir=None, bond_tolerance_m=0.0, allow_lost_bonds=false, progress=true, **params))]
#[allow(clippy::too_many_arguments)]
fn penetrate<'py>(
    py: Python<'py>,
    spheres: &Bound<'py, PyAny>,
    bonds: Option<&Bound<'py, PyAny>>,
    workdir: Option<PathBuf>,
    bond_tolerance_m: f64,
    allow_lost_bonds: bool,
    progress: bool,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyAny>)> {
    let p = stages::dem::params(&section_config("dem", params)?).or_param()?;
    let valid = p.check().context_param("section [dem]")?;
    let full = spheres
        .cast::<PyDict>()
        .map(|d| d.contains("spheres").unwrap_or(false))
        .unwrap_or(false);
    let tmp;
    let dir = match &workdir {
        Some(d) => d.clone(),
        None => {
            tmp = tempfile::tempdir().or_raise()?;
            tmp.path().to_path_buf()
        }
    };
    let packing = if full {
        if bonds.is_some() {
            return Err(PyValueError::new_err(
                "penetrate: with the packing dict of `pack`, leave `bonds` out (it is in the dict)",
            ));
        }
        read_packing(spheres)?
    } else {
        external_packing(
            &dir,
            &read_spheres(spheres)?,
            bonds,
            bond_tolerance_m,
            allow_lost_bonds,
        )?
    };
    let out_dir = dir.clone();
    let (curve, summary) = interruptible(py, progress, move |pr| {
        let summary =
            snowpen_penetration::run_penetration(&packing, &valid, &out_dir, pr.as_ref())?;
        if !summary.completed {
            anyhow::bail!(
                "the penetration stopped after {} push steps (dem.stop_after_steps); its checkpoint is kept in {}, call again with the same workdir to continue",
                summary.push_steps,
                out_dir.display()
            );
        }
        let curve = snowpen_smp::Profile::from_csv(
            &out_dir.join(snowpen_penetration::run::files::FORCE_BINNED),
        )?;
        Ok(((curve.distance_mm, curve.force_n), report_value(&summary)?))
    })?;
    let force = Table::new(py)
        .col("distance_mm", curve.0)?
        .col("force_N", curve.1)?
        .done();
    Ok((force, json_to_py(py, &summary)?))
}

/// Runs the cached pipeline on a volume file exactly as `snowpen run INPUT` does.
///
/// `input`: volume file or slice directory; `workdir`: the run directory (its cache is reused
/// and updated, `run.json` recorded, so `snowpen status`/`stage`/`sweep` work on it); `config`: a
/// TOML configuration file; every other keyword is a section given as a dict, e.g.
/// `packing={"r_min_vox": 3.0}` (applied on top of `config`, as `--set` is); `voxel_size_um`
/// as `--voxel-size-um`; `until`: stop after this stage; `force`: recompute this stage.
/// Returns the run summary (stages with their keys, actions, output directories and files).
///
/// >>> import snowpen, tempfile
/// >>> wd = tempfile.mkdtemp()
/// >>> s = snowpen.run("fixtures/synth64/ct.tif", wd, voxel_size_um=10.0, until="grains")
/// >>> [(x["stage"], x["action"]) for x in s["stages"]]
/// [('import', 'computed'), ('segment', 'computed'), ('grains', 'computed')]
/// >>> [x["action"] for x in snowpen.run("fixtures/synth64/ct.tif", wd, voxel_size_um=10.0, until="grains")["stages"]]
/// ['reused', 'reused', 'reused']
#[pyfunction]
#[pyo3(signature = (input, workdir=PathBuf::from("snowpen-run"), config=None, *, voxel_size_um=None, until=None, force=None, progress=true, **sections))]
#[allow(clippy::too_many_arguments)]
fn run<'py>(
    py: Python<'py>,
    input: PathBuf,
    workdir: PathBuf,
    config: Option<PathBuf>,
    voxel_size_um: Option<f64>,
    until: Option<String>,
    force: Option<String>,
    progress: bool,
    sections: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut cfg = load_config(config.as_deref(), sections)?;
    if let Some(v) = voxel_size_um {
        voxel_m(v)?;
        cfg.set_value("import.voxel_size_um", toml::Value::Float(v))
            .or_param()?;
    }
    if !input.exists() {
        return Err(SnowpenError::new_err(format!(
            "input {} does not exist",
            input.display()
        )));
    }
    let path = input.canonicalize().or_raise()?;
    run_pipeline(
        py,
        cfg,
        Source::File { path },
        &workdir,
        until,
        force,
        progress,
    )
}

/// Runs the demo chain (a synthetic sample) through the cache, as `snowpen demo` does.
///
/// Keywords as for `run`; the demo's defaults (a 64³ sample, a short push) apply where a section
/// does not set the value.
#[pyfunction]
#[pyo3(signature = (workdir=PathBuf::from("snowpen-demo"), config=None, *, until=None, force=None, progress=true, **sections))]
fn demo<'py>(
    py: Python<'py>,
    workdir: PathBuf,
    config: Option<PathBuf>,
    until: Option<String>,
    force: Option<String>,
    progress: bool,
    sections: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut cfg = load_config(config.as_deref(), sections)?;
    stages::apply_demo_defaults(&mut cfg).or_param()?;
    run_pipeline(py, cfg, Source::Synth, &workdir, until, force, progress)
}

fn load_config(file: Option<&Path>, sections: Option<&Bound<'_, PyDict>>) -> PyResult<Config> {
    let mut cfg = match file {
        Some(p) => Config::load(p).or_param()?,
        None => Config::new(),
    };
    if let Some(s) = sections {
        for (name, values) in s.iter() {
            let name: String = name.extract()?;
            let values = values.cast_into::<PyDict>().map_err(|_| {
                ParameterError::new_err(format!(
                    "section `{name}` must be given as a dict of parameters, e.g. {name}={{\"key\": value}}"
                ))
            })?;
            convert::add_section(&mut cfg, &name, Some(&values))?;
        }
    }
    cfg.check_sections(&snowpen::pipeline::known_sections())
        .or_param()?;
    Ok(cfg)
}

fn run_pipeline<'py>(
    py: Python<'py>,
    cfg: Config,
    source: Source,
    workdir: &Path,
    until: Option<String>,
    force: Option<String>,
    progress: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let wd = workdir.to_path_buf();
    let summary = interruptible(py, progress, move |pr| {
        let opts = RunOptions {
            until,
            force,
            quiet: true,
            progress: Some(ExternalProgress(pr)),
            ..Default::default()
        };
        snowpen::pipeline::run_recorded(cfg, source, &wd, &opts)
    })?;
    to_py(py, &summary)
}

/// Every parameter of a configuration section with its default, as a dict (`snowpen config`).
///
/// >>> import snowpen
/// >>> d = snowpen.defaults("packing")
/// >>> isinstance(d["r_min_vox"], float)
/// True
#[pyfunction]
fn defaults<'py>(py: Python<'py>, section: &str) -> PyResult<Bound<'py, PyAny>> {
    let text = stages::full_config_toml(&Config::new()).or_raise()?;
    let table: toml::Table = toml::from_str(&text).or_raise()?;
    let Some(v) = table.get(section) else {
        return Err(ParameterError::new_err(format!(
            "unknown section `{section}` (known sections: {})",
            table.keys().cloned().collect::<Vec<_>>().join(", ")
        )));
    };
    let json = serde_json::to_value(v).or_raise()?;
    json_to_py(py, &json)
}

/// The Python module `snowpen._snowpen` (re-exported by the `snowpen` package).
#[pymodule]
fn _snowpen(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("SnowpenError", py.get_type::<SnowpenError>())?;
    m.add("ParameterError", py.get_type::<ParameterError>())?;
    m.add_function(wrap_pyfunction!(read_volume, m)?)?;
    m.add_function(wrap_pyfunction!(segment, m)?)?;
    m.add_function(wrap_pyfunction!(split_grains, m)?)?;
    m.add_function(wrap_pyfunction!(pack, m)?)?;
    m.add_function(wrap_pyfunction!(penetrate, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(demo, m)?)?;
    m.add_function(wrap_pyfunction!(defaults, m)?)?;
    let smp = PyModule::new(py, "smp")?;
    smp::register(&smp)?;
    m.add_submodule(&smp)?;
    Ok(())
}

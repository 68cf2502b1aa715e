//! `snowpen.smp`: SMP profiles (`.pnt` files) and their shot-noise, density and SSA analysis
//! (`snowpen-smp`), on plain arrays.

use crate::convert::{section_config, to_py, Table};
use crate::errors::OrRaise;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use snowpen_smp::parameterization::{DensitySsa, Parameterization};
use std::path::PathBuf;

/// A 1-D float64 array-like as a vector (copied: the analysis needs contiguous f64).
fn floats(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let np = v.py().import("numpy")?;
    let a = np
        .call_method1("asarray", (v, "float64"))
        .map_err(|e| pyo3::exceptions::PyTypeError::new_err(format!("{name}: {e}")))?;
    let a = a.cast_into::<PyArray1<f64>>().map_err(|_| {
        pyo3::exceptions::PyValueError::new_err(format!("{name} must be one-dimensional"))
    })?;
    Ok(a.readonly().as_array().to_vec())
}

/// Reads an SMP `.pnt` file.
///
/// Returns a dict: `distance_mm` and `force_N` (sample index × spacing, raw count × force
/// conversion, as snowmicropyn computes them), `raw` (the int16 counts) and `header` (the decoded
/// header fields, units in their names).
///
/// >>> import snowpen.smp
/// >>> snowpen.smp.read_pnt("no/such/file.pnt")
/// Traceback (most recent call last):
/// ...
/// snowpen.SnowpenError: ...no/such/file.pnt...
#[pyfunction]
fn read_pnt<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (header, raw) = snowpen_smp::pnt::read_pnt(&path).or_raise()?;
    let profile = snowpen_smp::Profile::from_pnt(&path).or_raise()?;
    let d = PyDict::new(py);
    d.set_item("distance_mm", PyArray1::from_vec(py, profile.distance_mm))?;
    d.set_item("force_N", PyArray1::from_vec(py, profile.force_n))?;
    d.set_item("raw", PyArray1::from_vec(py, raw))?;
    d.set_item("header", to_py(py, &header)?)?;
    Ok(d)
}

/// Windowed shot-noise analysis (Löwe & van Herwijnen 2012) of a force profile.
///
/// `distance_mm`, `force_N`: the samples (sorted by distance). Keyword parameters are those of
/// the `[post.shot_noise]` section (`window_mm`, `overlap_percent`, `cone_area_mm2`). Returns a
/// dict of arrays per window: `distance_mm` (centre), `sample_count`, `force_median_N`,
/// `lambda_per_mm`, `f0_N`, `delta_mm`, `element_size_mm` (NaN where undefined), the columns of
/// the CLI's `<name>_shotnoise.csv`.
///
/// >>> import numpy as np, snowpen.smp
/// >>> z = np.arange(2000) * 0.004
/// >>> f = 0.5 + 0.1 * np.sin(z * 37.0) ** 2
/// >>> sn = snowpen.smp.shot_noise(z, f, window_mm=1.0)
/// >>> len(sn["distance_mm"]), bool(np.all(sn["sample_count"] > 0))
/// (16, True)
#[pyfunction]
#[pyo3(signature = (distance_mm, force_N, **params))]
#[allow(non_snake_case)]
fn shot_noise<'py>(
    py: Python<'py>,
    distance_mm: &Bound<'py, PyAny>,
    force_N: &Bound<'py, PyAny>,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = floats("distance_mm", distance_mm)?;
    let f = floats("force_N", force_N)?;
    let mut sub = PyDict::new(py);
    if let Some(p) = params {
        sub = p.copy()?;
    }
    let outer = PyDict::new(py);
    outer.set_item("shot_noise", sub)?;
    let post = snowpen::stages::post::params(&section_config("post", Some(&outer))?).or_param()?;
    let valid = post.shot_noise.check().or_param()?;
    let w = py
        .detach(|| snowpen_smp::shotnoise::shot_noise(&d, &f, &valid))
        .or_raise()?;
    Ok(Table::new(py)
        .col("distance_mm", w.iter().map(|x| x.distance_mm).collect())?
        .col(
            "sample_count",
            w.iter().map(|x| x.sample_count as u64).collect(),
        )?
        .opt("force_median_N", w.iter().map(|x| x.force_median_n))?
        .opt("lambda_per_mm", w.iter().map(|x| x.lambda_per_mm))?
        .opt("f0_N", w.iter().map(|x| x.f0_n))?
        .opt("delta_mm", w.iter().map(|x| x.delta_mm))?
        .opt("element_size_mm", w.iter().map(|x| x.element_size_mm))?
        .done())
}

fn density_ssa<'py>(
    py: Python<'py>,
    p: Parameterization,
    distance_mm: &Bound<'py, PyAny>,
    force_n: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = floats("distance_mm", distance_mm)?;
    let f = floats("force_N", force_n)?;
    let rows: Vec<DensitySsa> = py.detach(|| p.compute(&d, &f)).or_raise()?;
    Table::new(py)
        .col("distance_mm", rows.iter().map(|r| r.distance_mm).collect())?
        .opt("density_kg_m3", rows.iter().map(|r| r.density_kg_m3))?
        .opt("ssa_m2_per_kg", rows.iter().map(|r| r.ssa_m2_per_kg))
        .map(Table::done)
}

/// Density and SSA of the Proksch et al. (2015) parameterisation, on 2.5 mm windows with 50 %
/// overlap (as snowmicropyn's `P2015`).
///
/// Returns a dict of arrays: `distance_mm` (window centre), `density_kg_m3`, `ssa_m2_per_kg`
/// (NaN where undefined): the columns of the CLI's `<name>_P2015.csv`.
///
/// >>> import numpy as np, snowpen.smp
/// >>> z = np.arange(5000) * 0.004
/// >>> f = 0.5 + 0.1 * np.sin(z * 37.0) ** 2
/// >>> r = snowpen.smp.p2015(z, f)
/// >>> len(r["distance_mm"]), bool(np.all(r["density_kg_m3"] > 0))
/// (16, True)
#[pyfunction]
#[allow(non_snake_case)]
fn p2015<'py>(
    py: Python<'py>,
    distance_mm: &Bound<'py, PyAny>,
    force_N: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    density_ssa(py, Parameterization::P2015, distance_mm, force_N)
}

/// Density and SSA of the Calonne, Richter et al. (2020) parameterisation, on 1 mm windows with
/// 50 % overlap (as snowmicropyn's `CR2020`); returns the same columns as `p2015`.
///
/// >>> import numpy as np, snowpen.smp
/// >>> r = snowpen.smp.cr2020([0.0, 0.004], [0.5, 0.6])
/// >>> sorted(r)
/// ['density_kg_m3', 'distance_mm', 'ssa_m2_per_kg']
#[pyfunction]
#[allow(non_snake_case)]
fn cr2020<'py>(
    py: Python<'py>,
    distance_mm: &Bound<'py, PyAny>,
    force_N: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    density_ssa(py, Parameterization::CR2020, distance_mm, force_N)
}

/// Writes a force curve sampled at a uniform spacing from 0 as an SMP `.pnt` file (what the
/// `post` stage writes as `simulated.pnt`), so that SMP tools open it like a measurement.
///
/// `speed_mm_per_s`, `tip_diameter_um` and `comment` go into the header; the spacing, the force
/// conversion (max |F| / 32000 N per count) and the sample count are derived from the samples;
/// every other header field is zero. Returns the header as read back.
///
/// >>> import numpy as np, snowpen.smp, tempfile, os
/// >>> path = os.path.join(tempfile.mkdtemp(), "sim.pnt")
/// >>> z = np.arange(1000) * 0.004
/// >>> h = snowpen.smp.write_pnt(path, z, 0.2 + 0.1 * np.sin(z), speed_mm_per_s=20.0)
/// >>> back = snowpen.smp.read_pnt(path)
/// >>> h["force_sample_count"], bool(np.abs(back["force_N"] - (0.2 + 0.1 * np.sin(z))).max() <= h["force_conversion_n_per_count"])
/// (1000, True)
#[pyfunction]
#[pyo3(signature = (path, distance_mm, force_N, *, speed_mm_per_s=20.0, tip_diameter_um=5000, comment="snowpen simulation"))]
#[allow(non_snake_case)]
fn write_pnt<'py>(
    py: Python<'py>,
    path: PathBuf,
    distance_mm: &Bound<'py, PyAny>,
    force_N: &Bound<'py, PyAny>,
    speed_mm_per_s: f32,
    tip_diameter_um: i32,
    comment: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let d = floats("distance_mm", distance_mm)?;
    let f = floats("force_N", force_N)?;
    let info = snowpen_smp::pnt::SimulatedPntInfo {
        speed_mm_per_s,
        tip_diameter_um,
        comment: comment.to_string(),
    };
    let h = snowpen_smp::pnt::write_simulated_pnt(&path, &d, &f, &info).or_raise()?;
    to_py(py, &h)
}

/// Adds the functions to the `smp` submodule.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_pnt, m)?)?;
    m.add_function(wrap_pyfunction!(shot_noise, m)?)?;
    m.add_function(wrap_pyfunction!(p2015, m)?)?;
    m.add_function(wrap_pyfunction!(cr2020, m)?)?;
    m.add_function(wrap_pyfunction!(write_pnt, m)?)?;
    Ok(())
}

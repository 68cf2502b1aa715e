//! The artifact tables as Python dicts of columns and back: grains, bonds and packings
//! (units in the column names, as in the CLI's CSV files).

use crate::convert::{ColumnReader, Table};
use crate::errors::OrRaise;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use snowpen_core::{Bond, Clump, GrainProps, Packing, PackingBond, Sphere};
use std::path::Path;

pub(crate) fn grains_table<'py>(py: Python<'py>, g: &[GrainProps]) -> PyResult<Bound<'py, PyDict>> {
    let mut t = Table::new(py)
        .col("id", g.iter().map(|x| x.id).collect())?
        .col("voxel_count", g.iter().map(|x| x.voxel_count).collect())?
        .col("volume_m3", g.iter().map(|x| x.volume_m3).collect())?
        .col("mass_kg", g.iter().map(|x| x.mass_kg).collect())?;
    for (c, axis) in ["x", "y", "z"].iter().enumerate() {
        t = t.col(
            &format!("com_{axis}_m"),
            g.iter().map(|x| x.center_of_mass_m[c]).collect(),
        )?;
    }
    for (r, ra) in ["x", "y", "z"].iter().enumerate() {
        for (c, ca) in ["x", "y", "z"].iter().enumerate() {
            t = t.col(
                &format!("inertia_{ra}{ca}_kg_m2"),
                g.iter().map(|x| x.inertia_kg_m2[r][c]).collect(),
            )?;
        }
    }
    for k in 0..3 {
        t = t.col(
            &format!("i{}_kg_m2", k + 1),
            g.iter().map(|x| x.principal_moments_kg_m2[k]).collect(),
        )?;
    }
    for k in 0..3 {
        for (c, axis) in ["x", "y", "z"].iter().enumerate() {
            t = t.col(
                &format!("a{}_{axis}", k + 1),
                g.iter().map(|x| x.principal_axes[k][c]).collect(),
            )?;
        }
    }
    Ok(t.col(
        "max_inscribed_radius_m",
        g.iter().map(|x| x.max_inscribed_radius_m).collect(),
    )?
    .col(
        "touches_boundary",
        g.iter().map(|x| x.touches_boundary).collect(),
    )?
    .done())
}

pub(crate) fn read_grains(table: &Bound<'_, PyAny>) -> PyResult<Vec<GrainProps>> {
    let mut r = ColumnReader::new(table, "grain table");
    let id = r.u32("id")?;
    let voxel_count = r.u64("voxel_count")?;
    let volume = r.f64("volume_m3")?;
    let mass = r.f64("mass_kg")?;
    let com = r.xyz(["com_x_m", "com_y_m", "com_z_m"])?;
    let mut inertia = Vec::new();
    for ra in ["x", "y", "z"] {
        let names: Vec<String> = ["x", "y", "z"]
            .iter()
            .map(|ca| format!("inertia_{ra}{ca}_kg_m2"))
            .collect();
        inertia.push(r.xyz([&names[0], &names[1], &names[2]])?);
    }
    let moments = r.xyz(["i1_kg_m2", "i2_kg_m2", "i3_kg_m2"])?;
    let mut axes = Vec::new();
    for k in 1..=3 {
        let names: Vec<String> = ["x", "y", "z"]
            .iter()
            .map(|c| format!("a{k}_{c}"))
            .collect();
        axes.push(r.xyz([&names[0], &names[1], &names[2]])?);
    }
    let rmax = r.f64("max_inscribed_radius_m")?;
    let boundary = r.bool("touches_boundary")?;
    Ok((0..r.rows())
        .map(|i| GrainProps {
            id: id[i],
            voxel_count: voxel_count[i],
            volume_m3: volume[i],
            mass_kg: mass[i],
            center_of_mass_m: com[i],
            inertia_kg_m2: [inertia[0][i], inertia[1][i], inertia[2][i]],
            principal_moments_kg_m2: moments[i],
            principal_axes: [axes[0][i], axes[1][i], axes[2][i]],
            max_inscribed_radius_m: rmax[i],
            touches_boundary: boundary[i],
        })
        .collect())
}

pub(crate) fn bonds_table<'py>(py: Python<'py>, b: &[Bond]) -> PyResult<Bound<'py, PyDict>> {
    let mut t = Table::new(py)
        .col("a", b.iter().map(|x| x.a).collect())?
        .col("b", b.iter().map(|x| x.b).collect())?
        .col("area_m2", b.iter().map(|x| x.area_m2).collect())?;
    for (c, axis) in ["x", "y", "z"].iter().enumerate() {
        t = t.col(
            &format!("centroid_{axis}_m"),
            b.iter().map(|x| x.centroid_m[c]).collect(),
        )?;
    }
    for (c, axis) in ["x", "y", "z"].iter().enumerate() {
        t = t.col(
            &format!("normal_{axis}"),
            b.iter().map(|x| x.normal[c]).collect(),
        )?;
    }
    Ok(
        t.col("neck_radius_m", b.iter().map(|x| x.neck_radius_m).collect())?
            .done(),
    )
}

pub(crate) fn read_bonds(table: &Bound<'_, PyAny>) -> PyResult<Vec<Bond>> {
    let mut r = ColumnReader::new(table, "bond table");
    let a = r.u32("a")?;
    let b = r.u32("b")?;
    let area = r.f64("area_m2")?;
    let centroid = r.xyz(["centroid_x_m", "centroid_y_m", "centroid_z_m"])?;
    let normal = r.xyz(["normal_x", "normal_y", "normal_z"])?;
    let neck = r.f64("neck_radius_m")?;
    Ok((0..r.rows())
        .map(|i| Bond {
            a: a[i],
            b: b[i],
            area_m2: area[i],
            centroid_m: centroid[i],
            normal: normal[i],
            neck_radius_m: neck[i],
        })
        .collect())
}

pub(crate) fn packing_tables<'py>(py: Python<'py>, p: &Packing) -> PyResult<Bound<'py, PyDict>> {
    let s = &p.spheres;
    let spheres = Table::new(py)
        .col("x_m", s.iter().map(|x| x.center_m[0]).collect())?
        .col("y_m", s.iter().map(|x| x.center_m[1]).collect())?
        .col("z_m", s.iter().map(|x| x.center_m[2]).collect())?
        .col("r_m", s.iter().map(|x| x.radius_m).collect())?
        .col("clump", s.iter().map(|x| x.clump).collect())?
        .done();
    let c = &p.clumps;
    let mut clumps = Table::new(py)
        .col("id", c.iter().map(|x| x.id).collect())?
        .col("mass_kg", c.iter().map(|x| x.mass_kg).collect())?;
    for (k, axis) in ["x", "y", "z"].iter().enumerate() {
        clumps = clumps.col(
            &format!("com_{axis}_m"),
            c.iter().map(|x| x.center_of_mass_m[k]).collect(),
        )?;
    }
    for k in 0..3 {
        clumps = clumps.col(
            &format!("i{}_kg_m2", k + 1),
            c.iter().map(|x| x.principal_moments_kg_m2[k]).collect(),
        )?;
    }
    for k in 0..3 {
        for (j, axis) in ["x", "y", "z"].iter().enumerate() {
            clumps = clumps.col(
                &format!("a{}_{axis}", k + 1),
                c.iter().map(|x| x.principal_axes[k][j]).collect(),
            )?;
        }
    }
    let b = &p.bonds;
    let bonds = Table::new(py)
        .col("clump_a", b.iter().map(|x| x.a).collect())?
        .col("clump_b", b.iter().map(|x| x.b).collect())?
        .col("area_m2", b.iter().map(|x| x.area_m2).collect())?
        .done();
    let pairs: Vec<(u32, u32, u32, u32)> = b
        .iter()
        .flat_map(|x| x.sphere_pairs.iter().map(move |(i, j)| (x.a, x.b, *i, *j)))
        .collect();
    let bond_pairs = Table::new(py)
        .col("clump_a", pairs.iter().map(|x| x.0).collect())?
        .col("clump_b", pairs.iter().map(|x| x.1).collect())?
        .col("sphere_i", pairs.iter().map(|x| x.2).collect())?
        .col("sphere_j", pairs.iter().map(|x| x.3).collect())?
        .done();
    let lost = Table::new(py)
        .col("clump_a", p.lost_bonds.iter().map(|x| x.0).collect())?
        .col("clump_b", p.lost_bonds.iter().map(|x| x.1).collect())?
        .done();
    let d = PyDict::new(py);
    d.set_item("spheres", spheres)?;
    d.set_item("bonds", bonds)?;
    d.set_item("clumps", clumps.done())?;
    d.set_item("bond_pairs", bond_pairs)?;
    d.set_item("lost_bonds", lost)?;
    Ok(d)
}

pub(crate) fn read_spheres(t: &Bound<'_, PyAny>) -> PyResult<Vec<Sphere>> {
    let mut r = ColumnReader::new(t, "sphere table");
    let c = r.xyz(["x_m", "y_m", "z_m"])?;
    let rad = r.f64("r_m")?;
    let clump = r.u32("clump")?;
    Ok((0..r.rows())
        .map(|i| Sphere {
            center_m: c[i],
            radius_m: rad[i],
            clump: clump[i],
        })
        .collect())
}

/// The full packing of a `pack` result (all five tables), checked.
pub(crate) fn read_packing(p: &Bound<'_, PyAny>) -> PyResult<Packing> {
    let get = |k: &str| {
        p.get_item(k).map_err(|_| {
            PyValueError::new_err(format!(
                "packing: missing table `{k}` (expected the dict `snowpen.pack` returns)"
            ))
        })
    };
    let spheres = read_spheres(&get("spheres")?)?;
    let mut r = ColumnReader::new(&get("clumps")?, "clump table");
    let id = r.u32("id")?;
    let mass = r.f64("mass_kg")?;
    let com = r.xyz(["com_x_m", "com_y_m", "com_z_m"])?;
    let moments = r.xyz(["i1_kg_m2", "i2_kg_m2", "i3_kg_m2"])?;
    let axes: Vec<Vec<[f64; 3]>> = (1..=3)
        .map(|k| r.xyz([&format!("a{k}_x"), &format!("a{k}_y"), &format!("a{k}_z")]))
        .collect::<PyResult<_>>()?;
    let clumps = (0..r.rows())
        .map(|i| Clump {
            id: id[i],
            mass_kg: mass[i],
            center_of_mass_m: com[i],
            principal_moments_kg_m2: moments[i],
            principal_axes: [axes[0][i], axes[1][i], axes[2][i]],
        })
        .collect();
    let mut r = ColumnReader::new(&get("bonds")?, "packing bond table");
    let (a, b, area) = (r.u32("clump_a")?, r.u32("clump_b")?, r.f64("area_m2")?);
    let mut r = ColumnReader::new(&get("bond_pairs")?, "bond pair table");
    let (pa, pb) = (r.u32("clump_a")?, r.u32("clump_b")?);
    let (si, sj) = (r.u32("sphere_i")?, r.u32("sphere_j")?);
    let mut pairs: std::collections::BTreeMap<(u32, u32), Vec<(u32, u32)>> = Default::default();
    for k in 0..pa.len() {
        pairs
            .entry((pa[k], pb[k]))
            .or_default()
            .push((si[k], sj[k]));
    }
    let bonds = (0..a.len())
        .map(|k| PackingBond {
            a: a[k],
            b: b[k],
            area_m2: area[k],
            sphere_pairs: pairs.remove(&(a[k], b[k])).unwrap_or_default(),
        })
        .collect();
    if let Some(((x, y), _)) = pairs.into_iter().next() {
        return Err(PyValueError::new_err(format!(
            "packing: bond_pairs lists the bond ({x}, {y}), which is not in the bond table"
        )));
    }
    let mut r = ColumnReader::new(&get("lost_bonds")?, "lost bond table");
    let (la, lb) = (r.u32("clump_a")?, r.u32("clump_b")?);
    let packing = Packing {
        spheres,
        clumps,
        bonds,
        lost_bonds: la.into_iter().zip(lb).collect(),
    };
    snowpen_packing::io::check_packing(&packing, Path::new("packing (Python tables)"))
        .or_param()?;
    Ok(packing)
}

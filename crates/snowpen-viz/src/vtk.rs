//! VTK XML output for ParaView: `UnstructuredGrid` (`.vtu`, ASCII) snapshots and `.pvd` time
//! series, with a parser for exactly what is written here (round-trip tests).
//!
//! A penetration snapshot is three grids (files `<name>_spheres_<k>.vtu`, `_bonds_`, `_probe_`):
//! - spheres: one `VTK_VERTEX` cell per sphere; point data `radius_m`, `clump_id`,
//!   `velocity_m_per_s` (3 components) — use ParaView's *Glyph* filter (sphere, scale by radius);
//! - bonds: one `VTK_LINE` cell per bonded sphere pair between the two sphere centres; cell data
//!   `force_n` (magnitude of the contact force) and `state` (0 intact, 1 broken);
//! - probe: its surface as `VTK_TRIANGLE` cells.
//!
//! Floats are written with Rust's shortest round-trip formatting, so a parse gives the same bits.

use crate::error::{Result, VizError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// VTK cell type: a single point.
pub const VTK_VERTEX: u8 = 1;
/// VTK cell type: a two-point line.
pub const VTK_LINE: u8 = 3;
/// VTK cell type: a triangle.
pub const VTK_TRIANGLE: u8 = 5;

/// A named data array attached to points or cells.
#[derive(Debug, Clone, PartialEq)]
pub struct DataArray {
    /// Array name (with unit).
    pub name: String,
    /// Components per tuple (1 scalar, 3 vector).
    pub components: usize,
    /// Values, tuple-major; written as `Float64`, or as `Int32` when `integer` is set.
    pub values: Vec<f64>,
    /// Write as `Int32` (values must be integral).
    pub integer: bool,
}

/// An unstructured grid: points, cells of one or several VTK types, point and cell data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UnstructuredGrid {
    /// Point coordinates [m].
    pub points: Vec<[f64; 3]>,
    /// Cells: (VTK cell type, point indices).
    pub cells: Vec<(u8, Vec<u32>)>,
    /// Arrays with one tuple per point.
    pub point_data: Vec<DataArray>,
    /// Arrays with one tuple per cell.
    pub cell_data: Vec<DataArray>,
}

fn write_array(out: &mut String, a: &DataArray) {
    let ty = if a.integer { "Int32" } else { "Float64" };
    let _ = write!(
        out,
        "        <DataArray type=\"{ty}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"ascii\">\n          ",
        a.name, a.components
    );
    for (i, v) in a.values.iter().enumerate() {
        if i > 0 {
            out.push(' ');
        }
        if a.integer {
            let _ = write!(out, "{}", *v as i64);
        } else {
            let _ = write!(out, "{v}");
        }
    }
    out.push_str("\n        </DataArray>\n");
}

impl UnstructuredGrid {
    /// Checks array lengths against the point and cell counts.
    pub fn check(&self) -> std::result::Result<(), String> {
        let np = self.points.len();
        for (_, conn) in &self.cells {
            if let Some(&i) = conn.iter().find(|&&i| i as usize >= np) {
                return Err(format!("cell references point {i} of {np}"));
            }
        }
        for (set, n) in [(&self.point_data, np), (&self.cell_data, self.cells.len())] {
            for a in set {
                if a.components == 0 || a.values.len() != n * a.components {
                    return Err(format!(
                        "array {} has {} values, expected {} × {}",
                        a.name,
                        a.values.len(),
                        n,
                        a.components
                    ));
                }
            }
        }
        Ok(())
    }

    /// The XML text of a `.vtu` file.
    pub fn to_vtu_string(&self) -> String {
        let mut s = String::new();
        s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n");
        let _ = writeln!(
            s,
            "    <Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
            self.points.len(),
            self.cells.len()
        );
        s.push_str("      <PointData>\n");
        for a in &self.point_data {
            write_array(&mut s, a);
        }
        s.push_str("      </PointData>\n      <CellData>\n");
        for a in &self.cell_data {
            write_array(&mut s, a);
        }
        s.push_str("      </CellData>\n      <Points>\n");
        write_array(
            &mut s,
            &DataArray {
                name: "Points".into(),
                components: 3,
                values: self.points.iter().flatten().copied().collect(),
                integer: false,
            },
        );
        s.push_str("      </Points>\n      <Cells>\n");
        let mut offsets = Vec::with_capacity(self.cells.len());
        let mut acc = 0usize;
        for (_, c) in &self.cells {
            acc += c.len();
            offsets.push(acc as f64);
        }
        for a in [
            DataArray {
                name: "connectivity".into(),
                components: 1,
                values: self
                    .cells
                    .iter()
                    .flat_map(|(_, c)| c.iter().map(|&i| i as f64))
                    .collect(),
                integer: true,
            },
            DataArray {
                name: "offsets".into(),
                components: 1,
                values: offsets,
                integer: true,
            },
            DataArray {
                name: "types".into(),
                components: 1,
                values: self.cells.iter().map(|(t, _)| *t as f64).collect(),
                integer: true,
            },
        ] {
            write_array(&mut s, &a);
        }
        s.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
        s
    }

    /// Writes the grid to `path` (after [`Self::check`]).
    pub fn write_vtu(&self, path: &Path) -> Result<()> {
        self.check().map_err(|message| VizError::BadVtk {
            path: path.to_path_buf(),
            message,
        })?;
        std::fs::write(path, self.to_vtu_string()).map_err(|e| VizError::io(path, e))
    }

    /// Reads a `.vtu` written by [`Self::write_vtu`].
    pub fn read_vtu(path: &Path) -> Result<UnstructuredGrid> {
        let text = std::fs::read_to_string(path).map_err(|e| VizError::io(path, e))?;
        Self::parse_vtu(&text).map_err(|message| VizError::BadVtk {
            path: path.to_path_buf(),
            message,
        })
    }

    /// Parses the XML text of a `.vtu` file written by this module.
    pub fn parse_vtu(text: &str) -> std::result::Result<UnstructuredGrid, String> {
        let piece = tag_attrs(text, "Piece").ok_or("no <Piece> element")?;
        let np: usize = attr(&piece, "NumberOfPoints")?
            .parse()
            .map_err(|_| "bad NumberOfPoints")?;
        let nc: usize = attr(&piece, "NumberOfCells")?
            .parse()
            .map_err(|_| "bad NumberOfCells")?;
        let section = |name: &str| -> std::result::Result<Vec<DataArray>, String> {
            let open = format!("<{name}>");
            let close = format!("</{name}>");
            let Some(a) = text.find(&open) else {
                return Ok(Vec::new());
            };
            let b = text[a..].find(&close).ok_or(format!("unclosed <{name}>"))? + a;
            parse_arrays(&text[a + open.len()..b])
        };
        let pd = section("PointData")?;
        let cd = section("CellData")?;
        let pts = section("Points")?;
        let cells = section("Cells")?;
        let p = pts.first().ok_or("no Points array")?;
        if p.components != 3 || p.values.len() != 3 * np {
            return Err(format!(
                "Points holds {} values, expected 3 × {np}",
                p.values.len()
            ));
        }
        let points = p
            .values
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let get = |n: &str| {
            cells
                .iter()
                .find(|a| a.name == n)
                .ok_or(format!("no {n} array"))
        };
        let (conn, offs, types) = (get("connectivity")?, get("offsets")?, get("types")?);
        if offs.values.len() != nc || types.values.len() != nc {
            return Err(format!(
                "offsets/types lengths differ from NumberOfCells {nc}"
            ));
        }
        let mut out_cells = Vec::with_capacity(nc);
        let mut start = 0usize;
        for (o, t) in offs.values.iter().zip(&types.values) {
            let end = *o as usize;
            if end < start || end > conn.values.len() {
                return Err(format!("offset {end} out of range"));
            }
            out_cells.push((
                *t as u8,
                conn.values[start..end].iter().map(|&v| v as u32).collect(),
            ));
            start = end;
        }
        let g = UnstructuredGrid {
            points,
            cells: out_cells,
            point_data: pd,
            cell_data: cd,
        };
        g.check()?;
        Ok(g)
    }

    /// The point-data array named `name`, if any.
    pub fn point_array(&self, name: &str) -> Option<&DataArray> {
        self.point_data.iter().find(|a| a.name == name)
    }

    /// The cell-data array named `name`, if any.
    pub fn cell_array(&self, name: &str) -> Option<&DataArray> {
        self.cell_data.iter().find(|a| a.name == name)
    }
}

fn tag_attrs(text: &str, tag: &str) -> Option<String> {
    let open = format!("<{tag} ");
    let a = text.find(&open)? + open.len();
    let b = text[a..].find('>')? + a;
    Some(text[a..b].to_string())
}

fn attr(attrs: &str, name: &str) -> std::result::Result<String, String> {
    let key = format!("{name}=\"");
    let a = attrs
        .find(&key)
        .ok_or(format!("attribute {name} missing"))?
        + key.len();
    let b = attrs[a..]
        .find('"')
        .ok_or(format!("attribute {name} unterminated"))?
        + a;
    Ok(attrs[a..b].to_string())
}

fn parse_arrays(section: &str) -> std::result::Result<Vec<DataArray>, String> {
    let mut out = Vec::new();
    let mut rest = section;
    while let Some(a) = rest.find("<DataArray ") {
        let head_end = rest[a..].find('>').ok_or("unterminated <DataArray")? + a;
        let head = &rest[a + "<DataArray ".len()..head_end];
        let body_end = rest[head_end..]
            .find("</DataArray>")
            .ok_or("unclosed DataArray")?
            + head_end;
        let body = &rest[head_end + 1..body_end];
        let name = attr(head, "Name")?;
        let integer = attr(head, "type")? != "Float64";
        let components = attr(head, "NumberOfComponents")
            .ok()
            .map(|c| {
                c.parse::<usize>()
                    .map_err(|_| format!("bad NumberOfComponents in {name}"))
            })
            .transpose()?
            .unwrap_or(1);
        if attr(head, "format")? != "ascii" {
            return Err(format!("array {name}: only ascii format is supported"));
        }
        let values = body
            .split_ascii_whitespace()
            .map(|t| {
                t.parse::<f64>()
                    .map_err(|_| format!("array {name}: `{t}` is not a number"))
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        out.push(DataArray {
            name,
            components,
            values,
            integer,
        });
        rest = &rest[body_end + "</DataArray>".len()..];
    }
    Ok(out)
}

/// One sphere of a snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapshotSphere {
    /// Centre [m].
    pub center_m: [f64; 3],
    /// Radius [m].
    pub radius_m: f64,
    /// Clump id.
    pub clump_id: u32,
    /// Velocity [m/s].
    pub velocity_m_per_s: [f64; 3],
}

/// One bonded sphere pair of a snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapshotBond {
    /// Index of the first sphere in the snapshot's sphere list.
    pub sphere_a: u32,
    /// Index of the second sphere.
    pub sphere_b: u32,
    /// Magnitude of the contact force [N] (0 when broken and apart).
    pub force_n: f64,
    /// True once the bond has broken.
    pub broken: bool,
}

/// A triangulated surface (the probe) [m].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriSurface {
    /// Vertices [m].
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

/// Sphere grid (see the module docs).
pub fn spheres_grid(spheres: &[SnapshotSphere]) -> UnstructuredGrid {
    UnstructuredGrid {
        points: spheres.iter().map(|s| s.center_m).collect(),
        cells: (0..spheres.len() as u32)
            .map(|i| (VTK_VERTEX, vec![i]))
            .collect(),
        point_data: vec![
            DataArray {
                name: "radius_m".into(),
                components: 1,
                values: spheres.iter().map(|s| s.radius_m).collect(),
                integer: false,
            },
            DataArray {
                name: "clump_id".into(),
                components: 1,
                values: spheres.iter().map(|s| s.clump_id as f64).collect(),
                integer: true,
            },
            DataArray {
                name: "velocity_m_per_s".into(),
                components: 3,
                values: spheres.iter().flat_map(|s| s.velocity_m_per_s).collect(),
                integer: false,
            },
        ],
        cell_data: Vec::new(),
    }
}

/// Bond grid: lines between sphere centres (see the module docs).
pub fn bonds_grid(spheres: &[SnapshotSphere], bonds: &[SnapshotBond]) -> UnstructuredGrid {
    UnstructuredGrid {
        points: spheres.iter().map(|s| s.center_m).collect(),
        cells: bonds
            .iter()
            .map(|b| (VTK_LINE, vec![b.sphere_a, b.sphere_b]))
            .collect(),
        point_data: Vec::new(),
        cell_data: vec![
            DataArray {
                name: "force_n".into(),
                components: 1,
                values: bonds.iter().map(|b| b.force_n).collect(),
                integer: false,
            },
            DataArray {
                name: "state".into(),
                components: 1,
                values: bonds.iter().map(|b| b.broken as u8 as f64).collect(),
                integer: true,
            },
        ],
    }
}

/// Probe grid: its triangles.
pub fn surface_grid(s: &TriSurface) -> UnstructuredGrid {
    UnstructuredGrid {
        points: s.vertices.clone(),
        cells: s
            .triangles
            .iter()
            .map(|t| (VTK_TRIANGLE, t.to_vec()))
            .collect(),
        ..Default::default()
    }
}

/// Triangulates a probe: a cone of `half_angle_rad` with its apex at `apex_m`, pointing down
/// (−z), base radius `radius_m`, then a cylinder of the same radius up to `length_m` above the
/// apex. `segments` around the axis.
pub fn probe_surface(
    apex_m: [f64; 3],
    radius_m: f64,
    half_angle_rad: f64,
    length_m: f64,
    segments: usize,
) -> TriSurface {
    let seg = segments.max(3);
    let cone_h = radius_m / half_angle_rad.tan();
    let top = length_m.max(cone_h);
    let mut v = vec![apex_m];
    for ring_z in [cone_h, top] {
        for k in 0..seg {
            let a = k as f64 * std::f64::consts::TAU / seg as f64;
            v.push([
                apex_m[0] + radius_m * a.cos(),
                apex_m[1] + radius_m * a.sin(),
                apex_m[2] + ring_z,
            ]);
        }
    }
    let mut t = Vec::new();
    for k in 0..seg as u32 {
        let (a, b) = (1 + k, 1 + (k + 1) % seg as u32);
        t.push([0, a, b]);
        let (c, d) = (a + seg as u32, b + seg as u32);
        t.push([a, c, b]);
        t.push([b, c, d]);
    }
    TriSurface {
        vertices: v,
        triangles: t,
    }
}

/// One entry of a `.pvd` collection.
#[derive(Debug, Clone, PartialEq)]
pub struct PvdEntry {
    /// Simulated time [s].
    pub time_s: f64,
    /// Part index (0 spheres, 1 bonds, 2 probe by this crate's convention).
    pub part: u32,
    /// File name relative to the `.pvd`.
    pub file: String,
}

/// Writes a `.pvd` collection.
pub fn write_pvd(path: &Path, entries: &[PvdEntry]) -> Result<()> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n",
    );
    for e in entries {
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{}\" group=\"\" part=\"{}\" file=\"{}\"/>",
            e.time_s, e.part, e.file
        );
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    std::fs::write(path, s).map_err(|e| VizError::io(path, e))
}

/// Reads a `.pvd` written by [`write_pvd`].
pub fn read_pvd(path: &Path) -> Result<Vec<PvdEntry>> {
    let text = std::fs::read_to_string(path).map_err(|e| VizError::io(path, e))?;
    let bad = |message: String| VizError::BadVtk {
        path: path.to_path_buf(),
        message,
    };
    let mut out = Vec::new();
    let mut rest = text.as_str();
    while let Some(a) = rest.find("<DataSet ") {
        let b = rest[a..]
            .find("/>")
            .ok_or_else(|| bad("unterminated <DataSet".into()))?
            + a;
        let attrs = &rest[a + 9..b];
        let time_s = attr(attrs, "timestep")
            .map_err(bad)?
            .parse()
            .map_err(|_| bad("bad timestep".into()))?;
        let part = attr(attrs, "part")
            .map_err(bad)?
            .parse()
            .map_err(|_| bad("bad part".into()))?;
        let file = attr(attrs, "file").map_err(bad)?;
        out.push(PvdEntry { time_s, part, file });
        rest = &rest[b + 2..];
    }
    Ok(out)
}

/// Writes a snapshot as three `.vtu` files in `dir` named `<prefix>_{spheres,bonds,probe}_<index>.vtu`
/// and returns the `.pvd` entries for it.
pub fn write_snapshot(
    dir: &Path,
    prefix: &str,
    index: usize,
    time_s: f64,
    spheres: &[SnapshotSphere],
    bonds: &[SnapshotBond],
    probe: Option<&TriSurface>,
) -> Result<(Vec<PathBuf>, Vec<PvdEntry>)> {
    let mut files = Vec::new();
    let mut entries = Vec::new();
    let mut grids = vec![
        ("spheres", 0u32, spheres_grid(spheres)),
        ("bonds", 1, bonds_grid(spheres, bonds)),
    ];
    if let Some(p) = probe {
        grids.push(("probe", 2, surface_grid(p)));
    }
    for (kind, part, g) in grids {
        let name = format!("{prefix}_{kind}_{index:05}.vtu");
        let path = dir.join(&name);
        g.write_vtu(&path)?;
        files.push(path);
        entries.push(PvdEntry {
            time_s,
            part,
            file: name,
        });
    }
    Ok((files, entries))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vtu_and_pvd_round_trip_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let spheres: Vec<SnapshotSphere> = (0..7)
            .map(|i| SnapshotSphere {
                center_m: [i as f64 * 1.1e-4, 0.1 / 3.0, -(i as f64).sqrt() * 1e-5],
                radius_m: 5e-5 + i as f64 * 1e-7,
                clump_id: i / 2,
                velocity_m_per_s: [1e-3 / (i as f64 + 1.0), -0.02, 0.0],
            })
            .collect();
        let bonds = vec![
            SnapshotBond {
                sphere_a: 0,
                sphere_b: 2,
                force_n: 1.0 / 7.0,
                broken: false,
            },
            SnapshotBond {
                sphere_a: 3,
                sphere_b: 6,
                force_n: 0.0,
                broken: true,
            },
        ];
        let probe = probe_surface([0.0, 0.0, 1e-3], 6.25e-4, 30f64.to_radians(), 3e-3, 12);
        let (files, entries) =
            write_snapshot(dir.path(), "run", 3, 0.125, &spheres, &bonds, Some(&probe)).unwrap();
        assert_eq!(files.len(), 3);
        let s = UnstructuredGrid::read_vtu(&files[0]).unwrap();
        assert_eq!(s, spheres_grid(&spheres));
        assert_eq!(
            s.point_array("radius_m").unwrap().values[6],
            spheres[6].radius_m
        );
        let b = UnstructuredGrid::read_vtu(&files[1]).unwrap();
        assert_eq!(b, bonds_grid(&spheres, &bonds));
        assert_eq!(b.cell_array("state").unwrap().values, vec![0.0, 1.0]);
        let p = UnstructuredGrid::read_vtu(&files[2]).unwrap();
        assert_eq!(p.cells.len(), 36);
        assert!(p
            .cells
            .iter()
            .all(|(t, c)| *t == VTK_TRIANGLE && c.len() == 3));
        let pvd = dir.path().join("run.pvd");
        write_pvd(&pvd, &entries).unwrap();
        assert_eq!(read_pvd(&pvd).unwrap(), entries);
    }

    #[test]
    fn malformed_vtu_is_a_clear_error() {
        let g = spheres_grid(&[SnapshotSphere {
            center_m: [0.0; 3],
            radius_m: 1.0,
            clump_id: 0,
            velocity_m_per_s: [0.0; 3],
        }]);
        let text = g
            .to_vtu_string()
            .replace("NumberOfPoints=\"1\"", "NumberOfPoints=\"2\"");
        let e = UnstructuredGrid::parse_vtu(&text).unwrap_err();
        assert!(e.contains("Points holds 3 values"), "{e}");
        let mut bad = g.clone();
        bad.cells[0].1[0] = 5;
        assert!(bad.check().unwrap_err().contains("point 5"));
    }
}

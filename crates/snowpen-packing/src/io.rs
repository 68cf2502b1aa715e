//! Packing files: the plain external CSV form and the full packing directory of the cache.
//!
//! # External CSV form (packings made by other tools, and ours for them)
//! - spheres file, header `x_m,y_m,z_m,r_m,clump`: centre [m] (|x|, |y|, |z| ≤
//!   [`MAX_COORDINATE_M`]), radius [m] (within [`RADIUS_RANGE_M`]), clump id (u32).
//! - bonds file, header `clump_a,clump_b,area_m2`: two distinct clump ids of the spheres file and
//!   the bond area [m²] (≥ 0). Each unordered pair at most once; stored with a < b.
//!
//! Reading it ([`read_external_csv`]) makes a full [`Packing`]: spheres grouped by clump (stable:
//! file order within a clump), clump mass/inertia from the voxelised union of each clump's
//! spheres ([`crate::rigid::clump_from_spheres`]), sphere pairs of every bond recomputed with a
//! distance tolerance (no label grid, so no interface test). The tolerance always includes the
//! round-off of the gap ([`ROUND_OFF_ULPS`] ulps of the pair's coordinates and radii), so spheres
//! that exactly touch in the tool that wrote them stay bonded; a user tolerance adds to it.
//! [`BondCounts`] tells how many listed bonds were kept, and [`require_all_bonds`] turns a lost
//! bond into an error.
//!
//! # Packing directory ([`write_packing`] / [`read_packing`])
//! `spheres.csv` and `bonds.csv` (external form) plus `clumps.csv`
//! (`id,mass_kg,com_x_m,com_y_m,com_z_m,i1_kg_m2,i2_kg_m2,i3_kg_m2,` then the three principal
//! axes `a1_x,a1_y,a1_z,a2_x,…,a3_z`), `bond_pairs.csv` (`clump_a,clump_b,sphere_i,sphere_j`, global
//! sphere indices = 0-based rows of spheres.csv) and `lost_bonds.csv` (`clump_a,clump_b`).
//! Floats are written in Rust's shortest round-trip form, so a write → read is exact.

use crate::index::PointIndex;
use crate::rigid::clump_from_spheres;
use crate::PackingError;
use rayon::prelude::*;
use serde::Serialize;
use snowpen_core::{Clump, Packing, PackingBond, Sphere};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};

const SPHERES_HEADER: &str = "x_m,y_m,z_m,r_m,clump";
const BONDS_HEADER: &str = "clump_a,clump_b,area_m2";
const CLUMPS_HEADER: &str = "id,mass_kg,com_x_m,com_y_m,com_z_m,i1_kg_m2,i2_kg_m2,i3_kg_m2,a1_x,a1_y,a1_z,a2_x,a2_y,a2_z,a3_x,a3_y,a3_z";
const PAIRS_HEADER: &str = "clump_a,clump_b,sphere_i,sphere_j";
const LOST_HEADER: &str = "clump_a,clump_b";

/// One parsed CSV file: header names and rows of `(line number, fields)`.
struct Table {
    path: PathBuf,
    columns: Vec<&'static str>,
    rows: Vec<(u64, Vec<String>)>,
}

impl Table {
    fn read(path: &Path, header: &'static str) -> Result<Self, PackingError> {
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_path(path)
            .map_err(|e| csv_err(path, e))?;
        let found = rdr
            .headers()
            .map_err(|e| csv_err(path, e))?
            .iter()
            .collect::<Vec<_>>()
            .join(",");
        if found != header {
            return Err(PackingError::CsvHeader {
                path: path.to_path_buf(),
                expected: header,
                found,
            });
        }
        let columns: Vec<&'static str> = header.split(',').collect();
        let mut rows = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| csv_err(path, e))?;
            let line = rec.position().map(|p| p.line()).unwrap_or(0);
            if rec.len() != columns.len() {
                return Err(PackingError::Csv {
                    path: path.to_path_buf(),
                    line,
                    column: columns[rec.len().min(columns.len() - 1)].to_string(),
                    message: format!("expected {} fields, found {}", columns.len(), rec.len()),
                });
            }
            rows.push((line, rec.iter().map(str::to_string).collect()));
        }
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            rows,
        })
    }

    fn err(&self, line: u64, col: usize, message: impl Into<String>) -> PackingError {
        PackingError::Csv {
            path: self.path.clone(),
            line,
            column: self.columns[col].to_string(),
            message: message.into(),
        }
    }

    fn f64_at(&self, row: &(u64, Vec<String>), col: usize) -> Result<f64, PackingError> {
        let v: f64 = row.1[col]
            .parse()
            .map_err(|_| self.err(row.0, col, format!("`{}` is not a number", row.1[col])))?;
        if !v.is_finite() {
            return Err(self.err(row.0, col, format!("`{}` is not finite", row.1[col])));
        }
        Ok(v)
    }

    fn u32_at(&self, row: &(u64, Vec<String>), col: usize) -> Result<u32, PackingError> {
        row.1[col].parse().map_err(|_| {
            self.err(
                row.0,
                col,
                format!("`{}` is not a non-negative integer (u32)", row.1[col]),
            )
        })
    }
}

fn csv_err(path: &Path, e: csv::Error) -> PackingError {
    let line = e.position().map(|p| p.line()).unwrap_or(0);
    match e.into_kind() {
        csv::ErrorKind::Io(source) => PackingError::Io {
            path: path.to_path_buf(),
            source,
        },
        other => PackingError::Csv {
            path: path.to_path_buf(),
            line,
            column: String::new(),
            message: format!("{other:?}"),
        },
    }
}

/// Largest coordinate magnitude a spheres file may hold [m] (a snow sample is centimetres).
pub const MAX_COORDINATE_M: f64 = 1e3;

/// Range of the sphere radius a spheres file may hold [m]: 1 nm to 1 m.
pub const RADIUS_RANGE_M: (f64, f64) = (1e-9, 1.0);

fn read_spheres(path: &Path) -> Result<Vec<Sphere>, PackingError> {
    let t = Table::read(path, SPHERES_HEADER)?;
    let mut out = Vec::with_capacity(t.rows.len());
    for row in &t.rows {
        let r = t.f64_at(row, 3)?;
        if r <= 0.0 {
            return Err(t.err(row.0, 3, format!("radius must be > 0, found {r}")));
        }
        if !(RADIUS_RANGE_M.0..=RADIUS_RANGE_M.1).contains(&r) {
            return Err(t.err(
                row.0,
                3,
                format!(
                    "radius {r} m is outside {} .. {} m (a unit mix-up?)",
                    RADIUS_RANGE_M.0, RADIUS_RANGE_M.1
                ),
            ));
        }
        let mut c = [0.0; 3];
        for (k, v) in c.iter_mut().enumerate() {
            *v = t.f64_at(row, k)?;
            if v.abs() > MAX_COORDINATE_M {
                return Err(t.err(
                    row.0,
                    k,
                    format!("coordinate {v} m is outside ±{MAX_COORDINATE_M} m"),
                ));
            }
        }
        out.push(Sphere {
            center_m: c,
            radius_m: r,
            clump: t.u32_at(row, 4)?,
        });
    }
    if out.is_empty() {
        return Err(PackingError::BadFile {
            path: path.to_path_buf(),
            message: "no sphere".into(),
        });
    }
    Ok(out)
}

/// Reads a bonds file: `(a, b, area)` with a < b, checked against the clump ids `ids`.
fn read_bonds(path: &Path, ids: &BTreeSet<u32>) -> Result<Vec<(u32, u32, f64)>, PackingError> {
    let t = Table::read(path, BONDS_HEADER)?;
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for row in &t.rows {
        let (a, b) = (t.u32_at(row, 0)?, t.u32_at(row, 1)?);
        let area = t.f64_at(row, 2)?;
        for (col, id) in [(0, a), (1, b)] {
            if !ids.contains(&id) {
                return Err(t.err(row.0, col, format!("clump {id} has no sphere")));
            }
        }
        if a == b {
            return Err(t.err(row.0, 1, format!("a bond joins clump {a} to itself")));
        }
        if area < 0.0 {
            return Err(t.err(row.0, 2, format!("area must be ≥ 0, found {area}")));
        }
        let key = (a.min(b), a.max(b));
        if !seen.insert(key) {
            return Err(t.err(row.0, 0, format!("bond {key:?} listed twice")));
        }
        out.push((key.0, key.1, area));
    }
    out.sort_by_key(|x| (x.0, x.1));
    Ok(out)
}

fn group(spheres: &[Sphere]) -> BTreeMap<u32, std::ops::Range<usize>> {
    let mut ranges = BTreeMap::new();
    let mut start = 0;
    for i in 1..=spheres.len() {
        if i == spheres.len() || spheres[i].clump != spheres[start].clump {
            ranges.insert(spheres[start].clump, start..i);
            start = i;
        }
    }
    ranges
}

/// Round-off allowance of a gap, in units of the f64 epsilon times the pair's scale
/// `max|c_i| + max|c_j| + r_i + r_j` (coordinates and radii in metres): a gap computed from
/// coordinates and radii each rounded once (writing them) and a distance rounded a few times
/// (differences, squares, sum, square root) is off by at most a few ulps of that scale.
pub const ROUND_OFF_ULPS: f64 = 8.0;

/// The gap `|c_i − c_j| − r_i − r_j` [m] and its round-off allowance [m].
fn gap_and_slack(a: &Sphere, b: &Sphere) -> (f64, f64) {
    let d: Vec<f64> = (0..3).map(|k| b.center_m[k] - a.center_m[k]).collect();
    let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let max_abs = |c: &[f64; 3]| c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let scale = max_abs(&a.center_m) + max_abs(&b.center_m) + a.radius_m + b.radius_m;
    (
        dist - a.radius_m - b.radius_m,
        ROUND_OFF_ULPS * f64::EPSILON * scale,
    )
}

/// Sphere pairs `(i in a, j in b)` (global indices, sorted) of every listed bond, in the order
/// of `bonds`: gap ≤ `tolerance_m` + round-off allowance.
fn external_bond_pairs(
    s: &[Sphere],
    ranges: &BTreeMap<u32, std::ops::Range<usize>>,
    bonds: &[(u32, u32, f64)],
    tolerance_m: f64,
) -> Vec<Vec<(u32, u32)>> {
    bonds
        .par_iter()
        .map(|&(a, b, _)| {
            let (ra, rb) = (ranges[&a].clone(), ranges[&b].clone());
            let centres: Vec<[f64; 3]> = s[rb.clone()].iter().map(|x| x.center_m).collect();
            let index = PointIndex::new(&centres);
            let r_max_b = s[rb.clone()].iter().map(|x| x.radius_m).fold(0.0, f64::max);
            let c_max_b = centres.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            let mut pairs = Vec::new();
            for i in ra {
                let si = &s[i];
                let c_max_i = si.center_m.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                // Search radius: largest centre distance any pair could be accepted at.
                let slack_max =
                    ROUND_OFF_ULPS * f64::EPSILON * (c_max_i + c_max_b + si.radius_m + r_max_b);
                let reach = (si.radius_m + r_max_b + tolerance_m + slack_max) * (1.0 + 1e-12);
                for k in index.within(&si.center_m, reach) {
                    let j = rb.start + k as usize;
                    let (gap, slack) = gap_and_slack(si, &s[j]);
                    if gap <= tolerance_m + slack {
                        pairs.push((i as u32, j as u32));
                    }
                }
            }
            pairs.sort_unstable();
            pairs
        })
        .collect()
}

/// Reads a packing in the external CSV form (see the module docs). `bonds` may be `None`
/// (no bond). `tolerance_m`: sphere pairs of a bond are those with gap ≤ tolerance [m] plus the
/// round-off allowance ([`ROUND_OFF_ULPS`]). A listed bond without any pair goes to
/// `lost_bonds`; see [`require_all_bonds`].
pub fn read_external_csv(
    spheres: &Path,
    bonds: Option<&Path>,
    tolerance_m: f64,
) -> Result<Packing, PackingError> {
    if !(tolerance_m.is_finite() && tolerance_m >= 0.0) {
        return Err(PackingError::BadParam {
            name: "tolerance_m",
            value: tolerance_m,
            expected: "a finite number ≥ 0 (metres)",
        });
    }
    let mut s = read_spheres(spheres)?;
    s.sort_by_key(|x| x.clump); // stable: file order within a clump
    let ranges = group(&s);
    let ids: BTreeSet<u32> = ranges.keys().copied().collect();
    let bond_list = match bonds {
        Some(p) => read_bonds(p, &ids)?,
        None => Vec::new(),
    };
    let list: Vec<(&u32, &std::ops::Range<usize>)> = ranges.iter().collect();
    let clumps: Vec<Clump> = list
        .par_iter()
        .map(|(&id, r)| clump_from_spheres(id, &s[(*r).clone()]))
        .collect();
    let found = external_bond_pairs(&s, &ranges, &bond_list, tolerance_m);
    let (mut with, mut lost) = (Vec::new(), Vec::new());
    for ((a, b, area), sphere_pairs) in bond_list.into_iter().zip(found) {
        if sphere_pairs.is_empty() {
            lost.push((a, b));
        } else {
            with.push(PackingBond {
                a,
                b,
                area_m2: area,
                sphere_pairs,
            });
        }
    }
    Ok(Packing {
        spheres: s,
        clumps,
        bonds: with,
        lost_bonds: lost,
    })
}

/// How many bonds of a packing were listed, kept (found ≥ 1 sphere pair) and lost, and their
/// sphere-pair contacts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BondCounts {
    /// Bonds listed (kept + lost).
    pub listed: usize,
    /// Bonds with at least one sphere pair.
    pub kept: usize,
    /// Bonds without a sphere pair.
    pub lost: usize,
    /// Sphere pairs over all kept bonds.
    pub contacts: usize,
    /// Mean sphere pairs per kept bond (0 without bonds).
    pub contacts_per_bond: f64,
}

impl BondCounts {
    /// Counts the bonds of `packing`.
    pub fn of(packing: &Packing) -> Self {
        let kept = packing.bonds.len();
        let contacts: usize = packing.bonds.iter().map(|b| b.sphere_pairs.len()).sum();
        BondCounts {
            listed: kept + packing.lost_bonds.len(),
            kept,
            lost: packing.lost_bonds.len(),
            contacts,
            contacts_per_bond: if kept == 0 {
                0.0
            } else {
                contacts as f64 / kept as f64
            },
        }
    }
}

/// An error naming the bonds file and the first lost bonds if any listed bond of `packing`
/// found no sphere pair.
pub fn require_all_bonds(packing: &Packing, bonds_file: &Path) -> Result<(), PackingError> {
    if packing.lost_bonds.is_empty() {
        return Ok(());
    }
    let c = BondCounts::of(packing);
    let first: Vec<String> = packing
        .lost_bonds
        .iter()
        .take(5)
        .map(|(a, b)| format!("({a}, {b})"))
        .collect();
    Err(PackingError::BadFile {
        path: bonds_file.to_path_buf(),
        message: format!(
            "{} of {} listed bonds find no sphere pair within the bond tolerance (first: {}{}); \
             the clumps of such a bond do not touch",
            c.lost,
            c.listed,
            first.join(", "),
            if c.lost > 5 { ", …" } else { "" }
        ),
    })
}

/// Checks the invariants every packing this module returns must hold: finite spheres with
/// r > 0 grouped by ascending clump id; one clump per id with finite mass > 0, finite centre
/// and moments ≥ 0; bonds `a < b` between existing clumps with a finite area ≥ 0 and sphere
/// pairs of spheres of those clumps; lost bonds between existing clumps. `what` names the
/// packing in the error.
pub fn check_packing(p: &Packing, what: &Path) -> Result<(), PackingError> {
    let bad = |message: String| {
        Err(PackingError::BadFile {
            path: what.to_path_buf(),
            message,
        })
    };
    for (i, s) in p.spheres.iter().enumerate() {
        if !(s.center_m.iter().all(|v| v.is_finite()) && s.radius_m.is_finite() && s.radius_m > 0.0)
        {
            return bad(format!("sphere {i} is not finite with r > 0: {s:?}"));
        }
        if i > 0 && s.clump < p.spheres[i - 1].clump {
            return bad(format!("sphere {i} breaks the grouping by clump"));
        }
    }
    let ranges = group(&p.spheres);
    if ranges.len() != p.clumps.len() {
        return bad(format!(
            "{} clumps for {} clump ids of the spheres",
            p.clumps.len(),
            ranges.len()
        ));
    }
    for c in &p.clumps {
        let finite = c.center_of_mass_m.iter().all(|v| v.is_finite())
            && c.principal_moments_kg_m2
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0)
            && c.principal_axes.iter().flatten().all(|v| v.is_finite());
        if !(ranges.contains_key(&c.id) && c.mass_kg.is_finite() && c.mass_kg > 0.0 && finite) {
            return bad(format!("clump {} is invalid: {c:?}", c.id));
        }
    }
    for b in &p.bonds {
        if !(b.a < b.b && ranges.contains_key(&b.a) && ranges.contains_key(&b.b)) {
            return bad(format!("bond ({}, {}) is invalid", b.a, b.b));
        }
        if !(b.area_m2.is_finite() && b.area_m2 >= 0.0) || b.sphere_pairs.is_empty() {
            return bad(format!("bond ({}, {}): bad area or no pair", b.a, b.b));
        }
        for &(i, j) in &b.sphere_pairs {
            if !(ranges[&b.a].contains(&(i as usize)) && ranges[&b.b].contains(&(j as usize))) {
                return bad(format!("bond ({}, {}): pair ({i}, {j})", b.a, b.b));
            }
        }
    }
    for (a, b) in &p.lost_bonds {
        if !(a < b && ranges.contains_key(a) && ranges.contains_key(b)) {
            return bad(format!("lost bond ({a}, {b}) is invalid"));
        }
    }
    Ok(())
}

fn create(path: &Path) -> Result<std::io::BufWriter<std::fs::File>, PackingError> {
    std::fs::File::create(path)
        .map(std::io::BufWriter::new)
        .map_err(|source| PackingError::Io {
            path: path.to_path_buf(),
            source,
        })
}

fn write_lines(
    path: &Path,
    header: &str,
    lines: impl Iterator<Item = String>,
) -> Result<(), PackingError> {
    let io = |source| PackingError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut w = create(path)?;
    writeln!(w, "{header}").map_err(io)?;
    for l in lines {
        writeln!(w, "{l}").map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Writes the external CSV form: spheres and bonds (area only; sphere pairs are not part of it).
pub fn write_external_csv(
    packing: &Packing,
    spheres: &Path,
    bonds: &Path,
) -> Result<(), PackingError> {
    write_lines(
        spheres,
        SPHERES_HEADER,
        packing.spheres.iter().map(|s| {
            format!(
                "{:?},{:?},{:?},{:?},{}",
                s.center_m[0], s.center_m[1], s.center_m[2], s.radius_m, s.clump
            )
        }),
    )?;
    let mut all: Vec<(u32, u32, f64)> = packing
        .bonds
        .iter()
        .map(|b| (b.a, b.b, b.area_m2))
        .collect();
    // Lost bonds have no area in the artifact; they are not part of the external form.
    all.sort_by_key(|x| (x.0, x.1));
    write_lines(
        bonds,
        BONDS_HEADER,
        all.into_iter()
            .map(|(a, b, area)| format!("{a},{b},{area:?}")),
    )
}

/// Writes the full packing into directory `dir` (created if needed); see the module docs.
pub fn write_packing(dir: &Path, packing: &Packing) -> Result<(), PackingError> {
    std::fs::create_dir_all(dir).map_err(|source| PackingError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    write_external_csv(packing, &dir.join("spheres.csv"), &dir.join("bonds.csv"))?;
    write_lines(
        &dir.join("clumps.csv"),
        CLUMPS_HEADER,
        packing.clumps.iter().map(|c| {
            let mut f = vec![c.id.to_string(), format!("{:?}", c.mass_kg)];
            f.extend(c.center_of_mass_m.iter().map(|v| format!("{v:?}")));
            f.extend(c.principal_moments_kg_m2.iter().map(|v| format!("{v:?}")));
            for ax in &c.principal_axes {
                f.extend(ax.iter().map(|v| format!("{v:?}")));
            }
            f.join(",")
        }),
    )?;
    write_lines(
        &dir.join("bond_pairs.csv"),
        PAIRS_HEADER,
        packing.bonds.iter().flat_map(|b| {
            b.sphere_pairs
                .iter()
                .map(move |(i, j)| format!("{},{},{i},{j}", b.a, b.b))
        }),
    )?;
    write_lines(
        &dir.join("lost_bonds.csv"),
        LOST_HEADER,
        packing.lost_bonds.iter().map(|(a, b)| format!("{a},{b}")),
    )
}

/// Reads a packing directory written by [`write_packing`], checking that the tables agree
/// (clumps ↔ spheres, sphere indices in range and in the right clumps, pairs ↔ bonds).
pub fn read_packing(dir: &Path) -> Result<Packing, PackingError> {
    let spheres_path = dir.join("spheres.csv");
    let spheres = read_spheres(&spheres_path)?;
    for w in spheres.windows(2) {
        if w[1].clump < w[0].clump {
            return Err(PackingError::BadFile {
                path: spheres_path,
                message: format!(
                    "spheres must be grouped by ascending clump id (clump {} after {})",
                    w[1].clump, w[0].clump
                ),
            });
        }
    }
    let ranges = group(&spheres);
    let ids: BTreeSet<u32> = ranges.keys().copied().collect();

    let ct = Table::read(&dir.join("clumps.csv"), CLUMPS_HEADER)?;
    let mut clumps = Vec::new();
    for row in &ct.rows {
        let v: Vec<f64> = (1..17)
            .map(|c| ct.f64_at(row, c))
            .collect::<Result<_, _>>()?;
        let id = ct.u32_at(row, 0)?;
        if !ids.contains(&id) {
            return Err(ct.err(row.0, 0, format!("clump {id} has no sphere")));
        }
        clumps.push(Clump {
            id,
            mass_kg: v[0],
            center_of_mass_m: [v[1], v[2], v[3]],
            principal_moments_kg_m2: [v[4], v[5], v[6]],
            principal_axes: [
                [v[7], v[8], v[9]],
                [v[10], v[11], v[12]],
                [v[13], v[14], v[15]],
            ],
        });
    }
    let clump_ids: BTreeSet<u32> = clumps.iter().map(|c| c.id).collect();
    if clump_ids.len() != clumps.len() || clump_ids != ids {
        return Err(PackingError::BadFile {
            path: dir.join("clumps.csv"),
            message: "clump ids must be unique and match the clumps of spheres.csv".into(),
        });
    }

    let bonds_path = dir.join("bonds.csv");
    let bond_list = read_bonds(&bonds_path, &ids)?;
    let pt = Table::read(&dir.join("bond_pairs.csv"), PAIRS_HEADER)?;
    let mut pairs: BTreeMap<(u32, u32), Vec<(u32, u32)>> = BTreeMap::new();
    for row in &pt.rows {
        let (a, b, i, j) = (
            pt.u32_at(row, 0)?,
            pt.u32_at(row, 1)?,
            pt.u32_at(row, 2)?,
            pt.u32_at(row, 3)?,
        );
        for (col, idx, clump) in [(2, i, a), (3, j, b)] {
            let ok = ranges
                .get(&clump)
                .is_some_and(|r| r.contains(&(idx as usize)));
            if !ok {
                return Err(pt.err(
                    row.0,
                    col,
                    format!("sphere {idx} is not a sphere of clump {clump}"),
                ));
            }
        }
        pairs.entry((a, b)).or_default().push((i, j));
    }
    let mut bonds = Vec::new();
    for (a, b, area) in bond_list {
        let sphere_pairs = pairs.remove(&(a, b)).unwrap_or_default();
        if sphere_pairs.is_empty() {
            return Err(PackingError::BadFile {
                path: bonds_path.clone(),
                message: format!("bond ({a}, {b}) has no row in bond_pairs.csv"),
            });
        }
        bonds.push(PackingBond {
            a,
            b,
            area_m2: area,
            sphere_pairs,
        });
    }
    if let Some(((a, b), _)) = pairs.into_iter().next() {
        return Err(PackingError::BadFile {
            path: dir.join("bond_pairs.csv"),
            message: format!("pairs of ({a}, {b}), which is not in bonds.csv"),
        });
    }
    let lt = Table::read(&dir.join("lost_bonds.csv"), LOST_HEADER)?;
    let mut lost = Vec::new();
    for row in &lt.rows {
        lost.push((lt.u32_at(row, 0)?, lt.u32_at(row, 1)?));
    }
    Ok(Packing {
        spheres,
        clumps,
        bonds,
        lost_bonds: lost,
    })
}

//! CSV writers for the analysis tables (column names follow snowmicropyn's data frames).
//!
//! - shot noise: `distance,force_median,L2012_lambda,L2012_f0,L2012_delta,L2012_L`
//!   (units: mm, N, mm⁻¹, N, mm, mm);
//! - per parameterisation: `distance,<P>_density,<P>_ssa` (mm, kg m⁻³, m² kg⁻¹), e.g.
//!   `distance,P2015_density,P2015_ssa`.
//!
//! Values use Rust's shortest round-trip formatting; an undefined value is an empty field
//! (pandas' default for NaN), never the text `NaN`.

use crate::error::{Result, SmpError};
use crate::parameterization::{DensitySsa, Parameterization};
use crate::shotnoise::ShotNoiseWindow;
use std::io::Write;
use std::path::Path;

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

fn write_lines(path: &Path, header: &str, rows: impl Iterator<Item = String>) -> Result<()> {
    let f = std::fs::File::create(path).map_err(|e| SmpError::io(path, e))?;
    let mut w = std::io::BufWriter::new(f);
    let io = |e| SmpError::io(path, e);
    writeln!(w, "{header}").map_err(io)?;
    for r in rows {
        writeln!(w, "{r}").map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Writes the shot-noise table.
pub fn write_shot_noise_csv(path: &Path, windows: &[ShotNoiseWindow]) -> Result<()> {
    write_lines(
        path,
        "distance,force_median,L2012_lambda,L2012_f0,L2012_delta,L2012_L",
        windows.iter().map(|w| {
            format!(
                "{},{},{},{},{},{}",
                w.distance_mm,
                opt(w.force_median_n),
                opt(w.lambda_per_mm),
                opt(w.f0_n),
                opt(w.delta_mm),
                opt(w.element_size_mm)
            )
        }),
    )
}

/// Writes one parameterisation's table `distance,<P>_density,<P>_ssa`.
pub fn write_density_ssa_csv(path: &Path, p: Parameterization, rows: &[DensitySsa]) -> Result<()> {
    let n = p.short_name();
    write_lines(
        path,
        &format!("distance,{n}_density,{n}_ssa"),
        rows.iter().map(|r| {
            format!(
                "{},{},{}",
                r.distance_mm,
                opt(r.density_kg_m3),
                opt(r.ssa_m2_per_kg)
            )
        }),
    )
}

/// A parsed CSV table: column names and rows (`None` = empty field).
pub type Table = (Vec<String>, Vec<Vec<Option<f64>>>);

/// Reads a table written by [`write_density_ssa_csv`] (or snowmicropyn's reference CSVs):
/// returns the header names and rows with `None` for empty fields.
pub fn read_table_csv(path: &Path) -> Result<Table> {
    let text = std::fs::read_to_string(path).map_err(|e| SmpError::io(path, e))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| SmpError::BadCsv {
        path: path.to_path_buf(),
        line: 0,
        message: "empty file".into(),
    })?;
    let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
    let mut rows = Vec::new();
    for (i, l) in lines {
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        if cells.len() != names.len() {
            return Err(SmpError::BadCsv {
                path: path.to_path_buf(),
                line: i as u64 + 1,
                message: format!("{} fields, header has {}", cells.len(), names.len()),
            });
        }
        let row = cells
            .iter()
            .map(|c| {
                if c.is_empty() {
                    Ok(None)
                } else {
                    c.parse::<f64>().map(Some).map_err(|_| SmpError::BadCsv {
                        path: path.to_path_buf(),
                        line: i as u64 + 1,
                        message: format!("`{c}` is not a number"),
                    })
                }
            })
            .collect::<Result<Vec<_>>>()?;
        rows.push(row);
    }
    Ok((names, rows))
}

//! Reader of Bruker CT-Analyser ("CTAn") batch reports: the header's pixel size and grey
//! thresholds and the morphometry of the "3D analysis" block (the fields the SnowEx validation
//! uses, docs/validation-snowex.md).
//!
//! A report is text in Windows-1252/Latin-1 with CRLF line ends: a task header (`Pixel size
//! (um), 20.591385`), a `Thresholding` block (`Lower grey threshold, 85`), per-slice 2D rows,
//! then the 3D block of `Description,Abbreviation,Value,Unit` rows, its histograms (`Structure
//! thickness distribution`: `lo - <hi,mid,volume,percent` rows) and the standard deviation of
//! the thickness after the histogram. Every field named here must be present exactly once in
//! its block; errors name the file, the line and the field.

use snowpen_core::ICE_DENSITY_KG_M3;
use std::fmt;
use std::path::{Path, PathBuf};

/// A report that cannot be read: file, line (1-based, when one is at fault), field, what.
#[derive(Debug, Clone, PartialEq)]
pub struct CtanError {
    /// The report.
    pub path: PathBuf,
    /// Line of the fault (`None`: the field is missing from its block).
    pub line: Option<usize>,
    /// The field (its description in the report).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for CtanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(
                f,
                "{}:{l}: `{}`: {}",
                self.path.display(),
                self.field,
                self.message
            ),
            None => write!(
                f,
                "{}: `{}`: {}",
                self.path.display(),
                self.field,
                self.message
            ),
        }
    }
}

impl std::error::Error for CtanError {}

/// One bin of the structure thickness distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThicknessBin {
    /// Lower bound [mm] (inclusive).
    pub lo_mm: f64,
    /// Upper bound [mm] (exclusive).
    pub hi_mm: f64,
    /// Mid-range [mm].
    pub mid_mm: f64,
    /// Ice volume whose local thickness lies in the bin [mm³].
    pub volume_mm3: f64,
    /// The same as a percentage of the object volume [%].
    pub percent: f64,
}

/// The fields of one report, as printed (units as in the report: mm, mm², mm³, %, µm).
#[derive(Debug, Clone, PartialEq)]
pub struct CtanReport {
    /// The file read.
    pub path: PathBuf,
    /// Header `Pixel size (um)` [µm].
    pub pixel_size_um: f64,
    /// `Lower grey threshold` of the Thresholding block (the 3D block's is checked equal).
    pub lower_threshold: i64,
    /// `Upper grey threshold` of the Thresholding block (the 3D block's is checked equal).
    pub upper_threshold: i64,
    /// `Number of layers` (slices in the VOI).
    pub layers: i64,
    /// `Lower vertical position` [mm] (in the scan, not in the snowpack).
    pub lower_position_mm: f64,
    /// `Upper vertical position` [mm].
    pub upper_position_mm: f64,
    /// `Total VOI volume` TV [mm³].
    pub tv_mm3: f64,
    /// `Object volume` Obj.V [mm³].
    pub obj_v_mm3: f64,
    /// `Percent object volume` Obj.V/TV [%].
    pub obj_v_tv_percent: f64,
    /// `Object surface` Obj.S [mm²].
    pub obj_s_mm2: f64,
    /// `Object surface / volume ratio` Obj.S/Obj.V [1/mm].
    pub obj_s_obj_v_per_mm: f64,
    /// `Structure thickness` St.Th (mean local thickness) [mm].
    pub st_th_mm: f64,
    /// `Standard deviation of structure thickness` SD(St.Th) [mm].
    pub st_th_sd_mm: f64,
    /// `Euler number` Eu.N.
    pub euler_number: i64,
    /// `Structure thickness distribution`, in the report's order.
    pub thickness_bins: Vec<ThicknessBin>,
}

impl CtanReport {
    /// Snow density [kg m⁻³] = 917 × Obj.V/TV.
    pub fn density_kg_m3(&self) -> f64 {
        ICE_DENSITY_KG_M3 * self.obj_v_tv_percent / 100.0
    }

    /// Specific surface area per ice mass [m² kg⁻¹] = (Obj.S/Obj.V) / 917 (with Obj.S/Obj.V in
    /// m⁻¹ = 1000 × the report's mm⁻¹).
    pub fn ssa_m2_per_kg(&self) -> f64 {
        self.obj_s_obj_v_per_mm * 1000.0 / ICE_DENSITY_KG_M3
    }
}

/// Reads a report file (see the module docs).
pub fn read_report(path: &Path) -> Result<CtanReport, CtanError> {
    let bytes = std::fs::read(path).map_err(|e| CtanError {
        path: path.to_path_buf(),
        line: None,
        field: "(file)".into(),
        message: e.to_string(),
    })?;
    // Latin-1: every byte is the code point of the same value (the degree signs in units).
    let text: String = bytes.iter().map(|&b| b as char).collect();
    parse_report(&text, path)
}

/// One field searched in a block of lines.
struct Block<'a> {
    path: &'a Path,
    /// `(line number, line)` of the block.
    lines: &'a [(usize, &'a str)],
    name: &'a str,
}

impl Block<'_> {
    fn err(&self, line: Option<usize>, field: &str, message: String) -> CtanError {
        CtanError {
            path: self.path.to_path_buf(),
            line,
            field: field.into(),
            message,
        }
    }

    /// The cells after the description of the one line whose first cell is `field`.
    fn cells(&self, field: &str) -> Result<(usize, Vec<&str>), CtanError> {
        let mut found = self
            .lines
            .iter()
            .filter(|(_, l)| l.split(',').next().map(str::trim) == Some(field));
        let Some(&(n, line)) = found.next() else {
            return Err(self.err(None, field, format!("missing from the {}", self.name)));
        };
        if let Some(&(m, _)) = found.next() {
            return Err(self.err(
                Some(m),
                field,
                format!("appears twice in the {} (first at line {n})", self.name),
            ));
        }
        Ok((n, line.split(',').skip(1).map(str::trim).collect()))
    }

    /// The value cell `index` (after the description) of `field`, parsed.
    fn value<T: std::str::FromStr>(&self, field: &str, index: usize) -> Result<T, CtanError>
    where
        T::Err: fmt::Display,
    {
        let (n, cells) = self.cells(field)?;
        let cell = cells.get(index).copied().unwrap_or("");
        cell.parse::<T>().map_err(|e| {
            self.err(
                Some(n),
                field,
                format!("value `{cell}` is not a number ({e})"),
            )
        })
    }

    fn finite(&self, field: &str, index: usize) -> Result<f64, CtanError> {
        let v: f64 = self.value(field, index)?;
        if v.is_finite() {
            Ok(v)
        } else {
            let (n, _) = self.cells(field)?;
            Err(self.err(Some(n), field, format!("value {v} is not finite")))
        }
    }
}

/// Parses the text of a report (`path` names it in errors).
pub fn parse_report(text: &str, path: &Path) -> Result<CtanReport, CtanError> {
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .collect();
    let start_of = |marker: &str| {
        lines
            .iter()
            .position(|(_, l)| l.starts_with('[') && l.trim_end().ends_with(marker))
    };
    let missing_block = |name: &str| CtanError {
        path: path.to_path_buf(),
        line: None,
        field: name.into(),
        message: "block missing".into(),
    };
    let three_d = start_of("3D analysis").ok_or_else(|| missing_block("3D analysis"))?;
    let thresholding = start_of("Thresholding").ok_or_else(|| missing_block("Thresholding"))?;
    if thresholding > three_d {
        return Err(missing_block("Thresholding (before the 3D analysis)"));
    }
    // The Thresholding block runs to its `... Thresholding done` line.
    let thr_end = lines[thresholding + 1..]
        .iter()
        .position(|(_, l)| l.starts_with('['))
        .map_or(three_d, |k| thresholding + 1 + k);
    let header = Block {
        path,
        lines: &lines[..thresholding],
        name: "report header",
    };
    let thr = Block {
        path,
        lines: &lines[thresholding + 1..thr_end],
        name: "Thresholding block",
    };
    // The 3D block ends at the next task line, if any.
    let end = lines[three_d + 1..]
        .iter()
        .position(|(_, l)| l.starts_with('['))
        .map_or(lines.len(), |k| three_d + 1 + k);
    let block = &lines[three_d + 1..end];
    let b = Block {
        path,
        lines: block,
        name: "3D analysis block",
    };

    let lower_threshold: i64 = thr.value("Lower grey threshold", 0)?;
    let upper_threshold: i64 = thr.value("Upper grey threshold", 0)?;
    for (field, t) in [
        ("Lower grey threshold", lower_threshold),
        ("Upper grey threshold", upper_threshold),
    ] {
        // Description,Abbreviation,Value: the value is the second cell after the description.
        let v: i64 = b.value(field, 1)?;
        if v != t {
            let (n, _) = b.cells(field)?;
            return Err(b.err(
                Some(n),
                field,
                format!("{v} in the 3D analysis, {t} in the Thresholding block"),
            ));
        }
    }
    let pixel_size_um = header.finite("Pixel size (um)", 0)?;
    if pixel_size_um <= 0.0 {
        let (n, _) = header.cells("Pixel size (um)")?;
        return Err(header.err(
            Some(n),
            "Pixel size (um)",
            format!("{pixel_size_um} is not a positive length"),
        ));
    }

    let f = |field: &str| b.finite(field, 1);
    let report = CtanReport {
        path: path.to_path_buf(),
        pixel_size_um,
        lower_threshold,
        upper_threshold,
        layers: b.value("Number of layers", 1)?,
        lower_position_mm: f("Lower vertical position")?,
        upper_position_mm: f("Upper vertical position")?,
        tv_mm3: f("Total VOI volume")?,
        obj_v_mm3: f("Object volume")?,
        obj_v_tv_percent: f("Percent object volume")?,
        obj_s_mm2: f("Object surface")?,
        obj_s_obj_v_per_mm: f("Object surface / volume ratio")?,
        st_th_mm: f("Structure thickness")?,
        st_th_sd_mm: f("Standard deviation of structure thickness")?,
        euler_number: b.value("Euler number", 1)?,
        thickness_bins: thickness_bins(&b)?,
    };
    if !(0.0..=100.0).contains(&report.obj_v_tv_percent) {
        let (n, _) = b.cells("Percent object volume")?;
        return Err(b.err(
            Some(n),
            "Percent object volume",
            format!("{} % is not a volume fraction", report.obj_v_tv_percent),
        ));
    }
    Ok(report)
}

/// The rows of `Structure thickness distribution`: after its title, a column-name line and a
/// unit line, every `lo - <hi,mid,volume,percent` row up to the first line of another form.
fn thickness_bins(b: &Block<'_>) -> Result<Vec<ThicknessBin>, CtanError> {
    const FIELD: &str = "Structure thickness distribution";
    let (n, _) = b.cells(FIELD)?;
    let at = b
        .lines
        .iter()
        .position(|&(m, _)| m == n)
        .expect("the line was found in the block");
    let mut bins = Vec::new();
    for &(m, line) in b.lines.iter().skip(at + 3) {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let Some((lo, hi)) = cells[0].split_once(" - <") else {
            break;
        };
        let num = |s: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| b.err(Some(m), FIELD, format!("bin value `{s}` is not a number")))
        };
        if cells.len() < 4 {
            return Err(b.err(
                Some(m),
                FIELD,
                format!("bin row has {} cells, expected 4", cells.len()),
            ));
        }
        bins.push(ThicknessBin {
            lo_mm: num(lo)?,
            hi_mm: num(hi)?,
            mid_mm: num(cells[1])?,
            volume_mm3: num(cells[2])?,
            percent: num(cells[3])?,
        });
    }
    if bins.is_empty() {
        return Err(b.err(Some(n), FIELD, "no bin rows after the title".into()));
    }
    Ok(bins)
}

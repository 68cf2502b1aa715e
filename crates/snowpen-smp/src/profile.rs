//! A force–distance profile (measured SMP or simulated) and its CSV form.
//!
//! The samples CSV is `distance_mm,force_N` (one header line, then one row per sample, values
//! written with Rust's shortest round-trip float formatting). The reader also accepts
//! snowmicropyn's export (`distance [mm],force [N]`, `#` comment lines) and SnowEx CSVs
//! (`Depth (mm)`, `Force (N)` among other columns): it picks the first column whose name starts
//! with `distance` or `depth` and the first whose name starts with `force`.

use crate::error::{Result, SmpError};
use crate::pnt::{read_pnt, PntHeader};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Largest distance magnitude a profile may hold [mm] (10 m: deeper than any snowpack an SMP
/// or a simulation records). Larger values are a damaged file or a unit mix-up, refused by
/// [`Profile::check`] and the readers with the file and column named.
pub const MAX_PROFILE_DISTANCE_MM: f64 = 10_000.0;

/// Where a profile came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ProfileSource {
    /// A measured SMP `.pnt` file with its header.
    Pnt(Box<PntHeader>),
    /// A CSV of distance and force (simulated or exported).
    Csv,
}

/// A force–distance signal: `distance_mm[i]` (increasing) and `force_n[i]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// Name (file stem).
    pub name: String,
    /// File it was read from.
    pub path: PathBuf,
    /// Distance of each sample from the start of the recording [mm], non-decreasing.
    pub distance_mm: Vec<f64>,
    /// Force of each sample [N].
    pub force_n: Vec<f64>,
    /// Origin of the data.
    pub source: ProfileSource,
    /// `surface` marker [mm] from a snowmicropyn `.ini` next to the file, if any.
    pub surface_mm: Option<f64>,
    /// `ground` marker [mm] from a snowmicropyn `.ini` next to the file, if any.
    pub ground_mm: Option<f64>,
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "profile".into())
}

/// Reads the `[markers]` section of a snowmicropyn `.ini` (key = float value lines);
/// returns (surface, ground). Missing file → (None, None); non-numeric values are ignored.
pub fn read_ini_markers(ini: &Path) -> (Option<f64>, Option<f64>) {
    let Ok(text) = std::fs::read_to_string(ini) else {
        return (None, None);
    };
    let (mut surface, mut ground) = (None, None);
    let mut in_markers = false;
    for line in text.lines() {
        let l = line.trim();
        if l.starts_with('[') {
            in_markers = l.eq_ignore_ascii_case("[markers]");
            continue;
        }
        if !in_markers {
            continue;
        }
        if let Some((k, v)) = l.split_once(['=', ':']) {
            let v = v.trim().parse::<f64>().ok().filter(|v| v.is_finite());
            match k.trim().to_ascii_lowercase().as_str() {
                "surface" => surface = v,
                "ground" => ground = v,
                _ => {}
            }
        }
    }
    (surface, ground)
}

impl Profile {
    /// Builds a profile from a `.pnt` file: distance = index × spacing, force = raw × conversion
    /// (in f64, as snowmicropyn does), markers from a sibling `.ini` if present.
    pub fn from_pnt(path: &Path) -> Result<Profile> {
        let (header, raw) = read_pnt(path)?;
        let res = header.spatial_resolution_mm as f64;
        let conv = header.force_conversion_n_per_count as f64;
        let distance_mm = (0..raw.len()).map(|i| i as f64 * res).collect();
        let force_n = raw.iter().map(|&r| r as f64 * conv).collect();
        let (surface_mm, ground_mm) = read_ini_markers(&path.with_extension("ini"));
        Ok(Profile {
            name: stem(path),
            path: path.to_path_buf(),
            distance_mm,
            force_n,
            source: ProfileSource::Pnt(Box::new(header)),
            surface_mm,
            ground_mm,
        })
    }

    /// Builds a profile from plain vectors (e.g. a simulated, binned curve); checks them.
    pub fn from_samples(name: &str, distance_mm: Vec<f64>, force_n: Vec<f64>) -> Result<Profile> {
        let p = Profile {
            name: name.to_string(),
            path: PathBuf::from(name),
            distance_mm,
            force_n,
            source: ProfileSource::Csv,
            surface_mm: None,
            ground_mm: None,
        };
        p.check()?;
        Ok(p)
    }

    /// Reads a CSV profile (see the module docs for the accepted headers).
    pub fn from_csv(path: &Path) -> Result<Profile> {
        let bytes = std::fs::read(path).map_err(|e| SmpError::io(path, e))?;
        let bad = |line: u64, message: String| SmpError::BadCsv {
            path: path.to_path_buf(),
            line,
            message,
        };
        let text = std::str::from_utf8(&bytes).map_err(|e| {
            let at = e.valid_up_to();
            let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() as u64 + 1;
            bad(
                line,
                format!("not UTF-8 text (invalid byte at offset {at})"),
            )
        })?;
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i as u64 + 1, l))
            .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
        let (hline, header) = lines.next().ok_or_else(|| {
            bad(
                0,
                "empty file: expected a header `distance_mm,force_N`".into(),
            )
        })?;
        let names: Vec<String> = header
            .split(',')
            .map(|s| s.trim().trim_matches('"').to_ascii_lowercase())
            .collect();
        let dcol = names
            .iter()
            .position(|n| n.starts_with("distance") || n.starts_with("depth"));
        let fcol = names.iter().position(|n| n.starts_with("force"));
        let (Some(dcol), Some(fcol)) = (dcol, fcol) else {
            return Err(bad(
                hline,
                format!("header `{header}` has no distance/depth and force columns (expected `distance_mm,force_N`)"),
            ));
        };
        let mut distance_mm = Vec::new();
        let mut force_n = Vec::new();
        for (ln, l) in lines {
            let cells: Vec<&str> = l.split(',').map(str::trim).collect();
            let get = |c: usize, what: &str| -> Result<f64> {
                let s = cells.get(c).ok_or_else(|| {
                    bad(
                        ln,
                        format!("{} fields, expected at least {}", cells.len(), c + 1),
                    )
                })?;
                let v: f64 = s
                    .parse()
                    .map_err(|_| bad(ln, format!("{what} `{s}` is not a number")))?;
                if !v.is_finite() {
                    return Err(bad(ln, format!("{what} `{s}` is not finite")));
                }
                if c == dcol && v.abs() > MAX_PROFILE_DISTANCE_MM {
                    return Err(bad(
                        ln,
                        format!(
                            "{what} `{s}` mm is outside ±{MAX_PROFILE_DISTANCE_MM} mm \
                             (column `{}`)",
                            names[dcol]
                        ),
                    ));
                }
                Ok(v)
            };
            distance_mm.push(get(dcol, "distance")?);
            force_n.push(get(fcol, "force")?);
        }
        let (surface_mm, ground_mm) = read_ini_markers(&path.with_extension("ini"));
        let p = Profile {
            name: stem(path),
            path: path.to_path_buf(),
            distance_mm,
            force_n,
            source: ProfileSource::Csv,
            surface_mm,
            ground_mm,
        };
        p.check().map_err(|e| match e {
            SmpError::BadSignal { message, .. } => bad(0, message),
            other => other,
        })?;
        Ok(p)
    }

    /// Reads a `.pnt` or `.csv` file, chosen by extension (case-insensitive).
    pub fn read(path: &Path) -> Result<Profile> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "pnt" => Profile::from_pnt(path),
            "csv" | "txt" => Profile::from_csv(path),
            _ => Err(SmpError::UnsupportedInput {
                path: path.to_path_buf(),
            }),
        }
    }

    /// Checks lengths, finiteness, the distance range (±[`MAX_PROFILE_DISTANCE_MM`]) and
    /// monotonic distance.
    pub fn check(&self) -> Result<()> {
        let bad = |message: String| SmpError::BadSignal {
            what: self.name.clone(),
            message,
        };
        if self.distance_mm.len() != self.force_n.len() {
            return Err(bad(format!(
                "{} distances but {} forces",
                self.distance_mm.len(),
                self.force_n.len()
            )));
        }
        if self.distance_mm.is_empty() {
            return Err(bad("no samples".into()));
        }
        if let Some(i) = self
            .distance_mm
            .iter()
            .chain(&self.force_n)
            .position(|v| !v.is_finite())
        {
            return Err(bad(format!("non-finite value at position {i}")));
        }
        if let Some(i) = self
            .distance_mm
            .iter()
            .position(|d| d.abs() > MAX_PROFILE_DISTANCE_MM)
        {
            return Err(bad(format!(
                "distance {} mm at sample {i} is outside ±{MAX_PROFILE_DISTANCE_MM} mm",
                self.distance_mm[i]
            )));
        }
        if let Some(i) = self.distance_mm.windows(2).position(|w| w[1] < w[0]) {
            return Err(bad(format!(
                "distance decreases at sample {} ({} mm after {} mm); distances must be sorted",
                i + 1,
                self.distance_mm[i + 1],
                self.distance_mm[i]
            )));
        }
        Ok(())
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.force_n.len()
    }

    /// True if the profile has no samples.
    pub fn is_empty(&self) -> bool {
        self.force_n.is_empty()
    }

    /// Writes the samples CSV `distance_mm,force_N`.
    pub fn write_samples_csv(&self, path: &Path) -> Result<()> {
        write_samples_csv(path, &self.distance_mm, &self.force_n)
    }
}

/// Writes `distance_mm,force_N` rows (shortest round-trip formatting) to `path`.
pub fn write_samples_csv(path: &Path, distance_mm: &[f64], force_n: &[f64]) -> Result<()> {
    let f = std::fs::File::create(path).map_err(|e| SmpError::io(path, e))?;
    let mut w = std::io::BufWriter::new(f);
    let io = |e| SmpError::io(path, e);
    writeln!(w, "distance_mm,force_N").map_err(io)?;
    for (d, f) in distance_mm.iter().zip(force_n) {
        writeln!(w, "{d},{f}").map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_csv_round_trips_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sim.csv");
        let d: Vec<f64> = (0..50).map(|i| i as f64 * 0.004134).collect();
        let f: Vec<f64> = (0..50)
            .map(|i| (i as f64 * 0.37).sin() * 1e-3 + 0.1)
            .collect();
        write_samples_csv(&p, &d, &f).unwrap();
        let back = Profile::from_csv(&p).unwrap();
        assert_eq!(back.distance_mm, d);
        assert_eq!(back.force_n, f);
        assert_eq!(back.name, "sim");
    }

    #[test]
    fn reads_snowmicropyn_export_and_rejects_bad_csv() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        std::fs::write(
            &p,
            "# Exported by snowmicropyn\ndistance [mm],force [N]\n0.0,0.1\n0.5,0.2\n",
        )
        .unwrap();
        let a = Profile::from_csv(&p).unwrap();
        assert_eq!(a.force_n, vec![0.1, 0.2]);

        std::fs::write(&p, "x,y\n1,2\n").unwrap();
        let e = Profile::from_csv(&p).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("no distance"), "{e}");
        std::fs::write(&p, "distance_mm,force_N\n0,1\n0.1,abc\n").unwrap();
        let e = Profile::from_csv(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("abc"), "{e}");
        std::fs::write(&p, "distance_mm,force_N\n0.2,1\n0.1,1\n").unwrap();
        let e = Profile::from_csv(&p).unwrap_err().to_string();
        assert!(e.contains("decreases"), "{e}");
        std::fs::write(&p, "distance_mm,force_N\n").unwrap();
        let e = Profile::from_csv(&p).unwrap_err().to_string();
        assert!(e.contains("no samples"), "{e}");
        let e = Profile::read(&dir.path().join("x.dat"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unsupported"), "{e}");
    }
}

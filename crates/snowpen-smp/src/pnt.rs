//! Reader for SnowMicroPen `.pnt` files (firmware ≥ 4xx binary format).
//!
//! Layout (as documented by snowmicropyn's `pnt.py`; facts only): a 512-byte **big-endian**
//! header at fixed offsets, then `force_sample_count` big-endian `i16` raw force samples from
//! byte 512. Force [N] = raw × `force_conversion_n_per_count`; distance [mm] = index ×
//! `spatial_resolution_mm`. The header field `samples_count` (byte 2) is **not** the number of
//! force samples, and files may be longer than `512 + 2 n`, so `n` is never inferred from the
//! file size.
//!
//! Latitude and longitude are stored as positive magnitudes with the hemisphere in two flag
//! bytes (`N`/`S` at byte 280, `E`/`W` at byte 281); [`PntHeader::latitude_deg`] and
//! [`PntHeader::longitude_deg`] apply them. Out-of-range coordinates and impossible timestamps
//! are reported as `None` rather than trusted.

use crate::error::{Result, SmpError};
use crate::profile::MAX_PROFILE_DISTANCE_MM;
use byteorder::{BigEndian, ByteOrder};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Size of the `.pnt` header in bytes; force samples start here.
pub const PNT_HEADER_BYTES: usize = 512;

/// Smallest sample spacing a `.pnt` may declare [mm] (the SMP records every ≈ 0.004 mm).
pub const MIN_PNT_SPACING_MM: f32 = 1e-4;

/// Largest sample spacing a `.pnt` may declare [mm].
pub const MAX_PNT_SPACING_MM: f32 = 1.0;

/// A calendar timestamp as stored in the header (device clock, no time zone; snowmicropyn
/// treats it as UTC).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PntTimestamp {
    /// Year (e.g. 2017).
    pub year: i16,
    /// Month 1–12.
    pub month: i16,
    /// Day of month 1–31.
    pub day: i16,
    /// Hour 0–23.
    pub hour: i16,
    /// Minute 0–59.
    pub minute: i16,
    /// Second 0–59.
    pub second: i16,
}

impl std::fmt::Display for PntTimestamp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}",
            self.year, self.month, self.day, self.hour, self.minute, self.second
        )
    }
}

/// The decoded header fields of a `.pnt` file that matter for analysis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PntHeader {
    /// Firmware version (byte 0, i16).
    pub firmware: i16,
    /// The `samples.count` field (byte 2, i32); not the number of force samples.
    pub samples_count_field: i32,
    /// Distance between force samples [mm] (byte 6, f32).
    pub spatial_resolution_mm: f32,
    /// Force per raw count [N] (byte 10, f32).
    pub force_conversion_n_per_count: f32,
    /// Timestamp (bytes 20–31), `None` if the fields do not form a valid date and time.
    pub timestamp: Option<PntTimestamp>,
    /// Penetration speed [mm/s] (byte 64, f32).
    pub speed_mm_per_s: f32,
    /// File name stored in the header (byte 256, 8 chars, non-printable dropped).
    pub filename: String,
    /// Latitude magnitude as stored [deg] (byte 264, f32).
    pub latitude_raw_deg: f32,
    /// Longitude magnitude as stored [deg] (byte 268, f32).
    pub longitude_raw_deg: f32,
    /// Hemisphere flag byte for latitude (`'N'` or `'S'`; byte 280).
    pub north_flag: char,
    /// Hemisphere flag byte for longitude (`'E'` or `'W'`; byte 281).
    pub east_flag: char,
    /// Signed WGS84 latitude [deg] (south negative), `None` if outside ±90°.
    pub latitude_deg: Option<f64>,
    /// Signed WGS84 longitude [deg] (west negative), `None` if outside ±180°.
    pub longitude_deg: Option<f64>,
    /// Number of force samples (byte 358, i32).
    pub force_sample_count: i32,
    /// Sensor range [pC] (byte 366, i16).
    pub sensor_range_pc: i16,
    /// Sensor sensitivity [pC/N] (byte 370, i16).
    pub sensor_sensitivity_pc_per_n: i16,
    /// Tip diameter [µm] (byte 376, i32).
    pub tip_diameter_um: i32,
    /// Overload force [N] (byte 380, i16).
    pub overload_n: i16,
    /// SMP serial number (byte 384, i16).
    pub smp_serial: i16,
    /// SMP maximum length [mm] (byte 386, i16).
    pub smp_length_mm: i16,
}

/// Applies a hemisphere flag to a stored magnitude: `negative_unless` is the flag that keeps the
/// sign (`'N'` or `'E'`), compared case-insensitively, as snowmicropyn does.
fn signed_coordinate(raw: f32, flag: char, keep: char, limit: f64) -> Option<f64> {
    let mut v = raw as f64;
    if !flag.eq_ignore_ascii_case(&keep) {
        v = -v;
    }
    (v.is_finite() && v.abs() <= limit).then_some(v)
}

fn printable(bytes: &[u8]) -> String {
    bytes
        .iter()
        .filter(|b| (0x20..0x7f).contains(*b) || matches!(b, b'\t' | b'\n' | b'\r'))
        .map(|&b| b as char)
        .collect()
}

fn flag(b: u8) -> char {
    if (0x20..0x7f).contains(&b) {
        b as char
    } else {
        '\0'
    }
}

fn valid_timestamp(t: PntTimestamp) -> Option<PntTimestamp> {
    let leap = (t.year % 4 == 0 && t.year % 100 != 0) || t.year % 400 == 0;
    let days = match t.month {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 if leap => 29,
        2 => 28,
        _ => return None,
    };
    let ok = (1..=9999).contains(&t.year)
        && (1..=days).contains(&t.day)
        && (0..24).contains(&t.hour)
        && (0..60).contains(&t.minute)
        && (0..60).contains(&t.second);
    ok.then_some(t)
}

/// Parses a whole `.pnt` file held in memory; `path` only names it in errors.
///
/// Returns the header and the raw `i16` force samples.
pub fn parse_pnt(bytes: &[u8], path: &Path) -> Result<(PntHeader, Vec<i16>)> {
    let bad = |field: &'static str, expected: String, found: String| SmpError::BadPnt {
        path: path.to_path_buf(),
        field,
        expected,
        found,
    };
    if bytes.len() < PNT_HEADER_BYTES {
        return Err(bad(
            "header",
            format!("at least {PNT_HEADER_BYTES} bytes"),
            format!("{} bytes", bytes.len()),
        ));
    }
    let h = &bytes[..PNT_HEADER_BYTES];
    let i16_at = |o: usize| BigEndian::read_i16(&h[o..o + 2]);
    let i32_at = |o: usize| BigEndian::read_i32(&h[o..o + 4]);
    let f32_at = |o: usize| BigEndian::read_f32(&h[o..o + 4]);

    let spatial_resolution_mm = f32_at(6);
    if !(MIN_PNT_SPACING_MM..=MAX_PNT_SPACING_MM).contains(&spatial_resolution_mm) {
        return Err(bad(
            "samples.spatialres (byte 6, f32 mm)",
            format!(
                "a sample spacing in [{MIN_PNT_SPACING_MM}, {MAX_PNT_SPACING_MM}] mm \
                 (damaged header?)"
            ),
            format!("{spatial_resolution_mm} mm"),
        ));
    }
    let force_conversion_n_per_count = f32_at(10);
    if !(force_conversion_n_per_count.is_finite() && force_conversion_n_per_count > 0.0) {
        return Err(bad(
            "samples.conv.force (byte 10, f32 N/count)",
            "a finite positive conversion factor".into(),
            format!("{force_conversion_n_per_count}"),
        ));
    }
    let force_sample_count = i32_at(358);
    if force_sample_count < 1 {
        return Err(bad(
            "samples.force.count (byte 358, i32)",
            "at least one force sample".into(),
            format!("{force_sample_count}"),
        ));
    }
    let n = force_sample_count as usize;
    let depth_mm = n.saturating_sub(1) as f64 * spatial_resolution_mm as f64;
    if depth_mm > MAX_PROFILE_DISTANCE_MM {
        return Err(bad(
            "samples.force.count (byte 358, i32) × samples.spatialres (byte 6)",
            format!("a recorded depth of at most {MAX_PROFILE_DISTANCE_MM} mm"),
            format!("{n} samples × {spatial_resolution_mm} mm = {depth_mm} mm"),
        ));
    }
    let needed = PNT_HEADER_BYTES + 2 * n;
    if bytes.len() < needed {
        return Err(bad(
            "force samples",
            format!("{n} samples (byte 358) = file of at least {needed} bytes"),
            format!("{} bytes (truncated file?)", bytes.len()),
        ));
    }
    let raw: Vec<i16> = bytes[PNT_HEADER_BYTES..needed]
        .chunks_exact(2)
        .map(BigEndian::read_i16)
        .collect();

    let timestamp = valid_timestamp(PntTimestamp {
        year: i16_at(20),
        month: i16_at(22),
        day: i16_at(24),
        hour: i16_at(26),
        minute: i16_at(28),
        second: i16_at(30),
    });
    let north_flag = flag(h[280]);
    let east_flag = flag(h[281]);
    let latitude_raw_deg = f32_at(264);
    let longitude_raw_deg = f32_at(268);
    let header = PntHeader {
        firmware: i16_at(0),
        samples_count_field: i32_at(2),
        spatial_resolution_mm,
        force_conversion_n_per_count,
        timestamp,
        speed_mm_per_s: f32_at(64),
        filename: printable(&h[256..264]),
        latitude_raw_deg,
        longitude_raw_deg,
        north_flag,
        east_flag,
        latitude_deg: signed_coordinate(latitude_raw_deg, north_flag, 'N', 90.0),
        longitude_deg: signed_coordinate(longitude_raw_deg, east_flag, 'E', 180.0),
        force_sample_count,
        sensor_range_pc: i16_at(366),
        sensor_sensitivity_pc_per_n: i16_at(370),
        tip_diameter_um: i32_at(376),
        overload_n: i16_at(380),
        smp_serial: i16_at(384),
        smp_length_mm: i16_at(386),
    };
    Ok((header, raw))
}

/// Reads a `.pnt` file from disk (header and raw samples).
pub fn read_pnt(path: &Path) -> Result<(PntHeader, Vec<i16>)> {
    let bytes = std::fs::read(path).map_err(|e| SmpError::io(path, e))?;
    parse_pnt(&bytes, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(n: i32, spacing: f32, conv: f32) -> Vec<u8> {
        let mut b = vec![0u8; PNT_HEADER_BYTES + 2 * n.max(0) as usize];
        BigEndian::write_f32(&mut b[6..10], spacing);
        BigEndian::write_f32(&mut b[10..14], conv);
        BigEndian::write_i32(&mut b[358..362], n);
        for (k, v) in [2017i16, 1, 12, 7, 39, 26].iter().enumerate() {
            BigEndian::write_i16(&mut b[20 + 2 * k..22 + 2 * k], *v);
        }
        BigEndian::write_f32(&mut b[264..268], 46.5);
        BigEndian::write_f32(&mut b[268..272], 108.2);
        b[280] = b'S';
        b[281] = b'W';
        for i in 0..n.max(0) as usize {
            BigEndian::write_i16(&mut b[512 + 2 * i..514 + 2 * i], i as i16 - 3);
        }
        b
    }

    #[test]
    fn decodes_a_synthetic_header_with_hemisphere_flags() {
        let b = synthetic(5, 0.004, 0.5);
        let (h, raw) = parse_pnt(&b, Path::new("x.pnt")).unwrap();
        assert_eq!(raw, vec![-3, -2, -1, 0, 1]);
        assert_eq!(h.latitude_deg, Some(-46.5));
        assert_eq!(h.longitude_deg, Some(-108.19999694824219));
        assert_eq!(h.timestamp.unwrap().to_string(), "2017-01-12T07:39:26");
    }

    #[test]
    fn truncated_and_invalid_files_give_specific_errors() {
        let p = Path::new("bad.pnt");
        let short = parse_pnt(&[0u8; 100], p).unwrap_err().to_string();
        assert!(
            short.contains("bad.pnt") && short.contains("100 bytes"),
            "{short}"
        );
        let mut b = synthetic(10, 0.004, 0.5);
        b.truncate(512 + 8);
        let e = parse_pnt(&b, p).unwrap_err().to_string();
        assert!(e.contains("10 samples") && e.contains("truncated"), "{e}");
        let b = synthetic(3, 0.0, 0.5);
        let e = parse_pnt(&b, p).unwrap_err().to_string();
        assert!(e.contains("spatialres"), "{e}");
        let b = synthetic(3, 0.004, f32::NAN);
        let e = parse_pnt(&b, p).unwrap_err().to_string();
        assert!(e.contains("conv.force"), "{e}");
        let b = synthetic(-1, 0.004, 0.5);
        let e = parse_pnt(&b, p).unwrap_err().to_string();
        assert!(e.contains("byte 358"), "{e}");
    }

    #[test]
    fn impossible_timestamp_is_none() {
        let mut b = synthetic(1, 0.004, 0.5);
        BigEndian::write_i16(&mut b[22..24], 13);
        let (h, _) = parse_pnt(&b, Path::new("x.pnt")).unwrap();
        assert!(h.timestamp.is_none());
    }
}

/// What the header of a simulated profile's `.pnt` states besides spacing, force conversion and
/// sample count (which [`write_simulated_pnt`] derives from the samples).
#[derive(Debug, Clone, PartialEq)]
pub struct SimulatedPntInfo {
    /// Penetration speed [mm/s] (the probe speed of the simulation).
    pub speed_mm_per_s: f32,
    /// Tip (cone base) diameter [µm].
    pub tip_diameter_um: i32,
    /// Comment naming the simulation (ASCII, at most [`PNT_COMMENT_BYTES`] bytes are kept).
    pub comment: String,
}

/// Room for the comment in the header (bytes 154–255; its length is the i16 at byte 152).
pub const PNT_COMMENT_BYTES: usize = 102;

/// Largest raw count [`write_simulated_pnt`] uses for the largest |force| (a margin below
/// `i16::MAX` so that rounding never overflows).
pub const PNT_FULL_SCALE_COUNTS: f64 = 32000.0;

/// Writes a simulated force curve as an SMP `.pnt` file (big-endian, 512-byte header, i16
/// samples), so that SMP tools open it like a measurement.
///
/// `distance_mm` must be `i × spacing` from 0 (a curve binned to the SMP spacing, as the dem
/// stage writes it); the spacing is stored as f32. Forces are stored as counts of the force
/// conversion `max |F| / 32000` N (f32): every stored force is within half a conversion step
/// (plus f32 rounding) of the given one. Set fields: spacing (byte 6), force conversion (10),
/// speed (64), comment (152–255), sample counts (2 and 358), tip diameter (376). Every other
/// field is zero (no timestamp, position, sensor or serial: a simulation has none). Returns
/// the header as [`read_pnt`] reads it back.
pub fn write_simulated_pnt(
    path: &Path,
    distance_mm: &[f64],
    force_n: &[f64],
    info: &SimulatedPntInfo,
) -> Result<PntHeader> {
    let bad = |field: &'static str, expected: String, found: String| SmpError::BadPnt {
        path: path.to_path_buf(),
        field,
        expected,
        found,
    };
    if distance_mm.len() != force_n.len() || distance_mm.len() < 2 {
        return Err(bad(
            "force samples",
            "at least 2 samples, one force per distance".into(),
            format!("{} distances, {} forces", distance_mm.len(), force_n.len()),
        ));
    }
    let n = distance_mm.len();
    let spacing = distance_mm[1] - distance_mm[0];
    let uniform = distance_mm[0] == 0.0
        && distance_mm
            .iter()
            .enumerate()
            .all(|(i, d)| (d - i as f64 * spacing).abs() <= 1e-9 * (1.0 + d.abs()));
    if !uniform || !(MIN_PNT_SPACING_MM as f64..=MAX_PNT_SPACING_MM as f64).contains(&spacing) {
        return Err(bad(
            "samples.spatialres (byte 6, f32 mm)",
            format!(
                "distances i × spacing from 0 with a spacing in [{MIN_PNT_SPACING_MM}, {MAX_PNT_SPACING_MM}] mm"
            ),
            format!("first distances {:?}", &distance_mm[..n.min(3)]),
        ));
    }
    if let Some(f) = force_n.iter().find(|f| !f.is_finite()) {
        return Err(bad("force samples", "finite forces".into(), format!("{f}")));
    }
    let max = force_n.iter().fold(0.0f64, |m, f| m.max(f.abs()));
    // An all-zero curve still needs a positive conversion factor.
    let conv = if max > 0.0 {
        (max / PNT_FULL_SCALE_COUNTS) as f32
    } else {
        1e-6
    };
    if !(conv.is_finite() && conv > 0.0) {
        return Err(bad(
            "samples.conv.force (byte 10, f32 N/count)",
            "forces whose largest magnitude gives a finite positive f32 conversion".into(),
            format!("max |F| = {max} N"),
        ));
    }
    let count = i32::try_from(n).map_err(|_| {
        bad(
            "samples.force.count (byte 358, i32)",
            "at most 2^31 − 1 samples".into(),
            format!("{n}"),
        )
    })?;
    let mut h = [0u8; PNT_HEADER_BYTES];
    BigEndian::write_i32(&mut h[2..6], count);
    BigEndian::write_f32(&mut h[6..10], spacing as f32);
    BigEndian::write_f32(&mut h[10..14], conv);
    BigEndian::write_f32(&mut h[64..68], info.speed_mm_per_s);
    let comment: Vec<u8> = info
        .comment
        .bytes()
        .filter(|b| (0x20..0x7f).contains(b))
        .take(PNT_COMMENT_BYTES)
        .collect();
    BigEndian::write_i16(&mut h[152..154], comment.len() as i16);
    h[154..154 + comment.len()].copy_from_slice(&comment);
    BigEndian::write_i32(&mut h[358..362], count);
    BigEndian::write_i32(&mut h[376..380], info.tip_diameter_um);
    let mut bytes = h.to_vec();
    bytes.reserve(2 * n);
    let c = conv as f64;
    for f in force_n {
        let raw = (f / c).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
        bytes.extend_from_slice(&raw.to_be_bytes());
    }
    let (header, _) = parse_pnt(&bytes, path)?;
    std::fs::write(path, &bytes).map_err(|e| SmpError::io(path, e))?;
    Ok(header)
}

#[cfg(test)]
mod writer_tests {
    use super::*;

    /// Write → read gives the header fields set and every force within half a count.
    #[test]
    fn simulated_pnt_round_trips_within_quantisation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sim.pnt");
        let d: Vec<f64> = (0..500).map(|i| i as f64 * 0.004134).collect();
        let f: Vec<f64> = d
            .iter()
            .map(|z| 0.3 * (z * 41.0).sin().abs() + 0.01 * z)
            .collect();
        let info = SimulatedPntInfo {
            speed_mm_per_s: 500.0,
            tip_diameter_um: 5000,
            comment: "snowpen simulation: test".into(),
        };
        let h = write_simulated_pnt(&path, &d, &f, &info).unwrap();
        let (back, raw) = read_pnt(&path).unwrap();
        assert_eq!(back, h);
        assert_eq!(back.force_sample_count, 500);
        assert_eq!(back.samples_count_field, 500);
        assert_eq!(back.spatial_resolution_mm, 0.004134f32);
        assert_eq!(back.speed_mm_per_s, 500.0);
        assert_eq!(back.tip_diameter_um, 5000);
        assert_eq!(back.timestamp, None);
        let c = back.force_conversion_n_per_count as f64;
        let fmax = f.iter().cloned().fold(0.0, f64::max);
        assert!(
            (c * PNT_FULL_SCALE_COUNTS - fmax).abs() <= fmax * 1e-6,
            "{c}"
        );
        for (r, x) in raw.iter().zip(&f) {
            assert!(
                (*r as f64 * c - x).abs() <= 0.5 * c * (1.0 + 1e-6),
                "{r} {x}"
            );
        }
        let bytes = std::fs::read(&path).unwrap();
        let len = BigEndian::read_i16(&bytes[152..154]) as usize;
        assert_eq!(&bytes[154..154 + len], b"snowpen simulation: test");
        // Not sampled from 0 at a uniform spacing: refused, naming the field.
        let e = write_simulated_pnt(&path, &[0.1, 0.2], &[1.0, 1.0], &info).unwrap_err();
        assert!(e.to_string().contains("spatialres"), "{e}");
    }
}

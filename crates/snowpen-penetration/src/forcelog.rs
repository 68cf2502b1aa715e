//! The per-step probe force log, a compact little-endian binary file (`probe_force.bin`).
//!
//! Layout: a 16-byte header — magic `b"SNOWPENF"`, `u32` format version (1), `u32` record size
//! (32) — then one 32-byte record per DEM step:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | f64 | simulated time t [s] at which the force was evaluated |
//! | 8 | f64 | tip depth below the sample top [m] at t (negative above the surface) |
//! | 16 | f32 | F_x on the probe [N] |
//! | 20 | f32 | F_y on the probe [N] |
//! | 24 | f32 | F_z on the probe [N] (positive = resisting the downward push) |
//! | 28 | u32 | cumulative number of broken sphere-pair bonds after the step |
//!
//! numpy: `np.fromfile(f, dtype=[('t','<f8'),('depth','<f8'),('fx','<f4'),('fy','<f4'),('fz','<f4'),('broken','<u4')], offset=16)`.

use crate::SceneError;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

/// Magic bytes at the start of a force log.
pub const FORCE_LOG_MAGIC: &[u8; 8] = b"SNOWPENF";
/// Format version.
pub const FORCE_LOG_VERSION: u32 = 1;
/// Bytes per record.
pub const FORCE_LOG_RECORD_BYTES: usize = 32;
/// Bytes of the header.
pub const FORCE_LOG_HEADER_BYTES: usize = 16;

/// One record of the force log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceRecord {
    /// Time of the force evaluation [s].
    pub time_s: f64,
    /// Tip depth below the sample top [m].
    pub depth_m: f64,
    /// Force on the probe [N] (stored as f32).
    pub force_n: [f32; 3],
    /// Cumulative broken sphere-pair bonds.
    pub broken_bonds: u32,
}

impl ForceRecord {
    fn to_bytes(self) -> [u8; FORCE_LOG_RECORD_BYTES] {
        let mut b = [0u8; FORCE_LOG_RECORD_BYTES];
        b[0..8].copy_from_slice(&self.time_s.to_le_bytes());
        b[8..16].copy_from_slice(&self.depth_m.to_le_bytes());
        for k in 0..3 {
            b[16 + 4 * k..20 + 4 * k].copy_from_slice(&self.force_n[k].to_le_bytes());
        }
        b[28..32].copy_from_slice(&self.broken_bonds.to_le_bytes());
        b
    }

    fn from_bytes(b: &[u8]) -> ForceRecord {
        let f64_at = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
        let f32_at = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
        ForceRecord {
            time_s: f64_at(0),
            depth_m: f64_at(8),
            force_n: [f32_at(16), f32_at(20), f32_at(24)],
            broken_bonds: u32::from_le_bytes(b[28..32].try_into().expect("4 bytes")),
        }
    }
}

/// Appends records to a force log.
pub struct ForceLogWriter {
    w: std::io::BufWriter<std::fs::File>,
    path: std::path::PathBuf,
    /// Records in the file (including those still buffered).
    pub records: u64,
}

fn io(path: &Path, e: std::io::Error) -> SceneError {
    SceneError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

impl ForceLogWriter {
    /// Creates a new log (truncating any old file).
    pub fn create(path: &Path) -> Result<Self, SceneError> {
        let f = std::fs::File::create(path).map_err(|e| io(path, e))?;
        let mut w = std::io::BufWriter::new(f);
        w.write_all(FORCE_LOG_MAGIC).map_err(|e| io(path, e))?;
        w.write_all(&FORCE_LOG_VERSION.to_le_bytes())
            .map_err(|e| io(path, e))?;
        w.write_all(&(FORCE_LOG_RECORD_BYTES as u32).to_le_bytes())
            .map_err(|e| io(path, e))?;
        Ok(ForceLogWriter {
            w,
            path: path.to_path_buf(),
            records: 0,
        })
    }

    /// Reopens an existing log for appending after exactly `records` records (later bytes, e.g.
    /// written after the last checkpoint, are cut off).
    pub fn resume(path: &Path, records: u64) -> Result<Self, SceneError> {
        let len = FORCE_LOG_HEADER_BYTES as u64 + records * FORCE_LOG_RECORD_BYTES as u64;
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| io(path, e))?;
        let have = f.metadata().map_err(|e| io(path, e))?.len();
        if have < len {
            return Err(SceneError::Resume(format!(
                "{}: {have} bytes, the checkpoint expects at least {len}",
                path.display()
            )));
        }
        f.set_len(len).map_err(|e| io(path, e))?;
        f.seek(SeekFrom::End(0)).map_err(|e| io(path, e))?;
        Ok(ForceLogWriter {
            w: std::io::BufWriter::new(f),
            path: path.to_path_buf(),
            records,
        })
    }

    /// Appends one record.
    pub fn push(&mut self, r: ForceRecord) -> Result<(), SceneError> {
        self.w
            .write_all(&r.to_bytes())
            .map_err(|e| io(&self.path, e))?;
        self.records += 1;
        Ok(())
    }

    /// Flushes buffered records to the file.
    pub fn flush(&mut self) -> Result<(), SceneError> {
        self.w.flush().map_err(|e| io(&self.path, e))
    }
}

/// Reads a whole force log, checking its header and length.
pub fn read_force_log(path: &Path) -> Result<Vec<ForceRecord>, SceneError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| io(path, e))?;
    let bad = |m: String| SceneError::ForceLog(format!("{}: {m}", path.display()));
    if bytes.len() < FORCE_LOG_HEADER_BYTES || &bytes[..8] != FORCE_LOG_MAGIC {
        return Err(bad(
            "not a snowpen force log (magic SNOWPENF missing)".into()
        ));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    let rec = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
    if version != FORCE_LOG_VERSION || rec != FORCE_LOG_RECORD_BYTES {
        return Err(bad(format!("version {version} record size {rec}; expected {FORCE_LOG_VERSION} and {FORCE_LOG_RECORD_BYTES}")));
    }
    let body = &bytes[FORCE_LOG_HEADER_BYTES..];
    if body.len() % rec != 0 {
        return Err(bad(format!(
            "{} bytes of records is not a multiple of {rec} (truncated file?)",
            body.len()
        )));
    }
    Ok(body
        .chunks_exact(rec)
        .map(ForceRecord::from_bytes)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_log_round_trip_resume_and_truncation_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.bin");
        let rec = |k: u32| ForceRecord {
            time_s: k as f64 * 1e-7,
            depth_m: -1e-6 + k as f64 * 1e-9,
            force_n: [k as f32 * 0.5, -0.25, 1.0 / (k as f32 + 1.0)],
            broken_bonds: k / 3,
        };
        let mut w = ForceLogWriter::create(&p).unwrap();
        for k in 0..10 {
            w.push(rec(k)).unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let all = read_force_log(&p).unwrap();
        assert_eq!(all, (0..10).map(rec).collect::<Vec<_>>());
        // Resume after 6 records: the last 4 are dropped, new ones appended.
        let mut w = ForceLogWriter::resume(&p, 6).unwrap();
        w.push(rec(42)).unwrap();
        w.flush().unwrap();
        drop(w);
        let all = read_force_log(&p).unwrap();
        assert_eq!(all.len(), 7);
        assert_eq!(all[6], rec(42));
        assert!(ForceLogWriter::resume(&p, 100).is_err());
        let mut bytes = std::fs::read(&p).unwrap();
        bytes.truncate(bytes.len() - 5);
        std::fs::write(&p, &bytes).unwrap();
        let e = read_force_log(&p).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}

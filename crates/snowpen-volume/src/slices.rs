//! Listing a directory of slice files in numeric ("natural") order.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use crate::error::{io_err, Result, VolumeIoError};

/// Compares two file names naturally: runs of digits compare by numeric value
/// (`slice_2` < `slice_10`), other runs byte-wise; ties are broken byte-wise on the whole name.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (ab, bb) = (a.as_bytes(), b.as_bytes());
    let (mut i, mut j) = (0, 0);
    while i < ab.len() && j < bb.len() {
        if ab[i].is_ascii_digit() && bb[j].is_ascii_digit() {
            let si = i;
            while i < ab.len() && ab[i].is_ascii_digit() {
                i += 1;
            }
            let sj = j;
            while j < bb.len() && bb[j].is_ascii_digit() {
                j += 1;
            }
            // Compare numerically without overflow: strip leading zeros, then length, then digits.
            let na = strip_zeros(&ab[si..i]);
            let nb = strip_zeros(&bb[sj..j]);
            let ord = na.len().cmp(&nb.len()).then_with(|| na.cmp(nb));
            if ord != Ordering::Equal {
                return ord;
            }
        } else {
            let ord = ab[i].cmp(&bb[j]);
            if ord != Ordering::Equal {
                return ord;
            }
            i += 1;
            j += 1;
        }
    }
    (ab.len() - i).cmp(&(bb.len() - j)).then_with(|| a.cmp(b))
}

fn strip_zeros(d: &[u8]) -> &[u8] {
    let k = d.iter().position(|&c| c != b'0').unwrap_or(d.len());
    &d[k..]
}

/// The slice files in `dir` whose extension (case-insensitive) is one of `extensions`,
/// hidden files excluded, in natural order. Fails with
/// [`VolumeIoError::EmptyDirectory`] if there is none.
pub fn sorted_slice_files(dir: &Path, extensions: &[&str]) -> Result<Vec<PathBuf>> {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io_err(dir, "list directory"))? {
        let entry = entry.map_err(io_err(dir, "list directory"))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let p = entry.path();
        if !p.is_file() {
            continue;
        }
        if has_extension(&p, extensions) {
            names.push(name);
        }
    }
    if names.is_empty() {
        return Err(VolumeIoError::EmptyDirectory {
            path: dir.to_path_buf(),
            looked_for: extensions
                .iter()
                .map(|e| format!("*.{e}"))
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    names.sort_by(|a, b| natural_cmp(a, b));
    Ok(names.into_iter().map(|n| dir.join(n)).collect())
}

/// True if the extension of `p` is one of `extensions` (case-insensitive).
pub(crate) fn has_extension(p: &Path, extensions: &[&str]) -> bool {
    p.extension()
        .map(|e| {
            let e = e.to_string_lossy().to_ascii_lowercase();
            extensions.iter().any(|x| *x == e)
        })
        .unwrap_or(false)
}

/// Notes about gaps or duplicates in the numbering of sorted slice files (last digit run of
/// each file stem), e.g. "slice numbering jumps from 3 to 5".
pub(crate) fn numbering_notes(files: &[PathBuf]) -> Vec<String> {
    let numbers: Option<Vec<u64>> = files
        .iter()
        .map(|p| {
            let stem = p.file_stem()?.to_string_lossy().into_owned();
            let digits: String = stem
                .chars()
                .rev()
                .skip_while(|c| !c.is_ascii_digit())
                .take_while(|c| c.is_ascii_digit())
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect();
            digits.parse().ok()
        })
        .collect();
    let mut notes = Vec::new();
    if let Some(n) = numbers {
        for w in n.windows(2) {
            if w[1] == w[0] {
                notes.push(format!("two slice files carry the number {}", w[0]));
            } else if w[1] != w[0] + 1 {
                notes.push(format!(
                    "slice numbering jumps from {} to {} (missing slices?)",
                    w[0], w[1]
                ));
            }
        }
    }
    notes.truncate(10);
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec![
            "slice_10.tif",
            "slice_2.tif",
            "slice_1.tif",
            "slice_002b.tif",
            "a.tif",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            vec![
                "a.tif",
                "slice_1.tif",
                "slice_2.tif",
                "slice_002b.tif",
                "slice_10.tif"
            ]
        );
        assert_eq!(natural_cmp("x_01", "x_1"), Ordering::Less); // tie broken byte-wise
        assert_eq!(
            natural_cmp("s99999999999999999999999", "s100000000000000000000000"),
            Ordering::Less
        );
    }
}

//! Errors of the packing stage and of packing file I/O.

use std::path::PathBuf;

/// Everything that can go wrong when building, reading or writing a packing.
#[derive(Debug, thiserror::Error)]
pub enum PackingError {
    /// A parameter is outside its allowed range.
    #[error("packing parameter `{name}` = {value}: expected {expected}")]
    BadParam {
        /// Parameter name as in [`crate::PackingParams`].
        name: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// The label grid is not isotropic (radii in voxels would be ambiguous).
    #[error("the packing needs an isotropic voxel grid, got voxel size [x, y, z] = {0:?} m")]
    AnisotropicVoxels([f64; 3]),
    /// A grain of the grain table has no voxel in the label grid.
    #[error("grain {id} is in the grain table but has no voxel in the label grid")]
    EmptyGrain {
        /// Grain id.
        id: u32,
    },
    /// The label grid holds a label that the grain table does not list.
    #[error("label {label} occurs in the label grid (first at voxel (z, y, x) = {voxel:?}) but is not in the grain table")]
    UnknownLabel {
        /// The label.
        label: u32,
        /// First voxel `(z, y, x)` carrying it.
        voxel: [usize; 3],
    },
    /// A grain id occurs twice in the grain table (or twice as a clump).
    #[error("grain/clump id {0} appears more than once")]
    DuplicateGrain(u32),
    /// A bond names a grain that does not exist.
    #[error("bond ({a}, {b}) refers to grain/clump {missing}, which does not exist")]
    BondUnknownGrain {
        /// First grain of the bond.
        a: u32,
        /// Second grain of the bond.
        b: u32,
        /// The id that is missing.
        missing: u32,
    },
    /// A bond joins a grain to itself, or is listed twice.
    #[error("bond ({a}, {b}): {problem}")]
    BadBond {
        /// First grain of the bond.
        a: u32,
        /// Second grain of the bond.
        b: u32,
        /// What is wrong.
        problem: &'static str,
    },
    /// A value in a CSV file could not be used.
    #[error("{}: line {line}, column `{column}`: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number (the header is line 1).
        line: u64,
        /// Column name as in the header.
        column: String,
        /// What was wrong.
        message: String,
    },
    /// A CSV file's header is not the documented one.
    #[error("{}: header must be `{expected}`, found `{found}`", path.display())]
    CsvHeader {
        /// The file.
        path: PathBuf,
        /// The documented header.
        expected: &'static str,
        /// The header found.
        found: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file is not valid for another reason (JSON syntax, inconsistent tables).
    #[error("{}: {message}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
}

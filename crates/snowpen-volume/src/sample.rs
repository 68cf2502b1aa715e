//! Sample types a volume file may hold, and the volume of "whatever type was in the file".

use std::path::Path;

use ndarray::Array3;
use serde::{Deserialize, Serialize};
use snowpen_core::Volume;

use crate::VolumeIoError;

/// The sample (voxel value) types this crate reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleType {
    /// 8-bit unsigned integer.
    U8,
    /// 16-bit unsigned integer.
    U16,
    /// 32-bit IEEE float.
    F32,
}

impl SampleType {
    /// Bytes per sample.
    pub const fn bytes(self) -> usize {
        match self {
            SampleType::U8 => 1,
            SampleType::U16 => 2,
            SampleType::F32 => 4,
        }
    }

    /// Short name ("u8", "u16", "f32").
    pub const fn name(self) -> &'static str {
        match self {
            SampleType::U8 => "u8",
            SampleType::U16 => "u16",
            SampleType::F32 => "f32",
        }
    }
}

/// Byte order of multi-byte samples in a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    /// Least significant byte first (x86, "II" TIFF, `<` in NPY).
    Little,
    /// Most significant byte first ("MM" TIFF, `>` in NPY).
    Big,
}

impl ByteOrder {
    /// The byte order of this machine.
    pub const fn native() -> Self {
        if cfg!(target_endian = "little") {
            ByteOrder::Little
        } else {
            ByteOrder::Big
        }
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for u16 {}
    impl Sealed for f32 {}
}

/// A voxel value type readable and writable by this crate: `u8`, `u16` or `f32` (sealed).
pub trait Sample:
    Copy + Default + PartialEq + std::fmt::Debug + Send + Sync + 'static + sealed::Sealed
{
    /// The matching [`SampleType`].
    const TYPE: SampleType;
    /// Converts a typed volume into an [`AnyVolume`].
    fn into_any(volume: Volume<Self>) -> AnyVolume;
    /// Borrows the typed volume out of an [`AnyVolume`] if the types match.
    fn from_any(volume: &AnyVolume) -> Option<&Volume<Self>>;
    /// Reverses the byte order of every sample in place.
    fn swap_bytes_in_place(values: &mut [Self]);
    /// Appends the samples to `out` in the given byte order.
    fn extend_bytes(values: &[Self], order: ByteOrder, out: &mut Vec<u8>);
}

impl Sample for u8 {
    const TYPE: SampleType = SampleType::U8;
    fn into_any(volume: Volume<Self>) -> AnyVolume {
        AnyVolume::U8(volume)
    }
    fn from_any(volume: &AnyVolume) -> Option<&Volume<Self>> {
        match volume {
            AnyVolume::U8(v) => Some(v),
            _ => None,
        }
    }
    fn swap_bytes_in_place(_values: &mut [Self]) {}
    fn extend_bytes(values: &[Self], _order: ByteOrder, out: &mut Vec<u8>) {
        out.extend_from_slice(values);
    }
}

impl Sample for u16 {
    const TYPE: SampleType = SampleType::U16;
    fn into_any(volume: Volume<Self>) -> AnyVolume {
        AnyVolume::U16(volume)
    }
    fn from_any(volume: &AnyVolume) -> Option<&Volume<Self>> {
        match volume {
            AnyVolume::U16(v) => Some(v),
            _ => None,
        }
    }
    fn swap_bytes_in_place(values: &mut [Self]) {
        for v in values {
            *v = v.swap_bytes();
        }
    }
    fn extend_bytes(values: &[Self], order: ByteOrder, out: &mut Vec<u8>) {
        out.reserve(values.len() * 2);
        match order {
            ByteOrder::Little => values
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
            ByteOrder::Big => values
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_be_bytes())),
        }
    }
}

impl Sample for f32 {
    const TYPE: SampleType = SampleType::F32;
    fn into_any(volume: Volume<Self>) -> AnyVolume {
        AnyVolume::F32(volume)
    }
    fn from_any(volume: &AnyVolume) -> Option<&Volume<Self>> {
        match volume {
            AnyVolume::F32(v) => Some(v),
            _ => None,
        }
    }
    fn swap_bytes_in_place(values: &mut [Self]) {
        for v in values {
            *v = f32::from_bits(v.to_bits().swap_bytes());
        }
    }
    fn extend_bytes(values: &[Self], order: ByteOrder, out: &mut Vec<u8>) {
        out.reserve(values.len() * 4);
        match order {
            ByteOrder::Little => values
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
            ByteOrder::Big => values
                .iter()
                .for_each(|v| out.extend_from_slice(&v.to_be_bytes())),
        }
    }
}

/// Views a slice of samples as its raw bytes (native byte order), to read files straight into it.
pub(crate) fn as_bytes_mut<T: Sample>(values: &mut [T]) -> &mut [u8] {
    let len = std::mem::size_of_val(values);
    // SAFETY: u8, u16 and f32 (the only `Sample` types, the trait is sealed) have no padding and
    // every bit pattern is a valid value, so their memory may be viewed and written as bytes;
    // the byte slice covers exactly the same allocation and borrows it mutably.
    unsafe { std::slice::from_raw_parts_mut(values.as_mut_ptr().cast::<u8>(), len) }
}

/// Bytes of memory the kernel says are available (`MemAvailable`), if known.
fn mem_available_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kb: u64 = s
        .lines()
        .find(|l| l.starts_with("MemAvailable:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kb * 1024)
}

/// Fails with [`VolumeIoError::OutOfMemory`] if `bytes` exceed the memory available (for
/// readers whose library allocates the buffer itself).
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
pub(crate) fn ensure_available(path: &Path, bytes: u64) -> crate::Result<()> {
    match mem_available_bytes() {
        Some(avail) if bytes > avail => Err(VolumeIoError::OutOfMemory {
            path: path.to_path_buf(),
            bytes,
            detail: format!("more than the {} MiB available", avail >> 20),
        }),
        _ => Ok(()),
    }
}

/// Largest ratio of decoded volume bytes to the bytes of the files read that TIFF and PNG
/// readers accept: above the largest expansion of their compressions (deflate ≤ 1032:1, LZW
/// < 4096:1 with 12-bit codes, PackBits ≤ 64:1), so only a header lying about the image size
/// is refused.
pub const MAX_EXPANSION: u64 = 4096;

/// Fails with [`VolumeIoError::OutOfMemory`] if a volume of `shape_zyx` samples of `sample_bytes`
/// bytes is more than [`MAX_EXPANSION`] × `input_bytes` (+ 64 KiB): the header declares more
/// data than the files can hold.
pub(crate) fn check_justified(
    path: &Path,
    shape_zyx: [usize; 3],
    sample_bytes: usize,
    input_bytes: u64,
) -> crate::Result<()> {
    let bytes = shape_zyx
        .iter()
        .try_fold(sample_bytes as u64, |a, &b| a.checked_mul(b as u64));
    let limit = input_bytes
        .saturating_mul(MAX_EXPANSION)
        .saturating_add(1 << 16);
    match bytes {
        Some(b) if b <= limit => Ok(()),
        b => Err(VolumeIoError::OutOfMemory {
            path: path.to_path_buf(),
            bytes: b.unwrap_or(u64::MAX),
            detail: format!(
                "the header declares shape (z, y, x) = {shape_zyx:?} of {sample_bytes}-byte \
                 samples, more than {MAX_EXPANSION} × the {input_bytes} bytes of the file(s) \
                 can hold (corrupt image size?)"
            ),
        }),
    }
}

/// Total size [bytes] of `files` (0 for a file that cannot be read).
pub(crate) fn total_bytes(files: &[std::path::PathBuf]) -> u64 {
    files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum()
}

/// Allocates the final zeroed array once (lazily zeroed pages from the allocator).
///
/// Fails with [`VolumeIoError::OutOfMemory`] instead of aborting when the shape (e.g. from a
/// corrupt header) overflows, exceeds the memory available, or the allocation fails.
pub(crate) fn alloc_zeroed<T: Sample>(
    path: &Path,
    shape_zyx: [usize; 3],
) -> crate::Result<Array3<T>> {
    let oom = |detail: String, bytes: u64| VolumeIoError::OutOfMemory {
        path: path.to_path_buf(),
        bytes,
        detail,
    };
    let n = shape_zyx
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .filter(|n| {
            n.checked_mul(std::mem::size_of::<T>())
                .is_some_and(|b| b <= isize::MAX as usize)
        })
        .ok_or_else(|| {
            oom(
                format!("shape (z, y, x) = {shape_zyx:?} overflows"),
                u64::MAX,
            )
        })?;
    let shape = (shape_zyx[0], shape_zyx[1], shape_zyx[2]);
    if n == 0 {
        return Ok(Array3::from_elem(shape, T::default()));
    }
    let bytes = (n * std::mem::size_of::<T>()) as u64;
    if let Some(avail) = mem_available_bytes() {
        if bytes > avail {
            return Err(oom(
                format!(
                    "shape (z, y, x) = {shape_zyx:?} needs more than the {} MiB available",
                    avail >> 20
                ),
                bytes,
            ));
        }
    }
    let layout = std::alloc::Layout::array::<T>(n).map_err(|e| oom(e.to_string(), bytes))?;
    // SAFETY: `layout` has non-zero size (n > 0, T is not zero-sized). The memory is zeroed, and
    // all-zero bytes are a valid u8, u16 and f32 (the only `Sample` types). `Vec::from_raw_parts`
    // gets the pointer from the global allocator with exactly the layout a `Vec<T>` of capacity
    // `n` uses, and length = capacity = n initialised elements.
    let v = unsafe {
        let ptr = std::alloc::alloc_zeroed(layout).cast::<T>();
        if ptr.is_null() {
            return Err(oom("the allocation failed".into(), bytes));
        }
        Vec::from_raw_parts(ptr, n, n)
    };
    Ok(Array3::from_shape_vec(shape, v).expect("length matches shape"))
}

/// A volume of whatever sample type the file held.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyVolume {
    /// 8-bit unsigned samples.
    U8(Volume<u8>),
    /// 16-bit unsigned samples.
    U16(Volume<u16>),
    /// 32-bit float samples.
    F32(Volume<f32>),
}

macro_rules! each {
    ($self:expr, $v:ident => $body:expr) => {
        match $self {
            AnyVolume::U8($v) => $body,
            AnyVolume::U16($v) => $body,
            AnyVolume::F32($v) => $body,
        }
    };
}

impl AnyVolume {
    /// The sample type.
    pub fn sample_type(&self) -> SampleType {
        match self {
            AnyVolume::U8(_) => SampleType::U8,
            AnyVolume::U16(_) => SampleType::U16,
            AnyVolume::F32(_) => SampleType::F32,
        }
    }

    /// Shape `(z, y, x)`.
    pub fn shape(&self) -> [usize; 3] {
        each!(self, v => v.shape())
    }

    /// Voxel size `[δx, δy, δz]` [m].
    pub fn voxel_size_m(&self) -> [f64; 3] {
        each!(self, v => v.voxel_size_m)
    }

    /// Origin (corner of voxel (0, 0, 0)) `[x, y, z]` [m].
    pub fn origin_m(&self) -> [f64; 3] {
        each!(self, v => v.origin_m)
    }

    /// Size of the sample data in bytes.
    pub fn data_bytes(&self) -> usize {
        each!(self, v => v.len()) * self.sample_type().bytes()
    }

    /// Copies out a sub-volume (see [`Volume::crop`]); indices and sizes are `(z, y, x)`.
    pub fn crop(&self, start_zyx: [usize; 3], size_zyx: [usize; 3]) -> crate::Result<AnyVolume> {
        Ok(match self {
            AnyVolume::U8(v) => AnyVolume::U8(v.crop(start_zyx, size_zyx)?),
            AnyVolume::U16(v) => AnyVolume::U16(v.crop(start_zyx, size_zyx)?),
            AnyVolume::F32(v) => AnyVolume::F32(v.crop(start_zyx, size_zyx)?),
        })
    }

    /// The `u8` volume, if that is the type.
    pub fn as_u8(&self) -> Option<&Volume<u8>> {
        u8::from_any(self)
    }

    /// The `u16` volume, if that is the type.
    pub fn as_u16(&self) -> Option<&Volume<u16>> {
        u16::from_any(self)
    }

    /// The `f32` volume, if that is the type.
    pub fn as_f32(&self) -> Option<&Volume<f32>> {
        f32::from_any(self)
    }

    pub(crate) fn set_geometry(&mut self, voxel_size_m: [f64; 3], origin_m: [f64; 3]) {
        each!(self, v => { v.voxel_size_m = voxel_size_m; v.origin_m = origin_m; })
    }
}

impl<T: Sample> From<Volume<T>> for AnyVolume {
    fn from(v: Volume<T>) -> Self {
        T::into_any(v)
    }
}

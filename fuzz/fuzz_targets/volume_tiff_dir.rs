//! A directory of TIFF slices: the input is both slices.
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let p = common::write_case("tifdir", "slice_0000.tif", data);
    std::fs::write(p.with_file_name("slice_0001.tif"), data).unwrap();
    common::volume(p.parent().unwrap(), &["slice_0000.tif", "slice_0001.tif", "tifdir"]);
});

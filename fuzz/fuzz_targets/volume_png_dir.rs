//! A directory of PNG slices: the input is both slices.
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let p = common::write_case("pngdir", "slice_0000.png", data);
    std::fs::write(p.with_file_name("slice_0001.png"), data).unwrap();
    common::volume(p.parent().unwrap(), &["slice_0000.png", "slice_0001.png", "pngdir"]);
});

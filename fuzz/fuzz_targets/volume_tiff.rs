//! A TIFF volume file: any bytes.
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let p = common::write_case("tif", "v.tif", data);
    common::volume(&p, &["v.tif"]);
});

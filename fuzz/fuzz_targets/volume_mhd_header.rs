//! A MetaImage header (`.mhd`) pointing to `v.raw` (240 bytes: 4 × 5 × 6 u8 or 4 × 5 × 3 u16).
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let p = common::write_case("mhd", "v.mhd", data);
    std::fs::write(p.with_file_name("v.raw"), [7u8; 240]).unwrap();
    common::volume(&p, &["v.mhd", "v.raw"]);
});

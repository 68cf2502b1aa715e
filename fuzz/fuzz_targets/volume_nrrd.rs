//! A NRRD file (attached data, or detached data naming `v.raw`, 240 bytes).
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let p = common::write_case("nrrd", "v.nrrd", data);
    std::fs::write(p.with_file_name("v.raw"), [7u8; 240]).unwrap();
    common::volume(&p, &["v.nrrd", "v.raw"]);
});

//! A NumPy `.npy` volume: any bytes.
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let p = common::write_case("npy", "v.npy", data);
    common::volume(&p, &["v.npy"]);
});

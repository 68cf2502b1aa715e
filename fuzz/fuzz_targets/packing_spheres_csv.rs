//! External packing spheres CSV (with a valid bonds file).
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let sp = common::write_case("pk", "spheres.csv", data);
    let bp = sp.with_file_name("bonds.csv");
    std::fs::write(&bp, common::BONDS).unwrap();
    common::packing(&sp, &bp);
});

//! External packing bonds CSV (with a valid spheres file).
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let bp = common::write_case("pk", "bonds.csv", data);
    let sp = bp.with_file_name("spheres.csv");
    std::fs::write(&sp, common::SPHERES).unwrap();
    common::packing(&sp, &bp);
});

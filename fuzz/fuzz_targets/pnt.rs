//! `.pnt` SMP files: any bytes.
#![no_main]
#[path = "common.rs"]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::profile(&common::write_case("pnt", "case.pnt", data));
});

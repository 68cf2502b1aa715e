//! TOML configuration: parsed, then every stage of the synthetic chain built from it.
#![no_main]
#[path = "common.rs"]
mod common;
use snowpen::config::Config;
use snowpen::pipeline::{Pipeline, Source};
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = common::write_case("toml", "case.toml", data);
    match Config::load(&path) {
        Err(e) => common::assert_names(&format!("{e:#}"), "case.toml"),
        Ok(c) => {
            let work = path.with_file_name("work");
            if let Ok(p) = Pipeline::new(c, Source::Synth, &work) {
                let _ = p.build();
            }
        }
    }
});

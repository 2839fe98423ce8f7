//! The cell configuration (`host::controller::config::RunConfig::parse`, TOML): any
//! text must parse or fail with an error, and a configuration that parses must give
//! the controller's settings (cycle, client, insertion, stability) without a panic.
#![no_main]

use std::path::Path;

use host::controller::config::RunConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(config) = RunConfig::parse(text, Path::new("/cell"), "fuzz.toml") else {
        return;
    };
    let _ = config.cycle();
    let _ = config.client_config();
    let _ = config.insertion_settings();
    let _ = config.stability();
    let _ = config.feed();
});

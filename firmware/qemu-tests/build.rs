//! Computes, on the build machine (x86), what the Cortex-M4F must reproduce: the
//! same `shared` code on the same inputs (`src/cases.rs`). Writes
//! `$OUT_DIR/expected.rs` with exact f32 bit patterns and bytes, and puts the
//! mps2-an386 memory map where cortex-m-rt's `link.x` finds it.
#[path = "src/cases.rs"]
#[allow(dead_code)]
mod cases;

use std::fmt::Write as _;

use shared::frames::Wrench;
use shared::gmr::CellGmr;
use shared::link::{MAX_FRAME, encode};

fn bits(values: &[f32]) -> String {
    let items: Vec<String> = values
        .iter()
        .map(|v| format!("f32::from_bits({:#010x})", v.to_bits()))
        .collect();
    format!("[{}]", items.join(", "))
}

fn main() {
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory-mps2-an386.x", out.join("memory.x")).expect("memory map copied");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg=-Tlink.x");
    println!("cargo:rerun-if-changed=memory-mps2-an386.x");
    println!("cargo:rerun-if-changed=src/cases.rs");

    let gmr = CellGmr::compile(&cases::mixture()).expect("the test mixture compiles");
    let model = postcard::to_stdvec(&gmr).expect("the model serialises");
    let tip = cases::sensor_to_tip();
    let mut s = String::new();
    writeln!(s, "/// The compiled model, postcard bytes.").unwrap();
    writeln!(s, "pub const MODEL: [u8; {}] = {:?};", model.len(), model).unwrap();
    writeln!(s, "/// Corrective velocity per probe.").unwrap();
    writeln!(s, "pub const VELOCITY: [[f32; 4]; {}] = [", cases::PROBES).unwrap();
    for p in cases::probes() {
        let v = gmr
            .evaluate(&Wrench::from_array(p))
            .expect("probes are finite");
        writeln!(s, "    {},", bits(&v)).unwrap();
    }
    writeln!(s, "];").unwrap();
    writeln!(
        s,
        "/// Each probe read as a sensor wrench, moved to the tip."
    )
    .unwrap();
    writeln!(s, "pub const TIP_WRENCH: [[f32; 6]; {}] = [", cases::PROBES).unwrap();
    for p in cases::probes() {
        let w = tip.wrench(&Wrench::from_array(p)).to_array();
        writeln!(s, "    {},", bits(&w)).unwrap();
    }
    writeln!(s, "];").unwrap();
    writeln!(s, "/// The link frames of `cases::messages()`.").unwrap();
    writeln!(s, "pub const FRAMES: [&[u8]; {}] = [", cases::MESSAGES).unwrap();
    for m in cases::messages() {
        let mut f = [0u8; MAX_FRAME];
        let n = encode(&m, &mut f).expect("messages fit a frame");
        writeln!(s, "    &{:?},", &f[..n]).unwrap();
    }
    writeln!(s, "];").unwrap();
    std::fs::write(out.join("expected.rs"), s).expect("expected values written");
}

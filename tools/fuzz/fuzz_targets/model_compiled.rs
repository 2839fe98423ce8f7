//! Compiled model files (`host::model::CompiledModel::load`): raw bytes as a file, or
//! (mode byte odd) a postcard body given the magic and its correct CRC, so the
//! evaluator's decoding is reached. A model that loads must evaluate any finite
//! wrench to a value or an error, and save and load again to the same model.
#![no_main]

use host::model::CompiledModel;
use libfuzzer_sys::fuzz_target;
use nalgebra::Vector3;
use pegctl_fuzz::{CRC32C, mode, scratch};
use shared::frames::{Tip, Wrench};

fuzz_target!(|data: &[u8]| {
    let (framed, rest) = mode(data);
    let path = scratch("model.gmr");
    if framed {
        let mut bytes = CompiledModel::MAGIC.to_vec();
        bytes.extend_from_slice(rest);
        let crc = CRC32C.checksum(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        std::fs::write(&path, bytes).unwrap();
    } else {
        std::fs::write(&path, rest).unwrap();
    }
    let Ok(gmr) = CompiledModel::load(&path) else {
        return;
    };
    for (f, m) in [(0.0, 0.0), (5.0, 0.1), (-40.0, 2.0), (1e6, -1e3)] {
        let w = Wrench::<Tip>::new(Vector3::new(f, -f, 2.0 * f), Vector3::new(m, -m, m));
        let _ = gmr.evaluate(&w);
        let _ = gmr.blend(&w);
    }
    CompiledModel::save(&gmr, &path).expect("a loaded model saves");
    let again = CompiledModel::load(&path).expect("a saved model loads");
    assert_eq!(again, gmr);
});

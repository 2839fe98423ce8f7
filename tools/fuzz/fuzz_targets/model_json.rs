//! JSON model files (`host::model::ModelFile::load`): raw bytes as a file, or (mode
//! byte odd) JSON that parses as a model, resealed with its correct checksum so the
//! checks behind the checksum (format, version, channels, scaling) are reached. A
//! model that loads must compile or fail with an error, and save and load again to
//! the same model.
#![no_main]

use host::model::ModelFile;
use libfuzzer_sys::fuzz_target;
use pegctl_fuzz::{mode, scratch};

fuzz_target!(|data: &[u8]| {
    let (framed, rest) = mode(data);
    let path = scratch("model.json");
    if framed {
        let Ok(file) = serde_json::from_slice::<ModelFile>(rest) else {
            return;
        };
        let Ok(text) = serde_json::to_string(&file.seal()) else {
            return;
        };
        std::fs::write(&path, text).unwrap();
    } else {
        std::fs::write(&path, rest).unwrap();
    }
    let Ok(model) = ModelFile::load(&path) else {
        return;
    };
    let _ = model.compile(&path);
    model.save(&path).expect("a loaded model saves");
    let again = ModelFile::load(&path).expect("a saved model loads");
    assert_eq!(again, model);
});

//! Charts are real PNG files of the size asked for, with or without a system font.
use host::plot::{Series, panels};

#[test]
fn panels_write_a_png_of_the_expected_size() {
    let path = std::env::temp_dir().join(format!("plot-test-{}.png", std::process::id()));
    let sine: Vec<(f64, f64)> = (0..200)
        .map(|i| (i as f64 * 0.01, (i as f64 * 0.1).sin()))
        .collect();
    panels(
        &path,
        "test",
        "t",
        &[
            (
                "a",
                vec![Series {
                    name: "sin",
                    points: sine.clone(),
                }],
            ),
            (
                "b",
                vec![Series {
                    name: "sin",
                    points: sine,
                }],
            ),
        ],
    )
    .expect("drawn");
    let bytes = std::fs::read(&path).expect("written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "a PNG signature");
    // IHDR: width and height, big-endian, at bytes 16..24: 1000 × 300 per panel.
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 1000);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 600);
}

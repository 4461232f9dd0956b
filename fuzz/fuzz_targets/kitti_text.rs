//! The text parsers of a SemanticKITTI sequence: `poses.txt`, `calib.txt` and the YAML label
//! config. Any input is an error or a value, never a panic; parsed poses convert to velodyne
//! poses without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let poses = semgrid::kitti::parse_poses(text, "poses.txt");
    let tr = semgrid::kitti::parse_calib_tr(text, "calib.txt");
    if let (Ok(p), Ok(tr)) = (poses, tr) {
        let _ = semgrid::kitti::velodyne_poses(&p, &tr, "calib.txt");
    }
    let _ = semgrid::labelconfig::parse_learning_map(text, "config.yaml");
});

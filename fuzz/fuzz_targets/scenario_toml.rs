//! Fuzz target `scenario_toml`: arbitrary text as a scenario file
//! (`agdrp::sim::Scenario::from_toml`: TOML, unknown keys refused, every value range-checked).
//! Invariants: nothing panics; an accepted scenario serialises back to TOML that parses to
//! the same scenario (same canonical SHA-256); an accepted grid of modest size builds.
#![no_main]

use agdrp::agent::policy_file::scenario_sha256;
use agdrp::sim::Scenario;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let text = agdrp_fuzz::text(data);
    let base = Path::new("/nonexistent-fuzz-base");
    let Ok(s) = Scenario::from_toml(&text, base) else {
        return;
    };
    if let Ok(again) = toml::to_string(&s) {
        match Scenario::from_toml(&again, base) {
            Ok(back) => assert_eq!(scenario_sha256(&back), scenario_sha256(&s), "{again}"),
            Err(e) => panic!("an accepted scenario does not read back: {e}\n{again}"),
        }
    }
    // A `network.file` would be read from the disk (a path of the operator's choosing):
    // only the grid is built, and only a small one (up to 1000 × 1000 is valid, and slow).
    if s.network.file.is_none() && s.network.rows * s.network.cols <= 400 {
        if let Err(e) = s.build_network() {
            panic!("a valid grid does not build: {e}");
        }
    }
});

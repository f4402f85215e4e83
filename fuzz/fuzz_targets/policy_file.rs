//! Fuzz target `policy_file`: arbitrary bytes as a policy file (`*.safetensors`,
//! docs/POLICY_FORMAT.md): the safetensors header and data length, the `agdrp` metadata JSON,
//! format and version, and the tensors against the declared network
//! (`agdrp::agent::policy_file::PolicyFile::from_bytes`); an accepted file is then fitted to
//! the `tiny` scenario and built into a CPU policy (`LearnedPolicy::from_file`), as the server's
//! `SetPolicy` and `agdrp evaluate` do. Invariants: nothing panics or aborts, nothing
//! allocates more than the input backs.
#![no_main]

use agdrp::agent::learned::LearnedPolicy;
use agdrp::agent::policy_file::{scenario_sha256, PolicyFile};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.safetensors");
    let Ok(file) = PolicyFile::from_bytes(path, data) else {
        return;
    };
    let (scenario, net) = agdrp_fuzz::tiny();
    let _ = file.fits(path, scenario, &scenario_sha256(scenario), net);
    let _ = LearnedPolicy::from_file(&file, path, scenario, net, tch::Device::Cpu);
});

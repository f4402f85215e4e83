//! Shared fixtures of the fuzz targets: the networks and the cell the decoders are checked
//! against, built once per process (a target runs millions of inputs in one process).

use agdrp::model::Network;
use agdrp::sim::Scenario;
use std::sync::OnceLock;

/// A built-in scenario by name. The fixtures are the project's own files: a failure here is a
/// broken build, not a finding, so it panics at once with the reason.
pub fn scenario(name: &str) -> Scenario {
    match agdrp::cli::load_scenario(name) {
        Ok(s) => s,
        Err(e) => panic!("fixture scenario {name}: {e:#}"),
    }
}

/// The network of the built-in `paper` scenario (the Annex A grid).
pub fn paper_network() -> &'static Network {
    static NET: OnceLock<Network> = OnceLock::new();
    NET.get_or_init(|| match scenario("paper").build_network() {
        Ok(n) => n,
        Err(e) => panic!("fixture network: {e}"),
    })
}

/// The `tiny` scenario and its network.
pub fn tiny() -> &'static (Scenario, Network) {
    static TINY: OnceLock<(Scenario, Network)> = OnceLock::new();
    TINY.get_or_init(|| {
        let s = scenario("tiny");
        match s.build_network() {
            Ok(n) => (s, n),
            Err(e) => panic!("fixture network: {e}"),
        }
    })
}

/// Input bytes as text: invalid UTF-8 is replaced, so every input reaches the parser (the
/// parsers take `&str`; what a file or a socket gives them was decoded the same lossy way or
/// refused before).
pub fn text(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}

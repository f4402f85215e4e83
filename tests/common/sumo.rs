//! Eclipse SUMO for the tests (issue #26): the cached venv `scripts/sumo-env` provisions
//! (installing it on first use, as `make test`'s test-deps step does), never a SUMO assumed
//! to be on the machine.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The attributes of one XML element's line, `name="value"` pairs (values unescaped).
pub fn attrs(line: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut rest = line;
    while let Some(eq) = rest.find("=\"") {
        let name = rest[..eq].rsplit(' ').next().unwrap_or("").to_owned();
        let after = &rest[eq + 2..];
        let end = after.find('"').expect("a closing quote");
        let value = after[..end]
            .replace("&gt;", ">")
            .replace("&lt;", "<")
            .replace("&amp;", "&");
        out.insert(name, value);
        rest = &after[end + 1..];
    }
    out
}

/// The SUMO venv: its python (with sumolib, traci, libsumo, lxml) and SUMO_HOME.
pub struct Sumo {
    pub python: PathBuf,
    pub home: PathBuf,
}

fn script(arg: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = Command::new(root.join("scripts/sumo-env"))
        .arg(arg)
        .output()
        .expect("run scripts/sumo-env");
    assert!(
        o.status.success(),
        "scripts/sumo-env {arg} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    PathBuf::from(String::from_utf8_lossy(&o.stdout).trim())
}

/// Provisions (or finds) the venv; panics naming the script's error if it cannot.
pub fn sumo() -> Sumo {
    Sumo {
        python: script("--print-python"),
        home: script("--print-sumo-home"),
    }
}

impl Sumo {
    /// One of SUMO's XML schemas, e.g. `fcd_file.xsd`.
    pub fn xsd(&self, name: &str) -> PathBuf {
        self.home.join("data/xsd").join(name)
    }

    /// Runs a python snippet (argv after it: `args`) in the venv with SUMO_HOME set; its
    /// stdout, or a panic with its stderr.
    pub fn python(&self, code: &str, args: &[&str]) -> String {
        let o = Command::new(&self.python)
            .arg("-c")
            .arg(code)
            .args(args)
            .env("SUMO_HOME", &self.home)
            .output()
            .expect("run the SUMO venv's python");
        assert!(
            o.status.success(),
            "python failed: {}\n{}",
            String::from_utf8_lossy(&o.stderr),
            String::from_utf8_lossy(&o.stdout)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// Why `xml` is not valid against SUMO's schema `xsd` (None: valid), by lxml.
    pub fn schema_errors(&self, xml: &Path, xsd: &str) -> Option<String> {
        let out = self.python(
            "import sys\nfrom lxml import etree\n\
             s = etree.XMLSchema(etree.parse(sys.argv[2]))\n\
             ok = s.validate(etree.parse(sys.argv[1]))\n\
             print('valid' if ok else s.error_log)",
            &[&xml.to_string_lossy(), &self.xsd(xsd).to_string_lossy()],
        );
        (out.trim() != "valid").then_some(out)
    }

    /// Runs one of SUMO's programs (`bin/NAME`, e.g. `netgenerate`) with `args`; panics
    /// with its stderr.
    pub fn bin(&self, name: &str, args: &[&std::ffi::OsStr]) {
        let o = Command::new(self.home.join("bin").join(name))
            .args(args)
            .env("SUMO_HOME", &self.home)
            .output()
            .expect("run a SUMO program");
        assert!(
            o.status.success(),
            "{name} failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }

    /// Makes a network with SUMO's `netgenerate` (`args`, e.g. `--grid …`) into `out`.
    pub fn netgenerate(&self, out: &Path, args: &[&str]) {
        let mut argv: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
        argv.extend([std::ffi::OsStr::new("-o"), out.as_os_str()]);
        self.bin("netgenerate", &argv);
    }

    /// Runs one of SUMO's tools (`tools/NAME.py`) with `args` in the folder `cwd` (some write
    /// files of their own there); panics with its stderr.
    pub fn tool(&self, cwd: &Path, name: &str, args: &[&str]) -> String {
        let o = Command::new(&self.python)
            .arg(self.home.join("tools").join(name))
            .args(args)
            .current_dir(cwd)
            .env("SUMO_HOME", &self.home)
            .output()
            .expect("run a SUMO tool");
        assert!(
            o.status.success(),
            "{name} failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    }
}

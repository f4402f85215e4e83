//! A throwaway PKI for the TLS tests (rcgen): a CA, a server certificate for 127.0.0.1 and
//! `localhost`, and client certificates whose SANs name vehicle ids, as PEM files in a
//! temporary directory.

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::path::{Path, PathBuf};

/// The CA and where its files are.
pub struct Pki {
    pub dir: tempfile::TempDir,
    ca_params: CertificateParams,
    ca_key: KeyPair,
}

/// A certificate and its key, as PEM files.
pub struct Pair {
    pub cert: PathBuf,
    pub key: PathBuf,
}

impl Pki {
    /// A new CA, its certificate written to `ca.pem`.
    pub fn new() -> Pki {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let ca_key = KeyPair::generate().expect("a CA key");
        let mut p = CertificateParams::new(Vec::<String>::new()).expect("CA params");
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        p.distinguished_name
            .push(DnType::CommonName, "agdrp test CA");
        let ca = p.self_signed(&ca_key).expect("the CA certificate");
        std::fs::write(dir.path().join("ca.pem"), ca.pem()).expect("ca.pem");
        Pki {
            dir,
            ca_params: p,
            ca_key,
        }
    }

    /// The CA's certificate.
    pub fn ca(&self) -> PathBuf {
        self.dir.path().join("ca.pem")
    }

    fn issue(&self, stem: &str, names: &[&str], usage: ExtendedKeyUsagePurpose) -> Pair {
        let key = KeyPair::generate().expect("a key");
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        let mut p = CertificateParams::new(names).expect("valid names");
        p.extended_key_usages = vec![usage];
        p.distinguished_name.push(DnType::CommonName, stem);
        let issuer = Issuer::from_params(&self.ca_params, &self.ca_key);
        let cert = p.signed_by(&key, &issuer).expect("signed");
        let at = |ext: &str| self.dir.path().join(format!("{stem}{ext}"));
        write(&at(".pem"), &cert.pem());
        write(&at("-key.pem"), &key.serialize_pem());
        Pair {
            cert: at(".pem"),
            key: at("-key.pem"),
        }
    }

    /// The server's certificate (SANs `localhost` and `127.0.0.1`).
    pub fn server(&self) -> Pair {
        self.issue(
            "server",
            &["localhost", "127.0.0.1"],
            ExtendedKeyUsagePurpose::ServerAuth,
        )
    }

    /// A client certificate naming `vehicles` (DNS SANs).
    pub fn client(&self, stem: &str, vehicles: &[&str]) -> Pair {
        self.issue(stem, vehicles, ExtendedKeyUsagePurpose::ClientAuth)
    }
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

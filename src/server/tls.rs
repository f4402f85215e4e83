//! Transport security for the gRPC port: TLS, and mutual TLS that names the vehicle.
//!
//! `--tls-cert/--tls-key` (PEM) make the gRPC port speak TLS (rustls, through tonic);
//! `--tls-client-ca` also requires every client to present a certificate signed by that CA,
//! and the names in it (SAN DNS names, or `urn:agdrp:vehicle:<id>` URIs:
//! [`crate::server::identity::certificate_names`]) are the vehicle ids the connection may
//! speak for. The HTTP port is not covered: terminate TLS in front of it (docs/SECURITY.md).

use super::ServerError;
use std::path::{Path, PathBuf};
use tonic::transport::{Certificate, Identity, ServerTlsConfig};

/// The PEM files of the gRPC port's TLS.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlsConfig {
    /// The server's certificate chain.
    pub cert: PathBuf,
    /// Its private key.
    pub key: PathBuf,
    /// The CA that signs client certificates (mutual TLS); None: clients are not asked.
    pub client_ca: Option<PathBuf>,
}

/// A PEM file's bytes, or an error naming the flag and the file.
fn read_pem(flag: &str, path: &Path) -> Result<Vec<u8>, ServerError> {
    let bytes = std::fs::read(path).map_err(|e| {
        ServerError::Config(format!("{flag} {}: cannot read it: {e}", path.display()))
    })?;
    if !bytes.windows(11).any(|w| w == b"-----BEGIN ") {
        return Err(ServerError::Config(format!(
            "{flag} {}: not a PEM file (no -----BEGIN line)",
            path.display()
        )));
    }
    Ok(bytes)
}

impl TlsConfig {
    /// Whether clients must present a certificate.
    pub fn is_mutual(&self) -> bool {
        self.client_ca.is_some()
    }

    /// tonic's server configuration (reads the files; errors name the flag and the file).
    pub fn server_config(&self) -> Result<ServerTlsConfig, ServerError> {
        let cert = read_pem("--tls-cert", &self.cert)?;
        let key = read_pem("--tls-key", &self.key)?;
        let mut cfg = ServerTlsConfig::new().identity(Identity::from_pem(cert, key));
        if let Some(ca) = &self.client_ca {
            let ca = read_pem("--tls-client-ca", ca)?;
            cfg = cfg
                .client_ca_root(Certificate::from_pem(ca))
                .client_auth_optional(false);
        }
        Ok(cfg)
    }
}

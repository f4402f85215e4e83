//! Where a policy swap may read a policy file from, and how much of it.
//!
//! A swap (`SetPolicy`, `PUT /api/v1/policy`) names a file on the server; [`read_policy`]
//! reads it only if, in this order:
//!
//! 1. the server has a policy directory (`--policy-dir`; by default the directory of the
//!    policy file it started with, else none and every file swap is refused);
//! 2. the path (absolute, or relative to the server's working directory like `--policy`) lies
//!    under that directory once `.` and `..` are resolved — checked before the file system is
//!    asked anything, so a refusal tells nothing about files elsewhere;
//! 3. its canonical path (every symlink resolved) still lies under the directory's canonical
//!    path, so a symlink out of the directory is refused;
//! 4. it is a regular file (not a FIFO, device, socket or directory: `/dev/zero` and a FIFO
//!    would never end) of at most `max_bytes` — checked on its metadata before it is opened,
//!    and again on the opened file (opened non-blocking and without following a symlink,
//!    so a file swapped for a FIFO or link meanwhile cannot hang or escape);
//! 5. it does not grow past `max_bytes` while it is read (at most `max_bytes + 1` are read).
//!
//! The file is read once, here; the policy is built from these bytes, so what was checked is
//! what is loaded. A leaf.

use std::io::Read;
use std::path::{Component, Path, PathBuf};

/// Why a policy file was not read (nothing changed).
#[derive(Debug, thiserror::Error)]
pub enum PolicyFileError {
    #[error(
        "policy files cannot be swapped in: the server has no policy directory \
         (start it with --policy-dir DIR); analytic router names still work"
    )]
    NoDirectory,
    #[error("the policy directory {dir:?} cannot be used: {error}")]
    Directory { dir: PathBuf, error: std::io::Error },
    #[error("policy {path:?} is outside the policy directory {dir:?}")]
    Outside { path: PathBuf, dir: PathBuf },
    #[error("policy {path:?}: {error}")]
    Unreadable {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("policy {path:?} is not a regular file (it is a {kind})")]
    NotRegular { path: PathBuf, kind: &'static str },
    #[error("policy {path:?} is {size} bytes, over the limit of {max} bytes (--policy-max-bytes)")]
    TooLarge { path: PathBuf, size: u64, max: u64 },
    #[error("policy {path:?} grew past the limit of {max} bytes while it was read")]
    Grew { path: PathBuf, max: u64 },
}

/// A policy file that passed every check: its canonical path and its bytes.
#[derive(Debug)]
pub struct PolicyBytes {
    pub path: PathBuf,
    pub bytes: Vec<u8>,
}

/// Reads the policy file `spec` if it passes every check above (`dir`: the policy directory).
pub fn read_policy(
    dir: Option<&Path>,
    spec: &Path,
    max_bytes: u64,
) -> Result<PolicyBytes, PolicyFileError> {
    let dir = dir.ok_or(PolicyFileError::NoDirectory)?;
    let outside = || PolicyFileError::Outside {
        path: spec.to_owned(),
        dir: dir.to_owned(),
    };
    let root = dir
        .canonicalize()
        .map_err(|error| PolicyFileError::Directory {
            dir: dir.to_owned(),
            error,
        })?;
    let cwd = std::env::current_dir().map_err(|error| PolicyFileError::Directory {
        dir: dir.to_owned(),
        error,
    })?;
    // Lexically first (`dir` as given, or as it resolves), so nothing outside is looked at.
    let lexical = normalise(&cwd.join(spec));
    if !(lexical.starts_with(normalise(&cwd.join(dir))) || lexical.starts_with(&root)) {
        return Err(outside());
    }
    let unreadable = |error| PolicyFileError::Unreadable {
        path: spec.to_owned(),
        error,
    };
    let path = spec.canonicalize().map_err(unreadable)?;
    if !path.starts_with(&root) {
        return Err(outside());
    }
    check_kind(
        &path,
        &std::fs::metadata(&path).map_err(unreadable)?,
        max_bytes,
    )?;
    let file = open_no_follow(&path).map_err(unreadable)?;
    let meta = file.metadata().map_err(unreadable)?;
    check_kind(&path, &meta, max_bytes)?;
    let mut bytes = Vec::with_capacity(usize::try_from(meta.len()).unwrap_or(0));
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(unreadable)?;
    if bytes.len() as u64 > max_bytes {
        return Err(PolicyFileError::Grew {
            path,
            max: max_bytes,
        });
    }
    Ok(PolicyBytes { path, bytes })
}

/// `p` with `.` dropped and each `..` taking off the component before it (no file system).
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// A regular file of at most `max` bytes, or why not.
fn check_kind(path: &Path, meta: &std::fs::Metadata, max: u64) -> Result<(), PolicyFileError> {
    if !meta.is_file() {
        return Err(PolicyFileError::NotRegular {
            path: path.to_owned(),
            kind: kind_of(&meta.file_type()),
        });
    }
    if meta.len() > max {
        return Err(PolicyFileError::TooLarge {
            path: path.to_owned(),
            size: meta.len(),
            max,
        });
    }
    Ok(())
}

fn kind_of(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "FIFO";
        }
        if t.is_char_device() {
            return "character device";
        }
        if t.is_block_device() {
            return "block device";
        }
        if t.is_socket() {
            return "socket";
        }
    }
    if t.is_dir() {
        "directory"
    } else if t.is_symlink() {
        "symbolic link"
    } else {
        "special file"
    }
}

/// Opens `path` for reading without blocking (a FIFO put there meanwhile) and without
/// following a final symlink (one put there meanwhile).
fn open_no_follow(path: &Path) -> std::io::Result<std::fs::File> {
    let mut o = std::fs::OpenOptions::new();
    o.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.custom_flags(libc::O_NONBLOCK | libc::O_NOFOLLOW);
    }
    o.open(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAX: u64 = 1024;

    /// A policy directory with `ok.bin` (10 bytes), `big.bin` (2 KiB) and `sub/` in it, and
    /// `secret.bin` beside it.
    fn setup() -> (tempfile::TempDir, PathBuf) {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("policies");
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("ok.bin"), b"0123456789").unwrap();
        std::fs::write(dir.join("big.bin"), vec![0u8; 2048]).unwrap();
        std::fs::write(tmp.path().join("secret.bin"), b"secret").unwrap();
        (tmp, dir)
    }

    fn read(dir: &Path, spec: impl AsRef<Path>) -> Result<PolicyBytes, PolicyFileError> {
        read_policy(Some(dir), spec.as_ref(), MAX)
    }

    #[test]
    fn a_regular_file_under_the_directory_is_read_whole() {
        let (_tmp, dir) = setup();
        let p = read(&dir, dir.join("ok.bin")).unwrap();
        assert_eq!(p.bytes, b"0123456789");
        assert_eq!(p.path, dir.join("ok.bin").canonicalize().unwrap());
        let p = read(&dir, dir.join("./sub/../ok.bin")).unwrap();
        assert_eq!(p.bytes.len(), 10);
    }

    #[test]
    fn without_a_directory_no_file_is_read() {
        let (_tmp, dir) = setup();
        let e = read_policy(None, &dir.join("ok.bin"), MAX).unwrap_err();
        assert!(matches!(e, PolicyFileError::NoDirectory), "{e}");
        assert!(e.to_string().contains("--policy-dir"), "{e}");
    }

    #[test]
    fn paths_out_of_the_directory_are_refused() {
        let (tmp, dir) = setup();
        let secret = tmp.path().join("secret.bin");
        for spec in [
            secret.clone(),
            dir.join("../secret.bin"),
            dir.join("../../../../etc/passwd"),
            PathBuf::from("/etc/passwd"),
            PathBuf::from("/no/such/file"),
        ] {
            let e = read(&dir, &spec).unwrap_err();
            assert!(
                matches!(e, PolicyFileError::Outside { .. }),
                "{spec:?}: {e}"
            );
        }
        std::os::unix::fs::symlink(&secret, dir.join("link.bin")).unwrap();
        std::os::unix::fs::symlink(tmp.path(), dir.join("up")).unwrap();
        for spec in [dir.join("link.bin"), dir.join("up/secret.bin")] {
            let e = read(&dir, &spec).unwrap_err();
            assert!(
                matches!(e, PolicyFileError::Outside { .. }),
                "{spec:?}: {e}"
            );
        }
        // A symlink that stays inside is fine.
        std::os::unix::fs::symlink(dir.join("ok.bin"), dir.join("alias.bin")).unwrap();
        assert_eq!(read(&dir, dir.join("alias.bin")).unwrap().bytes.len(), 10);
    }

    #[test]
    fn special_files_and_large_files_are_refused_unread() {
        let (_tmp, dir) = setup();
        let fifo = dir.join("fifo.bin");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        let e = read(&dir, &fifo).unwrap_err();
        assert!(
            matches!(e, PolicyFileError::NotRegular { kind: "FIFO", .. }),
            "{e}"
        );
        let e = read(&dir, &dir).unwrap_err();
        assert!(
            matches!(
                e,
                PolicyFileError::NotRegular {
                    kind: "directory",
                    ..
                }
            ),
            "{e}"
        );
        let e = read(Path::new("/dev"), "/dev/zero").unwrap_err();
        let char_device = matches!(
            e,
            PolicyFileError::NotRegular {
                kind: "character device",
                ..
            }
        );
        assert!(char_device, "{e}");
        let e = read(&dir, dir.join("big.bin")).unwrap_err();
        assert!(
            matches!(
                e,
                PolicyFileError::TooLarge {
                    size: 2048,
                    max: MAX,
                    ..
                }
            ),
            "{e}"
        );
        let e = read(&dir, dir.join("nope.bin")).unwrap_err();
        assert!(matches!(e, PolicyFileError::Unreadable { .. }), "{e}");
    }
}

//! Safetensors files of named f32 arrays with string metadata: checkpoints and policy files.
//!
//! Backend-free (the `safetensors` crate, no libtorch), so files are written and validated the
//! same way whatever trained them. Writes are atomic (temporary file + rename), so an
//! interrupted save never leaves a half-written checkpoint behind; reads verify the header, the
//! data length and the dtype, and name the file in every error.

use super::NamedArray;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a file could not be written or read.
#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error("cannot write {path}: {error}")]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("cannot read {path}: {error}")]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path} is not a valid safetensors file (corrupt or truncated?): {error}")]
    Corrupt { path: PathBuf, error: String },
    #[error("{path}: tensor {name:?} has dtype {dtype}, expected F32")]
    Dtype {
        path: PathBuf,
        name: String,
        dtype: String,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// Writes `arrays` and `metadata` to `path` atomically.
pub fn write_arrays(
    path: &Path,
    arrays: &[NamedArray],
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = arrays
        .iter()
        .map(|a| {
            assert_eq!(
                a.data.len(),
                a.shape.iter().product::<usize>(),
                "array {} shape",
                a.name
            );
            (
                a.name.clone(),
                a.data.iter().flat_map(|x| x.to_le_bytes()).collect(),
                a.shape.clone(),
            )
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(n, b, s)| {
            (
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), b).expect("sized above"),
            )
        })
        .collect();
    let meta: HashMap<String, String> = metadata
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let buf = safetensors::serialize(views, Some(meta)).map_err(|e| CheckpointError::Write {
        path: path.into(),
        error: std::io::Error::other(e.to_string()),
    })?;
    write_atomic(path, &buf)
}

/// Writes `bytes` to `path` through a temporary file in the same directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let err = |error| CheckpointError::Write {
        path: path.into(),
        error,
    };
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}

/// Reads a file written by [`write_arrays`].
pub fn read_arrays(
    path: &Path,
) -> Result<(Vec<NamedArray>, HashMap<String, String>), CheckpointError> {
    let buf = std::fs::read(path).map_err(|error| CheckpointError::Read {
        path: path.into(),
        error,
    })?;
    arrays_from_bytes(&buf, path)
}

/// [`read_arrays`] on a file's bytes already in memory (`path` names it in errors): the
/// header, data length and dtype checks without the disk, for untrusted bytes of any origin
/// (the fuzz target `policy_file` feeds it arbitrary input).
pub fn arrays_from_bytes(
    buf: &[u8],
    path: &Path,
) -> Result<(Vec<NamedArray>, HashMap<String, String>), CheckpointError> {
    let corrupt = |e: safetensors::SafeTensorError| CheckpointError::Corrupt {
        path: path.into(),
        error: e.to_string(),
    };
    let (_, header) = SafeTensors::read_metadata(buf).map_err(corrupt)?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let st = SafeTensors::deserialize(buf).map_err(corrupt)?;
    let mut arrays = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(CheckpointError::Dtype {
                path: path.into(),
                name,
                dtype: format!("{:?}", view.dtype()),
            });
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        arrays.push(NamedArray {
            name,
            shape: view.shape().to_vec(),
            data,
        });
    }
    arrays.sort_by(|a, b| a.name.cmp(&b.name));
    Ok((arrays, metadata))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arrays() -> Vec<NamedArray> {
        vec![
            NamedArray {
                name: "a.w".into(),
                shape: vec![2, 3],
                data: (0..6).map(|x| x as f32 * 0.5).collect(),
            },
            NamedArray {
                name: "b".into(),
                shape: vec![1],
                data: vec![-1.25],
            },
        ]
    }

    #[test]
    fn arrays_and_metadata_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.safetensors");
        let meta = BTreeMap::from([("format".to_string(), "test".to_string())]);
        write_arrays(&p, &arrays(), &meta).unwrap();
        let (back, m) = read_arrays(&p).unwrap();
        assert_eq!(back, arrays());
        assert_eq!(m.get("format").map(String::as_str), Some("test"));
    }

    #[test]
    fn a_truncated_or_garbage_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.safetensors");
        write_arrays(&p, &arrays(), &BTreeMap::new()).unwrap();
        let full = std::fs::read(&p).unwrap();
        std::fs::write(&p, &full[..full.len() - 3]).unwrap();
        let e = read_arrays(&p).unwrap_err().to_string();
        assert!(
            e.contains("x.safetensors") && e.contains("corrupt or truncated"),
            "{e}"
        );
        std::fs::write(&p, b"not a tensor file at all").unwrap();
        assert!(matches!(
            read_arrays(&p),
            Err(CheckpointError::Corrupt { .. })
        ));
        let e = read_arrays(&dir.path().join("missing"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing"), "{e}");
    }
}

//! The gRPC API: the generated `agdrp.v1` types ([`pb`]) and their validated conversions into
//! model types ([`convert`]). Prost types go no further than this module and `crate::server::grpc`.

pub mod convert;

/// Generated from `proto/agdrp/v1/{bs,admin}.proto` by `build.rs`.
#[allow(clippy::all, clippy::pedantic, missing_docs)]
pub mod pb {
    tonic::include_proto!("agdrp.v1");
}

/// The encoded file descriptor set of `agdrp.v1`, for server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("agdrp_descriptor");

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

/// The wall clock in milliseconds since the Unix epoch: the API's timestamps
/// (`vehicle_time_ms`, `*_at_ms`), for the server and its clients alike.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

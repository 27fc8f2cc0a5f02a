//! The wire contracts of Navi (proto/navi/v1) and every conversion between wire
//! types and domain types.
//!
//! Domain code never touches prost types: it converts at the edge with the `From` /
//! `TryFrom` impls here. A missing required field or an unknown enum value is a
//! [`ConversionError`], never a silent default.

#[allow(clippy::all, clippy::pedantic, missing_docs)]
pub mod v1 {
    tonic::include_proto!("navi.v1");
}

mod convert;

pub use convert::{
    ConversionError, ERROR_DOMAIN, action_from_wire, error_status, require, verdict_from_wire,
};

/// The encoded `FileDescriptorSet` of every navi.v1 file, for gRPC reflection and for
/// tests that inspect the contracts.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("navi_v1_descriptor");

/// Fully qualified names of every service in the contracts.
pub const SERVICES: [&str; 9] = [
    "navi.v1.Environment",
    "navi.v1.Evaluator",
    "navi.v1.Perception",
    "navi.v1.LocalNav",
    "navi.v1.Place",
    "navi.v1.Reasoning",
    "navi.v1.Missions",
    "navi.v1.RobotLink",
    "grpc.health.v1.Health",
];

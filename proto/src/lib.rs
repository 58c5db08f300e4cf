//! The wire contract of MB-HyperNEAT (`proto/mbhyperneat/v1`): generated messages and services, the descriptor for reflection, and the conversions to the evaluation core.
//!
//! Like tokio-console's `console-api`, this crate is the contract kept in
//! one place: the `.proto` files beside it are compiled by `build.rs` with
//! protox (pure Rust, no `protoc`), [`convert`] is the only code that turns
//! core types (`common`) into wire messages and back, and `tests/wire.rs`
//! fails when the generated code or the descriptor no longer matches the
//! `.proto` sources. [`transport`] and [`process`] are what both binaries
//! need to speak the contract (endpoint, TLS, bearer token; logging,
//! signals, one-line argument errors, stdout), written once.

pub mod convert;
pub mod encoded;
#[cfg(feature = "process")]
pub mod process;
pub mod results;
#[cfg(feature = "process")]
pub mod transport;

pub use convert::*;

/// Generated messages and services of package `mbhyperneat.v1`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod v1 {
    tonic::include_proto!("mbhyperneat.v1");
}

/// The encoded `FileDescriptorSet` of every proto file (served through reflection).
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/mbhyperneat_descriptor.bin"));

/// The protocol version workers and master must share (Hello).
pub const PROTOCOL_VERSION: u32 = 1;

//! Compiles proto/mbhyperneat/v1 with protox (pure Rust, no protoc on the
//! machine) and generates prost messages plus tonic services; also writes the
//! encoded descriptor set that the master serves through reflection.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto_root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let files = ["common.proto", "work.proto", "control.proto"]
        .map(|f| proto_root.join("mbhyperneat/v1").join(f));
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let fds = protox::compile(&files, [&proto_root])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("mbhyperneat_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    tonic_prost_build::configure()
        .build_server(true)
        .build_client(true)
        .compile_fds(fds)?;
    // The master's side of Work, generated again over proto::encoded's
    // messages: the same service, route and bytes on the wire, but Assign
    // carries genomes the master encoded once and a Result is read without
    // prost's nested vectors (see src/encoded.rs). The
    // client over them reads a genome as its bytes, uncopied (`master
    // bench-master`'s instant-answer client, which only hashes them).
    let encoded = out.join("encoded");
    std::fs::create_dir_all(&encoded)?;
    let session = tonic_build::manual::Method::builder()
        .name("session")
        .route_name("Session")
        .input_type("crate::encoded::WorkerMessage")
        .output_type("crate::encoded::MasterMessage")
        .codec_path("crate::encoded::SliceCodec")
        .client_streaming()
        .server_streaming()
        .build();
    let work = tonic_build::manual::Service::builder()
        .name("Work")
        .package("mbhyperneat.v1")
        .method(session)
        .build();
    tonic_build::manual::Builder::new()
        .build_client(true)
        .build_server(true)
        .out_dir(&encoded)
        .compile(&[work]);
    Ok(())
}

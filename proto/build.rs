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
    Ok(())
}

//! Generates the ONNX protobuf types from the vendored `proto/onnx.proto` (ONNX 1.23.2,
//! Apache-2.0) with protox (a pure-Rust protobuf compiler: no `protoc` needed) and prost.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/onnx.proto");
    let fds = protox::compile(["onnx.proto"], ["proto"])?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}

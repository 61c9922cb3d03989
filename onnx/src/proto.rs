//! The ONNX protobuf messages (`onnx.proto`, generated at build time by prost).
#![allow(missing_docs, clippy::all)]
include!(concat!(env!("OUT_DIR"), "/onnx.rs"));

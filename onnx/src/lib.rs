//! # omnidrive-onnx
//!
//! Host-only model compiler: reads an ONNX graph, checks that every op is one the
//! runtime implements, folds BatchNorm, fuses Conv+bias+ReLU(+pool), plans the
//! arena and writes the runtime's model blob.

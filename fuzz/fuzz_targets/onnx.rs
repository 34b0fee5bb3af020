#![no_main]
//! libFuzzer target: onnx inputs (corpus: fuzz/corpus/onnx).
frontnet_fuzz::target!(frontnet_fuzz::Format::Onnx);

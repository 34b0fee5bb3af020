#![no_main]
//! libFuzzer target: compressed camera frames, PNG and JPEG (corpus: fuzz/corpus/image).
frontnet_fuzz::target!(frontnet_fuzz::Format::Image);

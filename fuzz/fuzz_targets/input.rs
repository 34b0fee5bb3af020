#![no_main]
//! libFuzzer target: input inputs (corpus: fuzz/corpus/input).
frontnet_fuzz::target!(frontnet_fuzz::Format::Input);

#![no_main]
//! libFuzzer target: replay recordings (corpus: fuzz/corpus/mcap).
frontnet_fuzz::target!(frontnet_fuzz::Format::Mcap);

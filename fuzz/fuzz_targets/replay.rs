#![no_main]
//! libFuzzer target: recordings replayed end to end, the output read back (corpus: fuzz/corpus/replay).
frontnet_fuzz::target!(frontnet_fuzz::Format::Replay);

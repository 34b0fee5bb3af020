#![no_main]
//! libFuzzer target: model_json inputs (corpus: fuzz/corpus/model_json).
frontnet_fuzz::target!(frontnet_fuzz::Format::ModelJson);

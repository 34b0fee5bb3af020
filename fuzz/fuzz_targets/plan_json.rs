#![no_main]
//! libFuzzer target: plan_json inputs (corpus: fuzz/corpus/plan_json).
frontnet_fuzz::target!(frontnet_fuzz::Format::PlanJson);

//! The end-to-end tests of frontnet-compile, one binary (one link of the whole compiler) with a
//! module per area; each reads the external references in ../shared/reference.

/// One test per case — `name: case` pairs, each `#[test] fn name() { check(case) }` — so that
/// the test runner spreads a long list over the cores. A case may carry attributes
/// (`#[ignore = "full tier"]`: run by scripts/test-full.sh only).
macro_rules! test_per_case {
    ($check:expr; $($(#[$attr:meta])* $test:ident: $case:expr),* $(,)?) => {
        $($(#[$attr])*
        #[test]
        fn $test() {
            $check($case);
        })*
    };
}

mod aideck;
mod c_backend;
mod code_model;
mod cost_model;
mod differential;
mod dory_references;
mod examples;
mod fast_runtime;
mod filetests;
mod float_onnx;
mod fuzz_corpus;
mod layer_names;
mod model_json;
mod nemo_golden;
mod plan_file;
mod plan_mutants;
mod plan_properties;
mod plans;
mod qdq;
mod quantizer;
mod replay;
mod report_totals;
mod rust_backend;
mod rust_crate;
mod synthetic_ops;

//! The report's totals against the Frontnet paper's table and the exact counts.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::report;
use frontnet_tests::*;

const MACS: [u64; 3] = [14_138_880, 4_304_640, 4_033_536];
const PARAMS: [u64; 3] = [303_396, 77_972, 298_788];
/// Paper: 499 / 184 / 348 kB (input + weights + all intermediate buffers, 1 byte each).
const MEMORY_KB: [u64; 3] = [499, 184, 348];

#[test]
fn totals_match_the_paper_for_float_and_integer_imports() {
    for (v, variant) in VARIANTS.iter().enumerate() {
        for kind in ["float", "nemo-id"] {
            let graph =
                load(&reference(&format!("pulp-frontnet/frontnet-{variant}.{kind}.onnx")), &ImportOptions::default());
            let r = report::build(&graph, "gap8").unwrap();
            assert_eq!(r.totals.model.macs, MACS[v], "{variant} {kind} MACs");
            assert_eq!(r.totals.model.params, PARAMS[v], "{variant} {kind} parameters");
            assert_eq!(
                (r.totals.model.memory_bytes as f64 / 1000.0).round() as u64,
                MEMORY_KB[v],
                "{variant} {kind} memory"
            );
            assert!(r.totals.model.requant_bytes > 0);
            let json = serde_json::to_value(&r).unwrap();
            for key in ["model", "target", "totals", "layers"] {
                assert!(json.get(key).is_some(), "report JSON lacks '{key}'");
            }
            for key in ["macs", "params", "memory_bytes", "requant_bytes"] {
                assert!(json["totals"].get(key).is_some(), "report totals lack '{key}'");
            }
            let text = report::render_text(&r);
            assert!(text.contains(&format!("({:.1} MMAC)", MACS[v] as f64 / 1e6)), "{text}");
        }
    }
}

/// The paper's table, printed in its units, from the shipped models' reports.
#[test]
fn shipped_models_reproduce_the_papers_table() {
    const MMAC: [&str; 3] = ["(14.1 MMAC)", "(4.3 MMAC)", "(4.0 MMAC)"];
    const KB: [&str; 3] = ["(499 kB", "(184 kB", "(348 kB"];
    const PAPER_PARAMS: [&str; 3] = ["(3.03e5)", "(7.80e4)", "(2.99e5)"];
    for (v, variant) in VARIANTS.iter().enumerate() {
        for file in ["model.json", "model.float.json"] {
            let path = project_root().join(format!("examples/frontnet-{variant}/{file}"));
            let text = report::render_text(&report::build(&load(&path, &ImportOptions::default()), "gap8").unwrap());
            let r = report::build(&load(&path, &ImportOptions::default()), "gap8").unwrap();
            assert_eq!((r.totals.model.macs, r.totals.model.params), (MACS[v], PARAMS[v]), "{variant} {file}");
            for needle in [MMAC[v], KB[v], PAPER_PARAMS[v]] {
                assert!(text.contains(needle), "{variant} {file}: report lacks '{needle}':\n{text}");
            }
        }
    }
}

#[test]
fn report_is_deterministic() {
    let path = reference("pulp-frontnet/frontnet-160x16.nemo-id.onnx");
    let a = report::render_text(&report::build(&load(&path, &ImportOptions::default()), "gap8").unwrap());
    let b = report::render_text(&report::build(&load(&path, &ImportOptions::default()), "gap8").unwrap());
    assert_eq!(a, b);
}

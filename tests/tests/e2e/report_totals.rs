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

/// A layer's live activations: its inputs and output (a residual's skip tensor is the input of
/// its branch's conv and of the add, so in this network every layer holds exactly those), the
/// total's peak the largest. Notes say the cycles are estimates, that an add saturates when its
/// inputs can sum past its clip, and name the layers whose weights stream from L3 under DORY's
/// policy.
#[test]
fn live_activations_are_each_layers_inputs_and_output_and_notes_name_l3_weights() {
    let graph = load(&fixture("synthetic/integer_residual_in_range.onnx"), &ImportOptions::default());
    let r = report::build(&graph, "gap8").unwrap();
    let d = r.totals.deploy.as_ref().unwrap();
    let mut peak = 0;
    for l in &r.layers {
        let row = l.deploy.as_ref().unwrap();
        let own = row.l2_bytes.input + row.l2_bytes.output;
        assert_eq!(row.live_activation_bytes, own, "{}: live bytes against inputs + output", l.name);
        peak = peak.max(row.live_activation_bytes);
    }
    let add = r.layers.iter().find(|l| l.op == "QAdd").expect("the residual's add");
    assert_eq!(add.deploy.as_ref().unwrap().inputs_from.len(), 2, "the add reads the skip tensor and the branch");
    assert_eq!(d.peak_live_activation_bytes, peak);
    assert!(r.notes[0].contains("estimates"), "{:?}", r.notes);
    // Its add's inputs stay within 127 each: no saturation; the saturating twin's reach 510.
    assert!(!r.notes.iter().any(|n| n.contains("saturates")), "{:?}", r.notes);
    let twin = load(&fixture("synthetic/integer_residual_saturating.onnx"), &ImportOptions::default());
    let notes = report::build(&twin, "gap8").unwrap().notes;
    assert!(notes.iter().any(|n| n.contains("the add saturates") && n.contains("reaches 510")), "{notes:?}");
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let op = frontnet_compiler::cost::operating_point::default_point(&target).unwrap();
    let path = project_root().join("examples/frontnet-160x32/model.json");
    let dory = frontnet_compiler::tiler::PlanOptions { policy: frontnet_ir::plan::Policy::Dory, ..Default::default() };
    let r = report::build_with(&load(&path, &ImportOptions::default()), &target, &dory, &op).unwrap();
    assert!(r.layers.iter().any(|l| l.deploy.as_ref().unwrap().weights_home == Some("L3")));
    for l in &r.layers {
        let streamed = l.deploy.as_ref().unwrap().weights_home == Some("L3");
        let named = r.notes.iter().any(|n| n.starts_with(&format!("{}: weights streamed from L3", l.name)));
        assert_eq!(streamed, named, "{}: streamed {streamed}, in the notes {named}: {:?}", l.name, r.notes);
    }
}

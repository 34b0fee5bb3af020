//! The quantizer against NEMO: from the QAT-float ONNX and the QAT parameters, the integer
//! network NEMO itself produced (weights, M, d exactly; κ, λ exactly with NEMO's stored
//! integers and within ±1 / ±2 with the formula), and its dequantized outputs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::quantize::calibrate::{Method, calibrate};
use frontnet_compiler::quantize::params::from_qat_file;
use frontnet_compiler::quantize::{Quantized, error_table, quantize};
use frontnet_ir::{Graph, Op};
use frontnet_tests::*;

fn quantized(variant: &str, reference_bn: bool) -> (Graph, Quantized) {
    let float =
        load(&reference(&format!("pulp-frontnet/frontnet-{variant}.qat-float.onnx")), &ImportOptions::default());
    let params = from_qat_file(&reference(&format!("pulp-frontnet/frontnet-{variant}.qat.json"))).unwrap();
    let q = quantize(&float, &params, reference_bn).unwrap();
    (float, q)
}

/// An integer layer: its op, requant shift, and [weights, κ, λ] as integers.
type IntegerLayer = (&'static str, Option<u32>, Vec<Vec<i64>>);

/// Every integer layer of `g`, in order.
fn integer_layers(g: &Graph) -> Vec<IntegerLayer> {
    g.nodes
        .iter()
        .filter(|n| matches!(n.op, Op::QConv { .. } | Op::QLinear { .. }))
        .map(|n| {
            let shift = match &n.op {
                Op::QConv { requant, .. } => Some(requant.shift),
                _ => None,
            };
            let data = n.inputs[1..].iter().map(|t| g.tensors[t].int_data().unwrap().to_vec()).collect();
            (n.op.name(), shift, data)
        })
        .collect()
}

fn nemo(variant: &str) -> Graph {
    // NEMO's intent for the FC bias: its accumulator has no bias (the float bias is added later).
    let opts = ImportOptions {
        dequant_file: Some(reference(&format!("pulp-frontnet/nemo-id/{variant}/output_dequant.txt"))),
        nemo_fc_bias: true,
    };
    load(&reference(&format!("pulp-frontnet/frontnet-{variant}.nemo-id.onnx")), &opts)
}

#[test]
fn with_nemos_batch_norm_integers_the_network_is_nemos_bit_for_bit() {
    let refs = reference_outputs();
    for v in VARIANTS {
        let (_, q) = quantized(v, true);
        let ours = integer_layers(&q.graph);
        let theirs = integer_layers(&nemo(v));
        assert_eq!(ours.len(), theirs.len(), "{v}: layer count");
        for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert_eq!(a.0, b.0, "{v} layer {i}: op");
            assert_eq!(a.1, b.1, "{v} layer {i}: shift d");
            assert_eq!(a.2[0], b.2[0], "{v} layer {i}: integer weights");
            if a.0 == "QConv" {
                // κ·M and λ·M: equal κ, λ and M.
                assert_eq!(a.2[1], b.2[1], "{v} layer {i}: κ·M");
                assert_eq!(a.2[2], b.2[2], "{v} layer {i}: λ·M");
            }
        }
        for img in IMAGES {
            let t = run(&q.graph, &image(v, img));
            let r = &refs["outputs"][v]["images"][img];
            let acc: Vec<i64> =
                r["nemo_id_fc_int_accumulator"].as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
            assert_eq!(t.output_int.as_ref().unwrap().as_int().unwrap(), &acc[..], "{v} {img}");
            for (o, e) in t.outputs[0].to_f64().iter().zip(r["nemo_id_dequantized"].as_array().unwrap()) {
                assert!((o - e.as_f64().unwrap()).abs() < 1e-5, "{v} {img}: {o} vs NEMO {e}");
            }
        }
    }
}

#[test]
fn with_the_formula_kappa_and_lambda_stay_within_float32_rounding_of_nemos() {
    let refs = reference_outputs();
    for v in VARIANTS {
        let (_, q) = quantized(v, false);
        assert_eq!(q.bn_agreement.len(), 7, "{v}: every batch-norm compared");
        for a in &q.bn_agreement {
            assert!(a.kappa_max_diff <= 1 && a.kappa_mismatches <= 1, "{v} {}: κ {a:?}", a.module);
            assert!(a.lambda_max_diff <= 2, "{v} {}: λ {a:?}", a.module);
        }
        let ours = integer_layers(&q.graph);
        let theirs = integer_layers(&nemo(v));
        for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert_eq!((a.1, &a.2[0]), (b.1, &b.2[0]), "{v} layer {i}: shift and weights are exact");
        }
        for img in IMAGES {
            let out = run(&q.graph, &image(v, img)).outputs[0].to_f64();
            let expected = refs["outputs"][v]["images"][img]["nemo_id_dequantized"].as_array().unwrap();
            for (k, (o, e)) in out.iter().zip(expected).enumerate() {
                let e = e.as_f64().unwrap();
                assert!((o - e).abs() <= 0.02, "{v} {img} output {k}: {o} vs NEMO {e}");
            }
        }
    }
}

#[test]
fn calibration_quantizes_the_float_model_closely() {
    let dir = project_root().join("target/test-calibration-160x16");
    std::fs::create_dir_all(&dir).unwrap();
    for img in IMAGES {
        std::fs::copy(image("160x16", img), dir.join(format!("{img}.pgm"))).unwrap();
    }
    let float = load(&reference("pulp-frontnet/frontnet-160x16.float.onnx"), &ImportOptions::default());
    let params = calibrate(&float, &dir, Method::Max, 7).unwrap();
    assert_eq!(params.acts.len(), 7);
    let q = quantize(&float, &params, true).unwrap();
    let images = frontnet_compiler::quantize::calibrate::images_in(&dir).unwrap();
    let table = error_table::evaluate(&float, &q, &images).unwrap();
    assert_eq!(table.outputs.len(), 4);
    for r in &table.layers {
        assert!(r.qsnr_db > 10.0, "layer {} QSNR {:.1} dB", r.layer, r.qsnr_db);
    }
    for r in &table.outputs {
        assert!(r.mae < 0.05, "{} MAE {}", r.layer, r.mae);
    }
    let p = calibrate(&float, &dir, Method::Percentile(99.0), 7).unwrap();
    for (m, a) in &p.acts {
        assert!(a.alpha <= params.acts[m].alpha, "{m}: a percentile never exceeds the max");
    }
}

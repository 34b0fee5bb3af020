//! The `frontnet-compile` binary: every bad input gives a clear error naming the place, a
//! non-zero exit code, and never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_frontnet-compile"))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn reference(rel: &str) -> PathBuf {
    let p = root().join("../shared/reference").join(rel);
    assert!(p.exists(), "missing reference file {} (needed from ../shared/reference)", p.display());
    p
}

fn fixture(rel: &str) -> PathBuf {
    let p = root().join("tests/fixtures").join(rel);
    assert!(p.exists(), "missing fixture {}", p.display());
    p
}

/// A scratch directory of this test, in the run's folder (as frontnet_tests::scratch_root says:
/// `FRONTNET_TEST_SCRATCH`, else `target/test-scratch/<run>`).
fn scratch(test: &str) -> PathBuf {
    let run_root = std::env::var_os("FRONTNET_TEST_SCRATCH").map(PathBuf::from).unwrap_or_else(|| {
        let run = std::env::var("NEXTEST_RUN_ID").unwrap_or_else(|_| format!("pid-{}", std::process::id()));
        root().join("target/test-scratch").join(run)
    });
    let dir = run_root.join(format!("cli-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs the report on `model` and expects a failure whose message contains every `needle`.
fn expect_failure(args: &[&str], needles: &[&str]) {
    let o = bin().args(args).output().unwrap();
    let err = stderr(&o);
    assert!(!o.status.success(), "{args:?} succeeded: {err}");
    // 1: an error in the input; 2: a usage error (clap). A panic would give 101.
    assert!(matches!(o.status.code(), Some(1 | 2)), "{args:?}: exit code {:?}: {err}", o.status.code());
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: error does not mention '{n}': {err}");
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

fn replace(hay: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let mut out = hay.to_vec();
    let mut i = 0;
    let mut hits = 0;
    while i + from.len() <= out.len() {
        if &out[i..i + from.len()] == from {
            out[i..i + from.len()].copy_from_slice(to);
            hits += 1;
            i += from.len();
        } else {
            i += 1;
        }
    }
    assert!(hits > 0, "pattern not found");
    out
}

#[test]
fn truncated_and_garbage_onnx() {
    let dir = scratch("onnx");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-160x16.float.onnx")).unwrap();
    for cut in [7, 100, good.len() / 2, good.len() - 3] {
        let f = write(&dir, &format!("cut{cut}.onnx"), &good[..cut]);
        expect_failure(&[&f], &[&f]);
    }
    let f = write(&dir, "garbage.onnx", b"\xff\xff\xff\xff this is not protobuf");
    expect_failure(&[&f], &["garbage.onnx", "ONNX"]);
    let f = write(&dir, "empty.onnx", b"");
    expect_failure(&[&f], &["empty.onnx", "no graph"]);
}

#[test]
fn unknown_onnx_op_is_named() {
    let dir = scratch("unknown-op");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-160x16.float.onnx")).unwrap();
    let f = write(&dir, "relx.onnx", &replace(&good, b"Relu", b"Relx"));
    expect_failure(&[&f], &["Relx", "not supported", "/relu1/Relx"]);
}

#[test]
fn missing_initializer_is_named() {
    let dir = scratch("missing-init");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-160x16.float.onnx")).unwrap();
    // Rename the initializer (TensorProto.name, field 8) but not the Gemm's input.
    let f = write(&dir, "nobias.onnx", &replace(&good, b"\x42\x07fc.bias", b"\x42\x07fc.bix_"));
    expect_failure(&[&f], &["/fc/Gemm", "fc.bias", "missing"]);
}

#[test]
fn nemo_chain_that_is_not_understood_names_the_node() {
    let dir = scratch("bad-chain");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-80x32.nemo-id.onnx")).unwrap();
    // Turn every Clip into a Sqrt (same length as "Clip" needs 4 bytes: use "Ceil").
    let f = write(&dir, "ceil.onnx", &replace(&good, b"Clip", b"Ceil"));
    expect_failure(&[&f], &["Ceil", "not supported"]);
}

#[test]
fn nan_weights_in_onnx_are_named() {
    let dir = scratch("onnx-nan");
    let mut bytes = std::fs::read(reference("pulp-frontnet/frontnet-160x16.float.onnx")).unwrap();
    // TensorProto: name (field 8) "conv.weight", then raw_data (field 9, tag 0x4a, 2-byte length).
    let name = b"\x42\x0bconv.weight\x4a";
    let at = bytes.windows(name.len()).position(|w| w == name).expect("conv.weight initializer") + name.len() + 2;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let f = write(&dir, "nan.onnx", &bytes);
    expect_failure(&[&f], &["nan.onnx", "conv.weight", "NaN"]);
}

fn model_json(dir: &Path) -> (String, serde_json::Value) {
    let out = dir.join("model.json");
    let o = bin()
        .args(["import", fixture("synthetic/float_ops_opset13.onnx").to_str().unwrap(), "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    (text, v)
}

#[test]
fn truncated_and_garbage_json() {
    let dir = scratch("json");
    let (text, _) = model_json(&dir);
    let f = write(&dir, "cut.json", &text.as_bytes()[..text.len() / 2]);
    expect_failure(&[&f], &["cut.json", "model.json"]);
    let f = write(&dir, "garbage.json", b"{ not json");
    expect_failure(&[&f], &["garbage.json"]);
    let f = write(&dir, "other.json", b"{\"hello\": 1}");
    expect_failure(&[&f], &["other.json", "neither a model.json"]);
}

fn mutate(dir: &Path, name: &str, f: impl FnOnce(&mut serde_json::Value)) -> String {
    let (_, mut v) = model_json(dir);
    f(&mut v);
    write(dir, name, serde_json::to_string(&v).unwrap().as_bytes())
}

#[test]
fn unknown_op_in_model_json_is_named() {
    let dir = scratch("json-op");
    let f = mutate(&dir, "op.json", |v| v["nodes"][2]["op"] = "Frobnicate".into());
    expect_failure(&[&f], &["node #2", "Frobnicate"]);
}

/// A malformed tensor entry names the tensor, not only a byte column.
#[test]
fn a_malformed_tensor_entry_is_named() {
    let dir = scratch("json-tensor");
    let mut name = String::new();
    let f = mutate(&dir, "dtype.json", |v| {
        name = v["tensors"][1]["name"].as_str().unwrap().to_string();
        v["tensors"][1]["dtype"] = "i9".into();
    });
    expect_failure(&[&f], &["tensor #1", &format!("'{name}'"), "unknown variant `i9`"]);
    let f = mutate(&dir, "shape.json", |v| v["tensors"][0]["shape"] = serde_json::json!([2, "x"]));
    expect_failure(&[&f], &["tensor #0", "expected usize"]);
}

#[test]
fn inconsistent_shape_is_named() {
    let dir = scratch("json-shape");
    let f = mutate(&dir, "shape.json", |v| {
        let out = v["nodes"][1]["outputs"][0].clone();
        for t in v["tensors"].as_array_mut().unwrap() {
            if t["name"] == out {
                t["shape"] = serde_json::json!([3, 3, 3]);
            }
        }
    });
    expect_failure(&[&f], &["declared", "[3, 3, 3]"]);
}

#[test]
fn cycle_is_reported() {
    let dir = scratch("json-cycle");
    let f = mutate(&dir, "cycle.json", |v| {
        // Feed the second node from the third node's output: 1 → 2 → 1.
        let later = v["nodes"][2]["outputs"][0].clone();
        v["nodes"][1]["inputs"][0] = later;
    });
    expect_failure(&[&f], &["cycle"]);
}

#[test]
fn nan_weights_are_named() {
    let dir = scratch("json-nan");
    let f = mutate(&dir, "nan.json", |v| {
        for t in v["tensors"].as_array_mut().unwrap() {
            if t["dtype"] == "f32" && t["shape"] == serde_json::json!([4]) && t.get("data").is_some() {
                t["data"] = "AADAfwAAgD8AAIA/AACAPw==".into(); // NaN, 1, 1, 1
                break;
            }
        }
    });
    expect_failure(&[&f], &["element 0 is NaN"]);
}

#[test]
fn bad_inputs_to_run() {
    let model = reference("pulp-frontnet/frontnet-80x32.nemo-id.onnx");
    let m = model.to_str().unwrap();
    let wrong_size = reference("pulp-frontnet/images/sample-87.160x96.pgm");
    expect_failure(
        &["run", m, "--input", wrong_size.to_str().unwrap()],
        &["sample-87.160x96.pgm", "[96, 160, 1]", "[48, 80, 1]"],
    );
    let dir = scratch("run-input");
    let f = write(&dir, "short.bin", &[0u8; 100]);
    expect_failure(&["run", m, "--input", &f], &["short.bin", "100 values"]);
    let f = write(&dir, "bad.pgm", b"P2\n1 1\n255\n0\n");
    expect_failure(&["run", m, "--input", &f], &["bad.pgm", "P5"]);
    let f = write(&dir, "x.png", b"");
    expect_failure(&["run", m, "--input", &f], &["x.png", "unknown input format"]);
    expect_failure(&["run", m, "--input", "/nonexistent/in.pgm"], &["/nonexistent/in.pgm", "cannot read"]);
}

#[test]
fn report_and_run_succeed_with_the_public_json_contract() {
    let model = reference("pulp-frontnet/frontnet-160x32.nemo-id.onnx");
    let dequant = reference("pulp-frontnet/nemo-id/160x32/output_dequant.txt");
    let o = bin().args([model.to_str().unwrap(), "--target", "gap8", "--format", "json"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["totals"]["macs"], 14_138_880);
    assert_eq!(r["target"], "gap8");
    let dir = scratch("run-ok");
    let img = reference("pulp-frontnet/images/sample-87.160x96.pgm");
    let o = bin()
        .args(["run", model.to_str().unwrap(), "--input", img.to_str().unwrap(), "--format", "json", "--dequant"])
        .arg(&dequant)
        .arg("--nemo-fc-bias")
        .arg("--dump-dir")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["model"], "frontnet-160x32");
    assert_eq!(j["output_int"], serde_json::json!([-2092, -4684, 2240, -1935]));
    assert!((j["output"][0].as_f64().unwrap() - 0.9716342).abs() < 1e-5);
    assert_eq!(j["layers"].as_array().unwrap().len(), 9);
    assert_eq!(j["layers"][0]["shape"], serde_json::json!([48, 80, 32]));
    assert_eq!(j["layers"][0]["byte_sum"], 135151);
    let dumped = std::fs::read_to_string(dir.join("out_layer0.txt")).unwrap();
    let golden =
        std::fs::read_to_string(reference("pulp-frontnet/nemo-id/160x32/golden-sample-87/out_layer0.txt")).unwrap();
    let body = |s: &str| s.lines().skip(1).map(str::to_string).collect::<Vec<_>>();
    assert_eq!(body(&dumped), body(&golden), "dump values differ from NEMO's golden file");
    assert!(dumped.starts_with("# layer0_QConv (shape [48, 80, 32]),"));
    let o = bin().args(["run", model.to_str().unwrap(), "--input", img.to_str().unwrap()]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("output_int  [-2091, -4684, 2240, -1935]"), "{text}");
}

#[test]
fn import_writes_nothing_on_failure() {
    let dir = scratch("import-fail");
    let bad = write(&dir, "bad.onnx", b"\x00\x01garbage");
    let out = dir.join("out.json");
    let o = bin().args(["import", &bad, "-o", out.to_str().unwrap()]).output().unwrap();
    assert!(!o.status.success());
    assert!(!out.exists());
}

#[test]
fn help_teaches() {
    let o = bin().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in
        ["import", "run", "--target", "--format", "frontnet-compile examples/frontnet-160x32/model.json --target gap8"]
    {
        assert!(text.contains(needle), "--help lacks '{needle}': {text}");
    }
    // Every command's help wraps at 100 columns whatever the terminal says, and every option
    // says what it does (the line after an option's is its description).
    for command in
        ["", "import", "quantize", "sweep", "fit-power", "fit-cycles", "plan", "run", "uart-decode", "replay"]
    {
        let o =
            bin().args([command, "--help"].iter().filter(|a| !a.is_empty())).env("COLUMNS", "250").output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            // (clap writes the usage line as one.)
            let wide = line.chars().count() > 100 && !line.starts_with("Usage:");
            assert!(!wide, "{command} --help: a line of {} columns: {line}", line.chars().count());
            let option = line.starts_with("  -") || line.starts_with("      --");
            if option {
                let next = lines.get(i + 1).copied().unwrap_or_default();
                assert!(
                    next.starts_with("          ") && !next.trim().is_empty(),
                    "{command} --help: option without a description: {line}"
                );
            }
        }
    }
}

fn qat_variant(dir: &Path, name: &str, edit: impl FnOnce(&mut Vec<serde_json::Value>)) -> String {
    let text = std::fs::read_to_string(reference("pulp-frontnet/frontnet-160x16.qat.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    edit(v["layers"].as_array_mut().unwrap());
    write(dir, name, serde_json::to_string(&v).unwrap().as_bytes())
}

fn quantize_fails(dir: &Path, source: &[&str], needles: &[&str]) {
    let model = reference("pulp-frontnet/frontnet-160x16.qat-float.onnx");
    let out = dir.join("out.json");
    let mut args = vec!["quantize", model.to_str().unwrap()];
    args.extend_from_slice(source);
    args.extend_from_slice(&["-o", out.to_str().unwrap()]);
    expect_failure(&args, needles);
    assert!(!out.exists(), "a failed quantization must not write {}", out.display());
}

#[test]
fn quantize_rejects_inconsistent_qat_files() {
    let dir = scratch("qat");
    let f = qat_variant(&dir, "missing.json", |l| l.retain(|x| x["name"] != "layer3.conv2"));
    quantize_fails(&dir, &["--qat", &f], &["missing.json", "layer3.conv2", "no weight parameters"]);
    let f = qat_variant(&dir, "stray.json", |l| {
        let mut extra = l.iter().find(|x| x["name"] == "relu1").unwrap().clone();
        extra["name"] = "layer9.relu1".into();
        l.push(extra);
    });
    quantize_fails(&dir, &["--qat", &f], &["stray.json", "layer9.relu1", "does not have"]);
    let f = qat_variant(&dir, "wbits.json", |l| l[0]["W_bits"] = 9.into());
    quantize_fails(&dir, &["--qat", &f], &["wbits.json", "layer 'conv'", "W_bits = 9"]);
    let f = qat_variant(&dir, "xbits.json", |l| {
        l.iter_mut().find(|x| x["name"] == "relu1").unwrap()["x_bits"] = 4.into();
    });
    quantize_fails(&dir, &["--qat", &f], &["xbits.json", "relu1", "x_bits = 4"]);
    let f = qat_variant(&dir, "otherbn.json", |l| {
        let bn = l.iter_mut().find(|x| x["name"] == "layer1.bn1").unwrap();
        bn["nemo_integer"]["lamda"][0] = 123456789.into();
    });
    quantize_fails(&dir, &["--qat", &f], &["layer1.bn1", "does not belong to this model"]);
    let f = write(&dir, "garbage.json", b"[1, 2");
    quantize_fails(&dir, &["--qat", &f], &["garbage.json", "invalid JSON"]);
}

#[test]
fn quantize_rejects_bad_calibration_folders() {
    let dir = scratch("calib");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    quantize_fails(&dir, &["--calibrate", empty.to_str().unwrap()], &["empty", "holds no input images"]);
    quantize_fails(&dir, &["--calibrate", "/nonexistent/dir"], &["/nonexistent/dir", "cannot read"]);
    let wrong = dir.join("wrong");
    std::fs::create_dir_all(&wrong).unwrap();
    std::fs::copy(reference("pulp-frontnet/images/sample-87.80x48.pgm"), wrong.join("small.pgm")).unwrap();
    quantize_fails(&dir, &["--calibrate", wrong.to_str().unwrap()], &["small.pgm", "[48, 80, 1]", "[96, 160, 1]"]);
    quantize_fails(&dir, &[], &["--qat", "--calibrate"]);
}

#[test]
fn quantize_rejects_integer_models_and_unsupported_graphs() {
    let dir = scratch("quant-model");
    let out = dir.join("out.json");
    let nemo = reference("pulp-frontnet/frontnet-160x16.nemo-id.onnx");
    let qat = reference("pulp-frontnet/frontnet-160x16.qat.json");
    expect_failure(
        &["quantize", nemo.to_str().unwrap(), "--qat", qat.to_str().unwrap(), "-o", out.to_str().unwrap()],
        &["already integer"],
    );
    // A float graph whose convolution feeds a Sigmoid instead of a ReLU.
    let good = std::fs::read(reference("pulp-frontnet/frontnet-160x16.qat-float.onnx")).unwrap();
    let f = write(&dir, "sig.onnx", &replace(&good, b"\x22\x04Relu", b"\x22\x04Tanh"));
    expect_failure(&["quantize", &f, "--qat", qat.to_str().unwrap(), "-o", out.to_str().unwrap()], &["Tanh"]);
    // A residual branch whose convolution has no ReLU of its own: no uint8 scale to requantize to.
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::copy(fixture("synthetic/float_ops_opset13.input.npy"), images.join("x.npy")).unwrap();
    let model = fixture("synthetic/float_ops_opset13.onnx");
    expect_failure(
        &["quantize", model.to_str().unwrap(), "--calibrate", images.to_str().unwrap(), "-o", out.to_str().unwrap()],
        &["quantizer, layer 'conv_19'", "followed", "ReLU"],
    );
    assert!(!out.exists());
}

#[test]
fn quantize_writes_nemos_network_and_prints_the_error_table() {
    let dir = scratch("quant-ok");
    let out = dir.join("model.json");
    let model = reference("pulp-frontnet/frontnet-80x32.qat-float.onnx");
    let qat = reference("pulp-frontnet/frontnet-80x32.qat.json");
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::copy(reference("pulp-frontnet/images/sample-87.80x48.pgm"), images.join("a.pgm")).unwrap();
    let o = bin()
        .args(["quantize", model.to_str().unwrap(), "--qat", qat.to_str().unwrap(), "--eval", images.to_str().unwrap()])
        .args(["-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    for needle in ["MAE", "QSNR dB", "layer3.conv2", "phi"] {
        assert!(table.contains(needle), "error table lacks '{needle}': {table}");
    }
    assert!(stderr(&o).contains("λ max |Δ|"), "{}", stderr(&o));
    let o = bin()
        .args(["run", out.to_str().unwrap(), "--input", images.join("a.pgm").to_str().unwrap(), "--format", "json"])
        .output()
        .unwrap();
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["output_int"], serde_json::json!([-2053, -8998, 636, -9701]));
}

#[test]
fn run_with_plan_matches_the_golden_run_and_dumps_in_dory_numbering() {
    let model = root().join("examples/frontnet-160x32/model.json");
    let img = root().join("examples/frontnet-160x32/sample-87.pgm");
    let (m, i) = (model.to_str().unwrap(), img.to_str().unwrap());
    let golden = bin().args(["run", m, "--input", i, "--format", "json"]).output().unwrap();
    assert!(golden.status.success(), "{}", stderr(&golden));
    let g: serde_json::Value = serde_json::from_slice(&golden.stdout).unwrap();
    for extra in [
        &[][..],
        &["--policy", "dory"][..],
        &["--l1-budget", "20000"][..],
        &["--l1-budget", "36700", "--code-reserve", "90000"][..],
    ] {
        let dir = scratch(&format!("plan-dump-{}", extra.len()));
        let o = bin()
            .args(["run", m, "--input", i, "--format", "json", "--plan", "--dump-dir"])
            .arg(&dir)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("no hazard"), "{}", stderr(&o));
        let p: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(p["output_int"], g["output_int"], "{extra:?}");
        assert_eq!(p["output"], g["output"], "{extra:?}");
        // Every layer the plan materialises has the golden byte sum of the same layer.
        for l in p["layers"].as_array().unwrap() {
            let gl = g["layers"].as_array().unwrap().iter().find(|x| x["name"] == l["name"]).unwrap();
            assert_eq!(l["byte_sum"], gl["byte_sum"], "{extra:?} {}", l["name"]);
        }
        // Files carry DORY's numbering: the pool's output is out_layer1 with or without fusion.
        let golden_pool = std::fs::read_to_string(dir.join("out_layer1.txt")).unwrap();
        assert!(golden_pool.starts_with("# maxpool (shape [24, 40, 32]),"), "{extra:?}");
    }
}

#[test]
fn report_json_has_the_deployment_keys_and_untileable_budgets_fail() {
    let model = root().join("examples/frontnet-160x16/model.json");
    let o = bin().args([model.to_str().unwrap(), "--format", "json", "--l1-budget", "36700"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["peak_l2_bytes", "l3_traffic_bytes", "l1_tiles", "l1", "l2", "l3", "policy"] {
        assert!(r["totals"].get(key).is_some(), "totals lack '{key}'");
    }
    assert_eq!(r["totals"]["l1"]["given"], 36_700);
    for layer in r["layers"].as_array().unwrap() {
        for key in ["tiles", "l1_bytes", "l2_bytes", "l3_bytes", "dma_in_bytes", "dma_out_bytes", "weights_home"] {
            assert!(layer.get(key).is_some(), "layer {} lacks '{key}'", layer["name"]);
        }
        for key in ["code", "weights", "weights_next", "input", "output"] {
            assert!(layer["l2_bytes"].get(key).is_some());
        }
    }
    expect_failure(
        &[model.to_str().unwrap(), "--l1-budget", "3000"],
        &["does not fit the L1 budget of 3000 B", "smallest L1 budget that fits"],
    );
    expect_failure(&[model.to_str().unwrap(), "--l2-budget", "20000"], &["L2 budget is 20000 B"]);
    let f = scratch("target").join("bad-target.json");
    std::fs::write(&f, b"{\"name\": \"x\", \"parameters\": {}}").unwrap();
    expect_failure(
        &[model.to_str().unwrap(), "--target-file", f.to_str().unwrap()],
        &["bad-target.json", "lacks parameter"],
    );
}

#[test]
fn report_sweep_and_fit_power_give_the_cost_figures() {
    let model = root().join("examples/frontnet-80x32/model.json");
    let m = model.to_str().unwrap();
    let o =
        bin().args([m, "--format", "json", "--policy", "dory", "--fc-mhz", "50", "--cl-mhz", "75"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["cycles", "latency_ms", "fps", "power_mw", "energy_mj", "operating_point"] {
        assert!(r["totals"].get(key).is_some(), "totals lack '{key}'");
    }
    assert_eq!(r["totals"]["operating_point"], serde_json::json!({"fc_mhz": 50.0, "cl_mhz": 75.0, "vdd_mv": 1000}));
    for layer in r["layers"].as_array().unwrap() {
        for key in ["cycles", "latency_ms", "mac_per_cycle", "bound", "energy_uj"] {
            assert!(layer.get(key).is_some(), "layer lacks '{key}'");
        }
        assert!(matches!(layer["bound"].as_str(), Some("compute" | "dma" | "l3")));
        // The limiter's evidence adds up to the layer's cycles.
        let n = |k: &str| layer[k].as_u64().unwrap();
        let parts = n("compute_cycles") + n("dma_wait_cycles") + n("udma_wait_cycles");
        assert!(parts.abs_diff(n("cycles")) <= 2, "{layer}");
    }
    let o = bin().args(["sweep", m, "--policy", "dory", "--format", "json"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["points"].as_array().unwrap().len(), 70);
    for key in ["best_energy", "peak_throughput", "min_power"] {
        assert!(s[key]["energy_mj"].is_number(), "{key}");
    }
    let o = bin().args(["fit-power", "--examples"]).arg(root().join("examples")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("frontnet-80x32 at FC 50/CL 75 MHz: FC power mW") && text.contains("frame time ms"),
        "{text}"
    );
    expect_failure(&[m, "--fc-mhz", "300"], &["FC 300 MHz", "more than 1200 mV"]);
    expect_failure(&["sweep", m, "--step", "0"], &["--step", "positive"]);
}

#[test]
fn measure_code_reports_the_measured_rv32_code_size_and_the_estimate_is_within_its_bound() {
    let dir = scratch("code-size");
    let out = dir.join("out");
    let model = root().join("examples/frontnet-80x32/model.json");
    let o = bin()
        .args([model.to_str().unwrap(), "--format", "json", "-o", out.to_str().unwrap(), "--measure-code"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let code = &j["totals"]["code_bytes"];
    assert!(
        code["text"].as_u64().is_some_and(|t| t > 1_000),
        "no measured code size (riscv64-unknown-elf-gcc missing? scripts/test.sh installs it): {j}"
    );
    // The L2 weights are the L2 array's image: its initialised data is exactly the used L2.
    assert_eq!(code["data"], j["totals"]["l2"]["used"], "{code}");
    assert!(!out.join(".code-size").exists(), "the measurement left its objects behind");
    // The plan reserves the measured code (less the plan's own L2 array; L1 is allocated at run
    // time) plus the rest of a PMSIS application, instead of the target's guess.
    let t = frontnet_compiler::target::builtin("gap8").unwrap();
    let n = |v: &serde_json::Value| v.as_u64().unwrap();
    let own = n(&code["text"]) + n(&code["data"]) + n(&code["bss"]) - n(&code["data"]);
    let d = &j["totals"];
    assert_eq!(d["code_reserve_from"], "measured", "{d}");
    assert_eq!(n(&d["code_reserve_bytes"]), own + u64::from(t.figures.app_runtime_bytes), "{d}");
    assert_ne!(n(&d["code_reserve_bytes"]), u64::from(t.figures.code_reserve_bytes));
    // The boot ROM's top of L2 stays free too: the report's L2 story adds up.
    let l2_base = u64::from(t.figures.l2_bytes - t.figures.l2_boot_rom_bytes);
    assert_eq!(n(&d["l2"]["given"]), l2_base - n(&d["code_reserve_bytes"]));
    assert_eq!(n(&d["l2_plan_in_bytes"]), l2_base);
    assert_eq!(n(&d["l2_physical_bytes"]) - n(&d["l2_boot_rom_bytes"]), l2_base);
    // Without --measure-code no compiler runs: the reserve is the estimate plus its bound, and
    // the estimate is within that bound of what was measured.
    let o = bin().args([model.to_str().unwrap(), "--format", "json"]).output().unwrap();
    let e: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (est, err) = (n(&e["totals"]["code_estimate"]["bytes"]), n(&e["totals"]["code_estimate"]["error_bytes"]));
    assert_eq!(e["totals"]["code_reserve_from"], "estimated", "{e}");
    assert!(est.abs_diff(own) <= err, "estimated {est} B, measured {own} B, bound {err} B");
    assert_eq!(n(&e["totals"]["code_reserve_bytes"]), est + err + u64::from(t.figures.app_runtime_bytes));
    // A reservation given on the command line, or DORY's under its policy, is kept.
    for (args, from, bytes) in
        [(vec!["--code-reserve", "90000"], "given", 90_000), (vec!["--policy", "dory"], "target", 132_000)]
    {
        let o = bin()
            .args([model.to_str().unwrap(), "--format", "json", "-o", out.to_str().unwrap()])
            .args(&args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(j["totals"]["code_reserve_from"], from, "{args:?}");
        assert_eq!(j["totals"]["code_reserve_bytes"], bytes, "{args:?}");
        let flash = std::fs::metadata(out.join("network_l3.bin")).map_or(0, |m| m.len());
        assert_eq!(j["totals"]["flash_bytes"], flash, "{args:?}: the report's flash bytes are the file's");
    }
    // The dory plan keeps its weights in L3: the flash file; the default plan has none, and
    // emitting it again removes the stale file.
    assert!(out.join("network_l3.bin").exists());
    let o = bin().args([model.to_str().unwrap(), "-o", out.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join("network_l3.bin").exists(), "a stale network_l3.bin was left behind");
    // A reservation smaller than the measured code is warned about, with the figure to give.
    let o = bin()
        .args([model.to_str().unwrap(), "--code-reserve", "1000", "--measure-code", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let needed = n(&d["code_reserve_bytes"]);
    assert!(stderr(&o).contains(&format!("pass --code-reserve {needed}")), "{}", stderr(&o));
}

/// `-o` with a relative folder, as the README writes it, and --measure-code: the code-size step
/// compiles in a folder of its own, so it must not hand the compiler paths relative to ours.
#[test]
fn emitting_c_to_a_relative_folder_measures_the_code_and_succeeds() {
    let dir = scratch("relative-out");
    let model = root().join("examples/frontnet-80x32/model.json");
    let o = bin()
        .current_dir(&dir)
        .args([model.to_str().unwrap(), "--target", "gap8", "--format", "json", "-o", "out", "--measure-code"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(j["totals"]["code_bytes"]["text"].as_u64().is_some_and(|t| t > 1_000), "{j}");
    assert!(dir.join("out/network.c").exists());
    assert!(!dir.join("out/.code-size").exists(), "the measurement left its objects behind");
}

/// A reader that stops early (`| head`) ends the report quietly: no panic, no backtrace.
#[test]
fn a_closed_standard_output_ends_the_run_quietly() {
    let model = root().join("examples/frontnet-160x32/model.json");
    let mut child = bin()
        .args([model.to_str().unwrap(), "--target", "gap8"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Close the pipe at once: the model takes milliseconds to plan, so every write meets a
    // closed pipe.
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
    assert!(o.status.success(), "{:?}: {err}", o.status);
}

/// A sweep step above the clocks' range or so small that the sweep would not end is an error
/// naming the option and the range, not a panic or a hang.
#[test]
fn a_sweep_step_out_of_range_is_named() {
    let model = root().join("examples/frontnet-80x32/model.json");
    for step in ["1000", "0.001"] {
        let o = bin().args(["sweep", model.to_str().unwrap(), "--step", step]).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{step}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains("--step") && err.contains("must be between"), "{step}: {err}");
    }
}

/// A node missing a required input (here the Conv's weights, turned into a doc string) is an
/// error naming the node and the count, not an index panic.
#[test]
fn onnx_node_missing_a_required_input_is_named() {
    let dir = scratch("missing-input");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-160x16.float.onnx")).unwrap();
    // NodeProto field 1 (input) -> field 6 (doc_string), same wire type and length.
    let f = write(&dir, "noweight.onnx", &replace(&good, b"\x0a\x0bconv.weight", b"\x32\x0bconv.weight"));
    expect_failure(&[&f], &["Conv", "needs 2 input(s), has 1"]);
}

/// A Gather fed its own output (a cycle) is an error, not an endless graph walk.
#[test]
fn onnx_gather_fed_its_own_output_ends_with_an_error() {
    let dir = scratch("gather-cycle");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-80x32.nemo-id.onnx")).unwrap();
    // Gather 129 = Gather(127, 128) becomes Gather(127, 129).
    let old: &[u8] = b"\n\x03127\n\x03128\x12\x03129\"\x06Gather";
    let new: &[u8] = b"\n\x03127\n\x03129\x12\x03129\"\x06Gather";
    let f = write(&dir, "cycle.onnx", &replace(&good, old, new));
    let mut child =
        bin().arg(&f).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("the import of a cyclic Gather did not end within 60 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("'129'"), "{}", stderr(&o));
}

/// Shapes too large to address, or to place in the target's memories, are named at once: no
/// overflow to "0 B", no 4 GB allocation, no minutes in the tiler.
#[test]
fn oversized_shapes_are_named_before_any_work() {
    let dir = scratch("oversized");
    let model = |x: &str, y: &str| {
        format!(
            r#"{{"format":"frontnet-compile/model","version":1,"name":"big","inputs":["x"],"outputs":["y"],
 "tensors":[{{"name":"x","dtype":"u8","shape":{x}}},{{"name":"y","dtype":"u8","shape":{y}}}],
 "nodes":[{{"name":"pool","op":"MaxPool","kernel":[2,2],"stride":[2,2],"pads":[0,0,0,0],"inputs":["x"],"outputs":["y"]}}]}}"#
        )
    };
    for (name, x, y, needles) in [
        ("huge", "[2,2,1000000000]", "[1,1,1000000000]", vec!["tensor 'x'", "larger than"]),
        ("wrap", "[4294967296,4294967296,4294967296]", "[1,1,1]", vec!["tensor 'x'", "larger than"]),
        ("l3", "[1000,1000,1000]", "[500,500,1000]", vec!["pool", "tensor 'x'", "L2 and L3"]),
    ] {
        let f = write(&dir, &format!("{name}.json"), model(x, y).as_bytes());
        let started = std::time::Instant::now();
        expect_failure(&[&f, "--target", "gap8"], &needles);
        assert!(started.elapsed() < std::time::Duration::from_secs(20), "{name} took {:?}", started.elapsed());
    }
}

/// Clocks out of range, negative ones included, get a range message (not clap's "unexpected
/// argument", not a 300-digit latency).
#[test]
fn clocks_out_of_range_are_named() {
    let model = root().join("examples/frontnet-80x32/model.json");
    for clock in ["1e-300", "-5", "0.5"] {
        expect_failure(&[model.to_str().unwrap(), "--target", "gap8", "--cl-mhz", clock], &["run from 1 MHz up"]);
    }
    expect_failure(&[model.to_str().unwrap(), "--target", "gap8", "--fc-mhz", "1e300"], &["need more than"]);
}

/// A code reserve that leaves no L2 names the option and the L2 there is.
#[test]
fn a_code_reserve_larger_than_l2_is_named() {
    let model = root().join("examples/frontnet-80x32/model.json");
    expect_failure(
        &[model.to_str().unwrap(), "--target", "gap8", "--code-reserve", "600000"],
        &["--code-reserve", "600000 B leaves no L2"],
    );
}

/// ONNX-only import options on a model.json are refused, not silently ignored; a file without
/// an extension says so.
#[test]
fn onnx_options_on_a_model_json_and_a_missing_extension_are_named() {
    let model = root().join("examples/frontnet-80x32/model.json");
    let dequant = reference("pulp-frontnet/frontnet-80x32.nemo-id.onnx");
    expect_failure(&[model.to_str().unwrap(), "--dequant", dequant.to_str().unwrap()], &["--dequant", "NEMO ONNX"]);
    let dir = scratch("no-extension");
    let f = write(&dir, "model", &std::fs::read(&model).unwrap());
    expect_failure(&[&f], &["has no extension"]);
}

fn stdout_of(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

/// The main job's text report shows every per-layer figure a reader needs, not only cycles.
#[test]
fn text_report_shows_latency_throughput_bound_and_energy() {
    let model = root().join("examples/frontnet-160x32/model.json");
    let text = stdout_of(&[model.to_str().unwrap(), "--target", "gap8"]);
    let json: serde_json::Value =
        serde_json::from_str(&stdout_of(&[model.to_str().unwrap(), "--format", "json"])).unwrap();
    let header = text.lines().find(|l| l.starts_with("layer") && l.contains("tile HxWxC")).unwrap();
    for column in ["cycles", "% frame", "ms", "MAC/cyc", "limit: compute/DMA/L3 %", "energy µJ"] {
        assert!(header.contains(column), "no '{column}' column: {header}");
    }
    // Each layer's row carries its JSON figures as the table prints them.
    for layer in json["layers"].as_array().unwrap() {
        let name = layer["name"].as_str().unwrap();
        let row = text.lines().filter(|l| l.split_whitespace().next() == Some(name)).nth(1).unwrap();
        let cells: Vec<&str> = row.split_whitespace().collect();
        let n = cells.len();
        let pct = |k: &str| 100.0 * layer[k].as_f64().unwrap() / layer["cycles"].as_f64().unwrap();
        assert_eq!(cells[n - 6], format!("{:.1}", layer["frame_percent"].as_f64().unwrap()), "{row}");
        assert_eq!(cells[n - 5], format!("{:.3}", layer["latency_ms"].as_f64().unwrap()), "{row}");
        assert_eq!(cells[n - 4], format!("{:.2}", layer["mac_per_cycle"].as_f64().unwrap()), "{row}");
        assert_eq!(cells[n - 3], layer["bound"].as_str().unwrap(), "{row}");
        let evidence =
            format!("{:.0}/{:.0}/{:.0}", pct("compute_cycles"), pct("dma_wait_cycles"), pct("udma_wait_cycles"));
        assert_eq!(cells[n - 2], evidence, "{row}");
        assert_eq!(cells[n - 1], format!("{:.1}", layer["energy_uj"].as_f64().unwrap()), "{row}");
    }
}

/// `--format csv`: a header row of the JSON key names, one row per layer with the JSON's values,
/// then a `total` row with the whole model's figures, which no layer row repeats.
#[test]
fn csv_report_has_the_json_keys_and_values() {
    let model = root().join("examples/frontnet-80x32/model.json");
    let csv = stdout_of(&[model.to_str().unwrap(), "--format", "csv"]);
    let json: serde_json::Value =
        serde_json::from_str(&stdout_of(&[model.to_str().unwrap(), "--format", "json"])).unwrap();
    let lines: Vec<&str> = csv.split("\r\n").filter(|l| !l.is_empty()).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let layers = json["layers"].as_array().unwrap();
    assert_eq!(lines.len(), layers.len() + 2);
    for (line, layer) in lines[1..=layers.len()].iter().zip(layers) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), header.len(), "{line}");
        let cell = |key: &str| cells[header.iter().position(|h| *h == key).unwrap()];
        assert_eq!(cell("l2_bytes.code"), "", "the code reserve is the model's, in the total row only");
        assert_eq!(cell("name"), layer["name"].as_str().unwrap());
        assert_eq!(cell("cycles"), layer["cycles"].to_string());
        assert_eq!(cell("energy_uj"), layer["energy_uj"].to_string());
        assert_eq!(cell("l2_bytes.weights"), layer["l2_bytes"]["weights"].to_string());
        let shape: Vec<String> = layer["output_shape"].as_array().unwrap().iter().map(|v| v.to_string()).collect();
        assert_eq!(cell("output_shape"), shape.join("x"));
    }
    let total: Vec<&str> = lines[layers.len() + 1].split(',').collect();
    assert_eq!(total.len(), header.len());
    let cell = |key: &str| total[header.iter().position(|h| *h == key).unwrap()];
    let t = &json["totals"];
    assert_eq!(cell("name"), "total");
    assert_eq!(cell("cycles"), t["cycles"].to_string());
    assert_eq!(cell("macs"), t["macs"].to_string());
    assert_eq!(cell("l2_bytes.code"), t["code_reserve_bytes"].to_string());
    assert_eq!(cell("l2_bytes.total"), t["peak_l2_bytes"].to_string());
    assert_eq!(cell("frame_percent"), "100");
    let energy: f64 = cell("energy_uj").parse().unwrap();
    assert!((energy - 1000.0 * t["energy_mj"].as_f64().unwrap()).abs() < 1e-6);
    let compute: u64 = layers.iter().map(|l| l["compute_cycles"].as_u64().unwrap()).sum();
    assert_eq!(cell("compute_cycles"), compute.to_string());
}

/// A plan file stands in for its model everywhere after the tiler: with the model gone, the
/// report, `-o` and `run` give what they give for the model.
#[test]
fn a_plan_file_replaces_its_model() {
    let dir = scratch("plan-file");
    let model = dir.join("model.json");
    std::fs::copy(root().join("examples/frontnet-80x32/model.json"), &model).unwrap();
    let plan = dir.join("plan.json");
    let (m, p) = (model.to_str().unwrap(), plan.to_str().unwrap());
    stdout_of(&["plan", m, "-o", p]);
    let report = stdout_of(&[m, "--format", "json"]);
    let input = reference("pulp-frontnet/images/sample-87.80x48.pgm");
    let golden = stdout_of(&["run", m, "--input", input.to_str().unwrap(), "--format", "json"]);
    let out_model = dir.join("from-model");
    stdout_of(&[m, "-o", out_model.to_str().unwrap()]);
    std::fs::remove_file(&model).unwrap();
    // The same report but for the file it names (the plan's path, size and hash).
    let without_file = |text: &str| {
        let mut v: serde_json::Value = serde_json::from_str(text).unwrap();
        v.as_object_mut().unwrap().remove("model_file").expect("the report names its file");
        v
    };
    assert_eq!(without_file(&stdout_of(&[p, "--format", "json"])), without_file(&report), "report");
    let out_plan = dir.join("from-plan");
    stdout_of(&[p, "-o", out_plan.to_str().unwrap()]);
    for entry in std::fs::read_dir(&out_model).unwrap() {
        let name = entry.unwrap().file_name();
        assert!(!name.to_string_lossy().ends_with(".partial"), "{name:?}: a temporary file left behind");
        let (a, b) = (std::fs::read(out_model.join(&name)), std::fs::read(out_plan.join(&name)));
        if let (Ok(a), Ok(b)) = (a, b) {
            assert!(a == b, "{name:?} differs");
        }
    }
    let ran: serde_json::Value =
        serde_json::from_str(&stdout_of(&["run", p, "--input", input.to_str().unwrap(), "--format", "json"])).unwrap();
    let golden: serde_json::Value = serde_json::from_str(&golden).unwrap();
    assert_eq!(ran["output_int"], golden["output_int"]);
    assert_eq!(ran["output"], golden["output"]);
    // A plan file is planned already; a model-only command says what it takes.
    expect_failure(&[p, "--policy", "dory"], &["already planned", "--policy"]);
    expect_failure(&["import", p, "-o", dir.join("x.json").to_str().unwrap()], &["plan file", "takes a model"]);
    let text = std::fs::read_to_string(&plan).unwrap().replacen("\"version\": 3", "\"version\": 7", 1);
    let bad = write(&dir, "bad.plan.json", text.as_bytes());
    expect_failure(&[&bad], &["bad.plan.json", "version"]);
}

/// Base64 (RFC 4648, with padding), for writing model.json constants.
fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let n = chunk.iter().enumerate().fold(0u32, |n, (i, &b)| n | u32::from(b) << (16 - 8 * i));
        for k in 0..4 {
            out.push(if k <= chunk.len() { ABC[(n >> (18 - 6 * k) & 63) as usize] as char } else { '=' });
        }
    }
    out
}

/// A float model whose weights overflow f32 is an error naming the node, not `"output": [null]`.
#[test]
fn a_float_overflow_is_named_not_printed_as_null() {
    let dir = scratch("float-overflow");
    let model = dir.join("model.json");
    let onnx = fixture("synthetic/float_ops_opset13.onnx");
    stdout_of(&["import", onnx.to_str().unwrap(), "-o", model.to_str().unwrap()]);
    let mut m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let huge: Vec<u8> = (0..36).flat_map(|_| 3.0e38f32.to_le_bytes()).collect();
    for t in m["tensors"].as_array_mut().unwrap() {
        if t["name"] == "c_3" {
            t["data"] = serde_json::json!(base64(&huge));
        }
    }
    let bad = write(&dir, "overflow.json", serde_json::to_string(&m).unwrap().as_bytes());
    let input = fixture("synthetic/float_ops_opset13.input.npy");
    expect_failure(&["run", &bad, "--input", input.to_str().unwrap(), "--format", "json"], &["overflows", "f32"]);
}

#[test]
fn base64_matches_rfc_4648() {
    assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    assert_eq!(base64(b"fooba"), "Zm9vYmE=");
    assert_eq!(base64(b"f"), "Zg==");
}

/// An error of the whole model is headed by the model, not posing as a layer.
#[test]
fn model_wide_plan_errors_name_the_model() {
    let onnx = fixture("synthetic/float_ops_opset13.onnx");
    expect_failure(
        &[onnx.to_str().unwrap(), "-o", scratch("float-o").join("out").to_str().unwrap()],
        &["float network"],
    );
    let model = root().join("examples/frontnet-160x32/model.json");
    let o = bin().args([model.to_str().unwrap(), "--l2-budget", "1000", "--l1-budget", "52736"]).output().unwrap();
    let err = stderr(&o);
    assert!(!o.status.success() && !err.contains("panicked"), "{err}");
    assert!(!err.contains("layer 'frontnet-160x32'"), "a model-wide error posing as a layer: {err}");
}

/// A non-integer weight or requantization constant in a NEMO integer export names the
/// initializer and says it is not an integer (not "Mul is not supported in a float graph").
#[test]
fn a_non_integer_nemo_constant_is_named() {
    let dir = scratch("nemo-non-integer");
    let good = std::fs::read(reference("pulp-frontnet/frontnet-80x32.nemo-id.onnx")).unwrap();
    // TensorProto: name (field 8), then raw_data (field 9, tag 0x4a) with a 2-byte length.
    let patched = |name: &str, element: usize| -> Vec<u8> {
        let key: Vec<u8> = [&[0x42, name.len() as u8][..], name.as_bytes(), &[0x4a]].concat();
        let at = good.windows(key.len()).position(|w| w == key).expect("initializer") + key.len() + 2 + 4 * element;
        let mut bytes = good.clone();
        let v = f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
        bytes[at..at + 4].copy_from_slice(&(v + 0.25).to_le_bytes());
        bytes
    };
    let f = write(&dir, "weight.onnx", &patched("conv.weight", 3));
    expect_failure(&[&f], &["weight.onnx", "'conv.weight'", "element 3", "is not an integer"]);
    let f = write(&dir, "kappa.onnx", &patched("bn.kappa", 0));
    expect_failure(&[&f], &["kappa.onnx", "'bn.kappa'", "is not an integer"]);
}

/// uart-decode prints one JSON object per message and counts garbage and a truncated tail;
/// --app needs -o.
#[test]
fn uart_decode_reads_a_captured_stream() {
    let dir = scratch("uart-decode");
    let mut bytes = b"noise".to_vec();
    for (t, x) in [(1000u32, 1.5f32), (2000, -0.25)] {
        bytes.extend([0x90, 0x19, 0x08, 0x32]);
        bytes.extend(t.to_le_bytes());
        for v in [x, 0.0, 0.5, -1.0] {
            bytes.extend(v.to_le_bytes());
        }
    }
    bytes.extend([0x90, 0x19, 0x08, 0x32, 1, 2]);
    let f = write(&dir, "uart.bin", &bytes);
    let o = bin().args(["uart-decode", &f, "--format", "json"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> =
        String::from_utf8_lossy(&o.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    assert_eq!((lines[0]["timestamp_us"].as_u64(), lines[0]["x"].as_f64()), (Some(1000), Some(1.5)));
    assert_eq!((lines[1]["timestamp_us"].as_u64(), lines[1]["x"].as_f64()), (Some(2000), Some(-0.25)));
    assert!(
        stderr(&o).contains("2 messages, 5 bytes skipped, 0 cut short by the next header, 1 truncated"),
        "{}",
        stderr(&o)
    );
    let model = root().join("examples/frontnet-80x32/model.json");
    expect_failure(&[model.to_str().unwrap(), "--app", "aideck"], &["--output"]);
}

/// `replay`: the summary as JSON on success; a recording that is not an MCAP, a bad --crop or a
/// missing topic exits 1 (2 for a usage error) naming what is wrong, and writes nothing.
#[test]
fn replay_prints_its_summary_and_names_a_bad_recording() {
    let dir = scratch("replay");
    let out = dir.join("out.mcap");
    let model = root().join("examples/frontnet-160x32/model.json");
    let run = |recording: &Path, extra: &[&str]| -> Output {
        bin().arg("replay").arg(&model).arg(recording).arg("-o").arg(&out).args(extra).output().unwrap()
    };
    let ok = run(&fixture("replay/foxglove_raw_protobuf.mcap"), &["--format", "json"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let s: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert_eq!((s["frames"].as_u64(), s["skipped"].as_u64()), (Some(3), Some(0)));
    assert!(s["fps"].as_f64().unwrap() > 0.0 && s["truth"].is_null());
    let first = std::fs::read(&out).unwrap();
    let text = run(&fixture("replay/foxglove_raw_protobuf.mcap"), &["--threads", "2", "--engine", "reference"]);
    let said = String::from_utf8_lossy(&text.stdout);
    assert!(said.contains("3 frames") && said.contains("golden interpreter (2 threads)"), "{said}");
    assert_eq!(std::fs::read(&out).unwrap(), first, "the engine and the threads change nothing in the file");
    let zero = run(&fixture("replay/foxglove_raw_protobuf.mcap"), &["--threads", "0"]);
    assert_eq!(zero.status.code(), Some(2), "{}", stderr(&zero));
    std::fs::remove_file(&out).unwrap();
    let bad = run(&root().join("Cargo.toml"), &[]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(stderr(&bad).contains("Cargo.toml") && stderr(&bad).contains("MCAP"), "{}", stderr(&bad));
    let usage = run(&fixture("replay/ros2_image.mcap"), &["--crop", "1,2,3"]);
    assert_eq!(usage.status.code(), Some(2));
    assert!(stderr(&usage).contains("X,Y,W,H"), "{}", stderr(&usage));
    let topic = run(&fixture("replay/ros2_image.mcap"), &["--topic", "/none"]);
    assert_eq!(topic.status.code(), Some(1));
    assert!(stderr(&topic).contains("/camera/image_raw (sensor_msgs/msg/Image)"), "{}", stderr(&topic));
    assert!(!out.exists());
}

/// `--plot` and `sweep --plot` write the five figures, byte-identical from run to run, with
/// every layer named, the L2 size drawn and the sweep's best point in the energy figure.
#[test]
fn plots_are_written_deterministically_and_show_the_reports_numbers() {
    let model = root().join("examples/frontnet-160x32/model.json");
    let figures = |dir: &Path| -> Vec<(String, String)> {
        let r = bin().arg(&model).arg("--plot").arg(dir).arg("--format").arg("json").output().unwrap();
        assert!(r.status.success(), "{}", stderr(&r));
        let s = bin().arg("sweep").arg(&model).arg("--plot").arg(dir).output().unwrap();
        assert!(s.status.success(), "{}", stderr(&s));
        ["memory", "timeline", "layers", "energy", "throughput"]
            .iter()
            .map(|f| (f.to_string(), std::fs::read_to_string(dir.join(format!("{f}.svg"))).unwrap()))
            .collect()
    };
    let (a, b) = (figures(&scratch("plots-a")), figures(&scratch("plots-b").join("made")));
    assert_eq!(a, b, "same model, same bytes");
    let svg = |name: &str| a.iter().find(|f| f.0 == name).unwrap().1.clone();
    for (name, text) in &a {
        assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"), "{name}");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&bin().arg(&model).arg("--format").arg("json").output().unwrap().stdout).unwrap();
    for layer in report["layers"].as_array().unwrap() {
        let name = format!(">\n{}\n</text>", layer["name"].as_str().unwrap());
        for f in ["memory", "layers"] {
            assert!(svg(f).contains(&name), "{f}.svg lacks {name}");
        }
        // layers.svg labels each bar with the layer's share of the frame.
        let share = format!("{:.1} %", layer["frame_percent"].as_f64().unwrap());
        assert!(svg("layers").contains(&share), "layers.svg lacks {share}");
        // The timeline's rows say each layer's time and wait share.
        let ms = layer["latency_ms"].as_f64().unwrap();
        let row = format!(">\n{}  {ms:.2} ms, ", layer["name"].as_str().unwrap());
        assert!(svg("timeline").contains(&row), "timeline.svg lacks {row}");
    }
    // The dashed line is the L2 budget the plan was made for (code reserve + the arrays' budget,
    // here the chip's L2 less the boot ROM's share), the solid one the chip's L2.
    let t = &report["totals"];
    let budget = (t["code_reserve_bytes"].as_u64().unwrap() + t["l2"]["given"].as_u64().unwrap()) as f64 / 1000.0;
    assert_eq!(budget, t["l2_plan_in_bytes"].as_u64().unwrap() as f64 / 1000.0);
    assert!(svg("memory").contains(&format!("L2 budget ({budget:.1} kB)")), "{budget}");
    assert!(svg("memory").contains("physical L2 (524.3 kB)"));
    assert!(svg("layers").contains("SIMD peak: 8 cores × 4 = 32"));
    let latency = report["totals"]["latency_ms"].as_f64().unwrap();
    assert!(svg("timeline").contains(&format!("{latency:.2} ms per frame")), "{latency}");
    let sweep: serde_json::Value =
        serde_json::from_slice(&bin().arg("sweep").arg(&model).arg("--format").arg("json").output().unwrap().stdout)
            .unwrap();
    let best = &sweep["best_energy"];
    let title = format!(
        "best {:.3} mJ at FC {:.0} / cluster {:.0} MHz",
        best["energy_mj"].as_f64().unwrap(),
        best["fc_mhz"].as_f64().unwrap(),
        best["cl_mhz"].as_f64().unwrap()
    );
    assert!(svg("energy").contains(&title), "{title}");
    assert!(svg("throughput").contains("least energy per frame"));
    // The energy map marks all three named points and writes each cell's value.
    let fps = format!("peak throughput: {:.1} frame/s", sweep["peak_throughput"]["fps"].as_f64().unwrap());
    let mw = format!("least power: {:.1} mW", sweep["min_power"]["power_mw"].as_f64().unwrap());
    assert!(svg("energy").contains(&fps) && svg("energy").contains(&mw), "{fps} / {mw}");
    assert!(svg("energy").contains(&format!(">\n{:.2}\n</text>", best["energy_mj"].as_f64().unwrap())));
    // A float model has no deployment to draw.
    let float = bin()
        .arg(root().join("examples/frontnet-160x32/model.float.json"))
        .arg("--plot")
        .arg(scratch("plots-float"))
        .output()
        .unwrap();
    assert_eq!(float.status.code(), Some(1));
    assert!(stderr(&float).contains("quantize"), "{}", stderr(&float));
}

/// The report's `-o` is a folder: a path that reads as a report file, or is a file, is refused
/// with the redirect that saves a report, and nothing is created.
#[test]
fn output_naming_a_report_file_is_refused_with_the_redirect() {
    let dir = scratch("o-report-file");
    let model = root().join("examples/frontnet-80x32/model.json");
    let json = dir.join("report.json");
    let model = model.to_str().unwrap();
    expect_failure(
        &[model, "--format", "json", "-o", json.to_str().unwrap()],
        &["report.json", "folder", "--format json > "],
    );
    assert!(!json.exists(), "a report.json was created");
    let csv = dir.join("r.CSV");
    expect_failure(&[model, "-o", csv.to_str().unwrap()], &["--format csv > "]);
    let file = write(&dir, "plain", b"x");
    expect_failure(&[model, "-o", &file], &["plain", "is a file"]);
}

/// Planning runs no compiler: with the cross compiler absent, half installed (Debian's
/// gcc-riscv64-unknown-elf without picolibc) or complete, the report is the same, its code
/// reserve estimated; `--measure-code` names the package that is missing.
#[test]
fn the_report_is_the_same_whatever_cross_compiler_is_installed() {
    let dir = scratch("half-toolchain");
    let stand_in = |sub: &str, gcc: &str| {
        let bin = dir.join(sub);
        std::fs::create_dir_all(&bin).unwrap();
        for (name, script) in [("riscv64-unknown-elf-gcc", gcc), ("riscv64-unknown-elf-size", "echo size 1")] {
            let path = bin.join(name);
            std::fs::write(&path, format!("#!/bin/sh\n{script}\n")).unwrap();
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        format!("{}:/usr/bin:/bin", bin.display())
    };
    // gcc answers --version, finds no picolibc.specs (it prints the bare name) and fails to compile.
    let half = stand_in(
        "half",
        r#"case "$1" in --version) echo "riscv64-unknown-elf-gcc 12.2.0";; -print-file-name=*) echo "${1#-print-file-name=}";; *) echo "cannot read spec file 'picolibc.specs'" >&2; exit 1;; esac"#,
    );
    let absent = stand_in("absent", "exit 127");
    let model = root().join("examples/frontnet-80x32/model.json");
    let report = |path: &str| {
        let o = bin().arg(&model).env("PATH", path).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8(o.stdout).unwrap()
    };
    let with_half = report(&half);
    assert_eq!(with_half, report(&absent));
    assert_eq!(with_half, report(&std::env::var("PATH").unwrap()), "the machine's own toolchain");
    assert!(with_half.contains("for code (estimated: the network's code"), "{with_half}");
    for (path, package) in [(&half, "picolibc-riscv64-unknown-elf"), (&absent, "gcc-riscv64-unknown-elf")] {
        let o = bin().arg(&model).arg("--measure-code").env("PATH", path).output().unwrap();
        assert!(!o.status.success());
        assert!(
            stderr(&o).contains(&format!("--measure-code: needs the chip's cross compiler: install {package}")),
            "{}",
            stderr(&o)
        );
    }
}

/// A float model's report says in one line that nothing is deployed and what to run, in the
/// text and the JSON; an integer model's has no note.
#[test]
fn a_float_models_report_says_to_quantize_it_first() {
    let float = root().join("examples/frontnet-160x32/model.float.json");
    let text = bin().arg(&float).output().unwrap();
    assert!(text.status.success(), "{}", stderr(&text));
    let out = String::from_utf8_lossy(&text.stdout);
    // Below the model line and the file's line.
    let note = out.lines().nth(2).unwrap_or_default();
    assert!(note.starts_with("note: a float model") && note.contains("frontnet-compile quantize"), "{out}");
    assert!(out.contains("as the quantized network holds them"), "{out}");
    let json = bin().arg(&float).args(["--format", "json"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert!(v["note"].as_str().is_some_and(|n| n.contains("quantize")), "{v}");
    let integer =
        bin().arg(root().join("examples/frontnet-80x32/model.json")).args(["--format", "json"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&integer.stdout).unwrap();
    assert!(v.get("note").is_none());
}

/// `--measured FILE`: a GVSoC result joined by layer name (the committed measurement of the
/// 160x32 under the default policy), each layer's measured cycles and the estimate's error
/// beside the estimate; a result of another network, or not one at all, is a named error.
#[test]
fn measured_cycles_join_the_report_by_layer_name() {
    let dir = scratch("measured");
    let runs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("compiler/targets/gap8-gvsoc-cycles.json")).unwrap())
            .unwrap();
    let run = runs["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["model"] == "examples/frontnet-160x32/model.json" && r["policy"] == "default")
        .unwrap();
    let result = serde_json::json!({"layers": run["layers"], "network_cycles": run["network_cycles"]});
    let file = write(&dir, "result.json", result.to_string().as_bytes());
    let model = root().join("examples/frontnet-160x32/model.json");
    let m = model.to_str().unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&stdout_of(&[m, "--format", "json", "--measured", &file])).unwrap();
    let measured = &json["measured"];
    for (row, layer) in measured["layers"].as_array().unwrap().iter().zip(json["layers"].as_array().unwrap()) {
        let name = layer["name"].as_str().unwrap();
        let want =
            run["layers"].as_array().unwrap().iter().find(|l| l["name"] == name).unwrap()["cycles"].as_u64().unwrap();
        assert_eq!((row["name"].as_str().unwrap(), row["measured_cycles"].as_u64().unwrap()), (name, want));
        assert_eq!(row["estimated_cycles"], layer["cycles"]);
        let est = layer["cycles"].as_f64().unwrap();
        let err = row["error_percent"].as_f64().unwrap();
        assert!((err - 100.0 * (est - want as f64) / want as f64).abs() < 1e-9, "{name}: {err}");
    }
    assert_eq!(measured["cycles"], run["network_cycles"]);
    let text = stdout_of(&[m, "--measured", &file]);
    assert!(text.contains("measured (") && text.contains("error %"), "{text}");
    // Another network's result, a file that is not a result, a layer without cycles.
    let other = serde_json::json!({"layers": [{"name": "layer9.conv7", "cycles": 5}]});
    expect_failure(
        &[m, "--measured", &write(&dir, "other.json", other.to_string().as_bytes())],
        &["layer9.conv7", "not a layer of this deployment"],
    );
    expect_failure(&[m, "--measured", &write(&dir, "garbage.json", b"{\"layers\": 3")], &["not JSON"]);
    let uncounted = serde_json::json!({"layers": [{"name": "fc"}]});
    expect_failure(
        &[m, "--measured", &write(&dir, "fc.json", uncounted.to_string().as_bytes())],
        &["'fc'", "\"cycles\""],
    );
}

/// The report names the exact file it describes (path, size, SHA-256) and the tool's version,
/// in JSON and in the text.
#[test]
fn the_report_names_its_model_file_by_hash_and_the_tool_by_version() {
    let model = root().join("examples/frontnet-80x32/model.json");
    let bytes = std::fs::read(&model).unwrap();
    let m = model.to_str().unwrap();
    let v: serde_json::Value = serde_json::from_str(&stdout_of(&[m, "--format", "json"])).unwrap();
    assert_eq!(v["model_file"]["bytes"], bytes.len() as u64);
    assert_eq!(v["model_file"]["sha256"], frontnet_compiler::sha256::sha256_hex(&bytes));
    assert_eq!(v["model_file"]["path"], m);
    assert_eq!(v["tool"], concat!("frontnet-compile ", env!("CARGO_PKG_VERSION")));
    let text = stdout_of(&[m]);
    assert!(text.contains(&format!("sha256 {}", frontnet_compiler::sha256::sha256_hex(&bytes))), "{text}");
    assert!(text.lines().next().unwrap().contains(env!("CARGO_PKG_VERSION")), "{text}");
}

/// memory.svg stacks each layer's `l2_resident` (every buffer in L2 while it runs, up to the
/// highest byte in use): the parts add up, and the tallest bar is the report's peak L2 — with
/// every weight resident (default) and with weights streamed from L3 (`--policy dory`).
#[test]
fn the_memory_figures_tallest_bar_is_the_reports_peak_l2() {
    let model = root().join("examples/frontnet-160x32/model.json");
    for policy in ["default", "dory"] {
        let report: serde_json::Value =
            serde_json::from_str(&stdout_of(&[model.to_str().unwrap(), "--policy", policy, "--format", "json"]))
                .unwrap();
        let mut tallest = 0;
        for layer in report["layers"].as_array().unwrap() {
            let r = &layer["l2_resident"];
            let parts: u64 = ["code", "weights", "weights_other", "weights_next", "activations", "other"]
                .iter()
                .map(|k| r[k].as_u64().unwrap())
                .sum();
            assert_eq!(parts, r["total"].as_u64().unwrap(), "{policy} {}", layer["name"]);
            tallest = tallest.max(parts);
        }
        assert_eq!(tallest, report["totals"]["peak_l2_bytes"].as_u64().unwrap(), "{policy}");
    }
}

/// Headless Chromium (Debian's `chromium`, which scripts/test.sh installs), found on PATH or
/// named by FRONTNET_CHROMIUM; missing, the test fails and says so.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("FRONTNET_CHROMIUM") {
        return PathBuf::from(p);
    }
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        if let Some(dir) =
            std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()).find(|d| d.join(name).is_file())
        {
            return dir.join(name);
        }
    }
    panic!("no headless browser: install Debian's chromium (scripts/test.sh does) or set FRONTNET_CHROMIUM");
}

/// The browser's DOM of `url` after its scripts ran, and its console lines (any is a failure:
/// the page logs nothing).
fn browse(url: &str) -> (String, Vec<String>) {
    let o = Command::new(chromium())
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0", "--dump-dom", url])
        .output()
        .unwrap();
    assert!(o.status.success(), "chromium: {}", String::from_utf8_lossy(&o.stderr));
    let console =
        String::from_utf8_lossy(&o.stderr).lines().filter(|l| l.contains(":CONSOLE")).map(String::from).collect();
    (String::from_utf8(o.stdout).unwrap(), console)
}

/// `--html` writes one self-contained page that a real browser (headless Chromium) loads without
/// a console message, with every layer's row, the three figures rendered and the table sorting
/// by a column.
#[test]
fn the_html_report_loads_in_headless_chromium() {
    let dir = scratch("html-report");
    let page = dir.join("report.html");
    let model = root().join("examples/frontnet-160x32/model.json");
    let r = bin().arg(&model).arg("--html").arg(&page).output().unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing fetched (the SVG namespace URI is a name, not a request).
    for needle in ["src=", "href=", "@import", "url("] {
        assert!(!html.contains(needle), "the page refers to another file: {needle}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&stdout_of(&[model.to_str().unwrap(), "--format", "json"])).unwrap();
    let layers = report["layers"].as_array().unwrap();
    let url = format!("file://{}", page.display());
    let (dom, console) = browse(&url);
    assert!(console.is_empty(), "console: {console:?}");
    assert!(dom.contains(&format!("data-ready=\"{}\"", layers.len())), "the script did not run to its end");
    for l in layers {
        assert!(dom.contains(&format!("<tr data-layer=\"{}\">", l["name"].as_str().unwrap())), "{}", l["name"]);
    }
    assert_eq!(dom.matches("<svg").count(), 3, "three figures");
    // Sorted by cycles (column 12) on load: the rows in ascending cycles.
    let (sorted, console) = browse(&format!("{url}#sort=12"));
    assert!(console.is_empty(), "console: {console:?}");
    let order: Vec<&str> = sorted.split("<tr data-layer=\"").skip(1).map(|s| s.split('"').next().unwrap()).collect();
    let mut by_cycles: Vec<(u64, &str)> =
        layers.iter().map(|l| (l["cycles"].as_u64().unwrap(), l["name"].as_str().unwrap())).collect();
    by_cycles.sort();
    assert_eq!(order, by_cycles.iter().map(|c| c.1).collect::<Vec<_>>());
    // A laptop-screen screenshot that is not blank.
    let shot = dir.join("shot.png");
    let o = Command::new(chromium())
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--window-size=1366,900"])
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .output()
        .unwrap();
    assert!(o.status.success(), "chromium: {}", String::from_utf8_lossy(&o.stderr));
    let img = frontnet_compiler::replay::decode::compressed_to_grey("png", &std::fs::read(&shot).unwrap()).unwrap();
    assert_eq!((img.width, img.height), (1366, 900));
    let inked = img.pixels.iter().filter(|&&p| p < 200).count();
    assert!(inked * 50 > img.pixels.len(), "{inked} dark pixels of {}", img.pixels.len());
}

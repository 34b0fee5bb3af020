//! plan.json, the contract between the compiler and everything after it: for the shipped
//! models, PenguiNet_32 and the nanocockpit bundle under both policies, the plan read back from
//! its file is the plan (so the report and the emitted folder from it are the model's), it
//! runs bit-exactly with the model absent, and corrupted plan files are rejected by name.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use frontnet_backends::Backend;
use frontnet_backends::c::CBackend;
use frontnet_compiler::compile::compile;
use frontnet_compiler::cost::operating_point::default_point;
use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::report;
use frontnet_compiler::tiler::{PlanOptions, Policy};
use frontnet_ir::plan::{DeployPlan, PLAN_VERSION, from_plan_json, to_plan_json};
use frontnet_ir::plan_valid::validate;
use frontnet_tests::*;
use serde_json::{Value, json};

fn models() -> Vec<(String, std::path::PathBuf, std::path::PathBuf)> {
    let mut v: Vec<_> = VARIANTS
        .iter()
        .map(|m| {
            let p = project_root().join(format!("examples/frontnet-{m}/model.json"));
            (format!("frontnet-{m}"), p, image(m, "sample-87"))
        })
        .collect();
    v.push((
        "penguinet32".into(),
        reference("dory-penguinet32/model_int.onnx"),
        reference("dory-penguinet32/input.txt"),
    ));
    v.push((
        "nanocockpit".into(),
        reference("nanocockpit-frontnet-160x32-bgaug/manifest.json"),
        image("160x32", "sample-87"),
    ));
    v
}

fn reread(plan: &DeployPlan) -> DeployPlan {
    let text = to_plan_json(plan);
    assert_eq!(text, to_plan_json(plan), "plan.json is deterministic");
    let back = from_plan_json(&text).unwrap();
    validate(&back).unwrap_or_else(|e| panic!("{}: {e}", plan.model));
    back
}

// A plan file is the plan: its report, emitted folder and run are the model's.
test_per_case! { plan_file_is_the_plan;
    plan_file_of_frontnet_160x32: "frontnet-160x32",
    plan_file_of_frontnet_160x16: "frontnet-160x16",
    plan_file_of_frontnet_80x32: "frontnet-80x32",
    plan_file_of_penguinet32: "penguinet32",
    plan_file_of_nanocockpit: "nanocockpit",
}

#[test]
fn every_model_has_its_plan_file_test() {
    let tests = include_str!("plan_file.rs");
    for (name, _, _) in models() {
        assert!(tests.contains(&format!(": \"{name}\",")), "no plan-file test of {name}");
    }
}

/// Model `model` of [`models`], under both policies: the plan read back from its file is the
/// plan, and its report, emitted files and run on the plan executor are the model's.
fn plan_file_is_the_plan(model: &str) {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let op = default_point(&target).unwrap();
    let backend = CBackend::default();
    for (name, path, input) in models().into_iter().filter(|m| m.0 == model) {
        let graph = load(&path, &ImportOptions::default());
        let golden = run(&graph, &input);
        for policy in [Policy::Default, Policy::Dory] {
            let what = format!("{name} {policy:?}");
            let plan = compile(
                &graph,
                &target,
                &PlanOptions { policy, ..Default::default() },
                Some(&backend),
                Default::default(),
            )
            .unwrap_or_else(|e| panic!("{what}: {e}"));
            let back = reread(&plan);
            assert_eq!(back, plan, "{what}: the plan read back");
            let a = serde_json::to_string(&report::from_plan(&plan, &op).unwrap()).unwrap();
            let b = serde_json::to_string(&report::from_plan(&back, &op).unwrap()).unwrap();
            assert_eq!(a, b, "{what}: report");
            let (a, b) = (validate(&plan).unwrap(), validate(&back).unwrap());
            assert_eq!(backend.emit(a).unwrap(), backend.emit(b).unwrap(), "{what}: emitted files");
            // The plan executor on the plan alone (no graph anywhere) equals the golden run.
            let ran = frontnet_compiler::run::run_plan(back, &input).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_eq!(ran.trace.output.as_int(), golden.output_int.as_ref().and_then(|a| a.as_int()), "{what}");
            let floats: Vec<f64> = ran.outputs.iter().flat_map(|a| a.to_f64()).collect();
            let expected: Vec<f64> = golden.outputs.iter().flat_map(|a| a.to_f64()).collect();
            assert_eq!(floats, expected, "{what}: dequantized output");
        }
    }
}

/// The 80×32 plan as JSON, for mutation.
fn plan_value() -> Value {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let plan = compile(&graph, &target, &PlanOptions::default(), None, Default::default()).unwrap();
    serde_json::from_str(&to_plan_json(&plan)).unwrap()
}

fn check(v: &Value) -> Result<(), String> {
    let plan = from_plan_json(&serde_json::to_string(v).unwrap()).map_err(|e| e.to_string())?;
    validate(&plan).map(|_| ()).map_err(|e| e.to_string())
}

/// The first step of layer `layer` that is a kernel call, and of a transfer start.
fn step_index(v: &Value, layer: usize, kind: &str) -> usize {
    v["layers"][layer]["steps"].as_array().unwrap().iter().position(|s| s.get(kind).is_some()).unwrap()
}

#[test]
fn corrupted_plan_files_are_rejected_by_name() {
    let base = plan_value();
    check(&base).unwrap();
    let buffers = base["buffers"].as_array().unwrap().clone();
    let kernel = step_index(&base, 1, "Kernel");
    let start = step_index(&base, 1, "Start");
    let wait = base["layers"][1]["steps"].as_array().unwrap().iter().position(|s| s.get("Wait").is_some()).unwrap();
    type Mutation = Box<dyn Fn(&mut Value)>;
    let step_start = format!("step {start}");
    let first_kernel = step_index(&base, 0, "Kernel");
    let step_first_kernel = format!("step {first_kernel}");
    let im2col_at = format!("L1[{}]", base["layers"][0]["steps"][first_kernel]["Kernel"]["im2col_addr"]);
    let cases: Vec<(&str, Mutation, Vec<&str>)> = vec![
        ("wrong format", Box::new(|v| v["format"] = json!("frontnet-model")), vec!["format", "frontnet-plan"]),
        ("newer version", Box::new(|v| v["version"] = json!(PLAN_VERSION + 1)), vec!["version", "4"]),
        ("missing field", Box::new(|v| drop(v.as_object_mut().unwrap().remove("io"))), vec!["missing field", "io"]),
        ("unknown field", Box::new(|v| v["layers"][0]["tilez"] = json!(3)), vec!["unknown field", "tilez"]),
        ("bad constant bytes", Box::new(|v| v["preloads"][0]["bytes"] = json!("0g")), vec!["hex digit"]),
        (
            "preload outside L2",
            Box::new(|v| v["preloads"][0]["addr"]["offset"] = json!(600_000)),
            vec!["preload", "beyond"],
        ),
        (
            "transfer beyond L1",
            Box::new(move |v| v["layers"][1]["steps"][start]["Start"]["dst"]["offset"] = json!(70_000)),
            vec!["layer 1", &step_start, "transfer", "beyond"],
        ),
        (
            "a wait for nothing",
            Box::new(move |v| v["layers"][1]["steps"][wait] = json!({"Wait": 99_999})),
            vec!["layer 1", "99999", "not in flight"],
        ),
        (
            "a kernel reading unwritten L1",
            // The first layer's input read from its own im2col buffer, which only the call writes.
            Box::new(move |v| {
                let call = &mut v["layers"][0]["steps"][first_kernel]["Kernel"];
                call["in_addr"][0] = call["im2col_addr"].clone();
            }),
            vec!["layer 0", &step_first_kernel, &im2col_at, "nothing has written"],
        ),
        (
            "live buffers overlap",
            Box::new({
                let buffers = buffers.clone();
                move |v| {
                    // The input and the first layer's output are both live during layer 0 (the
                    // smaller input moved into the output, so that both stay inside L2).
                    let input = buffers.iter().position(|b| b["name"] == v["io"]["input_name"]).unwrap();
                    let o = v["layers"][0]["l2"]["output_buffer"].as_u64().unwrap() as usize;
                    v["buffers"][input]["addr"] = buffers[o]["addr"].clone();
                }
            }),
            vec!["buffers", "while both are live"],
        ),
        (
            "tile geometry",
            Box::new(move |v| {
                let h = v["layers"][1]["steps"][kernel]["Kernel"]["out"]["h"].as_u64().unwrap();
                v["layers"][1]["steps"][kernel]["Kernel"]["out"]["h"] = json!(h + 1);
            }),
            vec!["layer 1", "tile 0"],
        ),
        ("conv groups", Box::new(|v| v["layers"][1]["kernel"]["Conv"]["groups"] = json!(3)), vec!["layer 1", "groups"]),
        (
            "duplicate transfer id",
            Box::new(|v| {
                let first = v["layers"][0]["steps"][0].clone();
                let steps = v["layers"][0]["steps"].as_array_mut().unwrap();
                steps.insert(1, first);
            }),
            vec!["layer 0", "step 1", "started twice"],
        ),
        ("over budget", Box::new(|v| v["used"][0] = json!(70_000)), vec!["L1", "budget"]),
        (
            "dequantization size",
            Box::new(|v| v["io"]["dequantize"]["scale"] = json!([1.0, 2.0, 3.0])),
            vec!["dequantize", "scale"],
        ),
        (
            "a transfer never waited for",
            Box::new(move |v| drop(v["layers"][1]["steps"].as_array_mut().unwrap().remove(wait))),
            vec!["layer 1", "before transfer", "lands"],
        ),
        (
            "two transfers in flight into the same bytes",
            Box::new(move |v| {
                let first = v["layers"][1]["steps"][start].clone();
                let mut twin = first.clone();
                twin["Start"]["id"] = json!(88_888);
                v["layers"][1]["steps"].as_array_mut().unwrap().insert(start + 1, twin);
            }),
            vec!["layer 1", "transfer 88888", "while transfer", "in flight"],
        ),
        (
            "the output's transfer never waited for",
            Box::new(|v| {
                let steps = v["layers"].as_array_mut().unwrap().last_mut().unwrap()["steps"].as_array_mut().unwrap();
                let last_wait = steps.iter().rposition(|s| s.get("Wait").is_some()).unwrap();
                steps.remove(last_wait);
            }),
            vec!["never waited for"],
        ),
    ];
    assert!(cases.len() >= 10);
    for (what, mutate, needles) in cases {
        let mut v = base.clone();
        mutate(&mut v);
        let err = check(&v).err().unwrap_or_else(|| panic!("{what}: accepted"));
        for n in needles {
            assert!(err.contains(n), "{what}: '{err}' does not mention '{n}'");
        }
    }
}

/// The hex image of preload `tensor` with its first `elem_bytes` value set to `value`.
fn set_first_value(v: &mut Value, tensor: &str, value: i64) {
    let pre = v["preloads"].as_array_mut().unwrap().iter_mut().find(|p| p["tensor"] == tensor).unwrap();
    let width = pre["elem_bytes"].as_u64().unwrap() as usize;
    let hex: String = value.to_le_bytes()[..width].iter().map(|b| format!("{b:02x}")).collect();
    let bytes = pre["bytes"].as_str().unwrap().to_string();
    pre["bytes"] = json!(format!("{hex}{}", &bytes[2 * width..]));
}

/// Plans edited as a user might, each valid in its structure, that the kernels would compute
/// differently from the executor (or not at all): the validator refuses each by name.
#[test]
fn edited_kernel_parameters_are_refused_by_name() {
    let base = plan_value();
    check(&base).unwrap();
    let first = step_index(&base, 1, "Kernel");
    let used_l1 = base["used"][0].as_u64().unwrap();
    type Mutation = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(&str, Mutation, Vec<&str>)> = vec![
        (
            "window mode with a zero kappa",
            Box::new(|v| {
                v["layers"][1]["requant"] = json!("Window");
                set_first_value(v, "layer1.conv1.kappa", 0);
            }),
            vec!["layer 1", "output channel 0", "κ 0", "Window"],
        ),
        (
            "window mode without its window table",
            Box::new(|v| v["layers"][1]["requant"] = json!("Window")),
            vec!["layer 1", "im2col buffer holds", "needs"],
        ),
        (
            "split mode with a shift it cannot compute",
            Box::new(|v| v["layers"][1]["kernel"]["Conv"]["requant"]["shift"] = json!(40)),
            vec!["layer 1", "Split", "shift 40"],
        ),
        (
            "narrow mode where kappa times the accumulator leaves 32 bits",
            Box::new(|v| v["layers"][1]["requant"] = json!("Narrow")),
            vec!["layer 1", "Narrow", "exactly"],
        ),
        (
            "a narrow layer's kappa edited past 32-bit arithmetic",
            Box::new(|v| set_first_value(v, "conv.kappa", i64::from(i32::MAX))),
            vec!["layer 0", "output channel 0", "Narrow"],
        ),
        (
            "8-byte parameters under a 32-bit mode",
            Box::new(|v| v["layers"][0]["param_bytes"] = json!(8)),
            vec!["layer 0"],
        ),
        (
            "a clamp beyond the output type",
            Box::new(|v| v["layers"][1]["kernel"]["Conv"]["requant"]["max"] = json!(300)),
            vec!["layer 1", "clamp", "300", "u8"],
        ),
        (
            "a fused requantization on an int32 linear layer",
            Box::new(|v| {
                v["layers"][7]["kernel"]["Linear"]["fused"] =
                    json!({"mul": 1, "add": 0, "requant": {"shift": 0, "min": 0, "max": 255}});
            }),
            vec!["layer 7", "writes bytes", "i32"],
        ),
        (
            "more cores than the target has",
            Box::new(|v| v["layers"][2]["cores"] = json!(9)),
            vec!["layer 2", "9 cores", "target has 8"],
        ),
        (
            "a used figure below what the plan touches",
            Box::new(move |v| v["used"][0] = json!(used_l1 - 64)),
            vec!["the plan uses of it"],
        ),
        (
            "a weight preload deleted",
            Box::new(|v| v["preloads"].as_array_mut().unwrap().retain(|p| p["tensor"] != "layer2.conv1.weight")),
            vec!["layer 3", "nothing has written"],
        ),
        (
            "an im2col buffer shorter than the path needs",
            Box::new(move |v| v["layers"][1]["steps"][first]["Kernel"]["im2col_bytes"] = json!(4)),
            vec!["layer 1", "im2col buffer holds 4 B"],
        ),
    ];
    for (what, mutate, needles) in cases {
        let mut v = base.clone();
        mutate(&mut v);
        let err = check(&v).err().unwrap_or_else(|| panic!("{what}: accepted"));
        for n in needles {
            assert!(err.contains(n), "{what}: '{err}' does not mention '{n}'");
        }
    }
}

/// Whether `v` matches `schema` for the keywords docs/plan-format.schema.json uses (`type`,
/// `const`, `enum`, `properties`, `required`, `additionalProperties`, `items`, `minItems`,
/// `maxItems`, `minimum`, `maximum`, `pattern` as hex, `oneOf`, `$ref`); the first mismatch.
fn conforms(v: &Value, schema: &Value, root: &Value, at: &str) -> Result<(), String> {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        let name = r.trim_start_matches("#/$defs/");
        return conforms(v, &root["$defs"][name], root, at);
    }
    if let Some(options) = schema.get("oneOf").and_then(Value::as_array) {
        let n = options.iter().filter(|o| conforms(v, o, root, at).is_ok()).count();
        return if n == 1 { Ok(()) } else { Err(format!("{at}: matches {n} of the oneOf options")) };
    }
    if let Some(c) = schema.get("const")
        && c != v
    {
        return Err(format!("{at}: {v} is not {c}"));
    }
    if let Some(e) = schema.get("enum").and_then(Value::as_array)
        && !e.contains(v)
    {
        return Err(format!("{at}: {v} is not one of {e:?}"));
    }
    let ty = schema.get("type").and_then(Value::as_str);
    let type_ok = match ty {
        None => true,
        Some("object") => v.is_object(),
        Some("array") => v.is_array(),
        Some("string") => v.is_string(),
        Some("integer") => v.is_i64() || v.is_u64(),
        Some("number") => v.is_number(),
        Some("boolean") => v.is_boolean(),
        Some("null") => v.is_null(),
        Some(other) => return Err(format!("schema type {other} not handled")),
    };
    if !type_ok {
        return Err(format!("{at}: {v} is not a {}", ty.unwrap_or("?")));
    }
    if let Some(min) = schema.get("minimum").and_then(Value::as_f64)
        && v.as_f64().is_some_and(|x| x < min)
    {
        return Err(format!("{at}: {v} < {min}"));
    }
    if let Some(max) = schema.get("maximum").and_then(Value::as_f64)
        && v.as_f64().is_some_and(|x| x > max)
    {
        return Err(format!("{at}: {v} > {max}"));
    }
    if schema.get("pattern").is_some()
        && let Some(s) = v.as_str()
        && (s.len() % 2 != 0 || !s.bytes().all(|b| b.is_ascii_hexdigit()))
    {
        return Err(format!("{at}: not hex bytes"));
    }
    if let Some(obj) = v.as_object() {
        let props = schema.get("properties").and_then(Value::as_object);
        for r in schema.get("required").and_then(Value::as_array).into_iter().flatten() {
            if !obj.contains_key(r.as_str().unwrap_or("")) {
                return Err(format!("{at}: missing {r}"));
            }
        }
        for (k, x) in obj {
            let sub = props.and_then(|p| p.get(k));
            match (sub, schema.get("additionalProperties")) {
                (Some(s), _) => conforms(x, s, root, &format!("{at}.{k}"))?,
                (None, Some(Value::Bool(false))) => return Err(format!("{at}: unexpected key {k}")),
                (None, Some(s)) if s.is_object() => conforms(x, s, root, &format!("{at}.{k}"))?,
                _ => {}
            }
        }
    }
    if let Some(items) = v.as_array() {
        let n = items.len() as u64;
        if schema.get("minItems").and_then(Value::as_u64).is_some_and(|m| n < m)
            || schema.get("maxItems").and_then(Value::as_u64).is_some_and(|m| n > m)
        {
            return Err(format!("{at}: {n} items"));
        }
        if let Some(s) = schema.get("items") {
            for (i, x) in items.iter().enumerate() {
                conforms(x, s, root, &format!("{at}[{i}]"))?;
            }
        }
    }
    Ok(())
}

/// The published JSON Schema describes the plan files this build writes (an independent
/// validator, Python's jsonschema, checks the same: scripts/check_plan_schema.py).
#[test]
fn plan_files_conform_to_the_published_schema() {
    let schema: Value =
        serde_json::from_str(&std::fs::read_to_string(project_root().join("docs/plan-format.schema.json")).unwrap())
            .unwrap();
    let v = plan_value();
    conforms(&v, &schema, &schema, "plan").unwrap();
    let mut bad = v.clone();
    bad["layers"][0]["kernel"] = json!({"Conv": {"kernel": [3, 3]}});
    assert!(conforms(&bad, &schema, &schema, "plan").is_err(), "the schema checker is not a no-op");
}

//! A validated plan is a promise about the emitted code. The numbers of the shipped models'
//! plans (both policies, every field of the plan and every constant's first values) are set to
//! edge values one at a time; a mutant the validator accepts must run with the same output and
//! per-layer byte sums on the plan executor and the Rust kernels (in process), and for a sample
//! on the emitted C on the host; one it refuses must say why. The default tier takes
//! `FRONTNET_PLAN_MUTANTS` mutants per plan (24 unless set), spread over every number;
//! `scripts/test-full.sh` takes every number.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::process::Command;

use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::DType;
use frontnet_ir::plan::{DeployPlan, from_plan_json, to_plan_json};
use frontnet_ir::plan_valid::validate;
use frontnet_runtime_host::executor::execute;
use frontnet_runtime_host::{Activation, Values};
use frontnet_tests::random_layers::Lcg;
use frontnet_tests::rust_kernels::{self, RustRun};
use frontnet_tests::*;
use serde_json::Value;

/// One place of a number: a JSON pointer, or element `index` of a preload's byte image.
#[derive(Clone, Debug)]
enum Place {
    Number(String),
    Constant { preload: usize, index: usize },
}

/// Every number of the plan (the embedded target only by its `cores`: nothing else of it is
/// read after planning) and the first values of every preload.
fn places(v: &Value) -> Vec<Place> {
    fn walk(v: &Value, at: String, out: &mut Vec<Place>) {
        match v {
            Value::Number(_) => out.push(Place::Number(at)),
            Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| walk(x, format!("{at}/{i}"), out)),
            Value::Object(o) => {
                for (k, x) in o {
                    if at.is_empty() && k == "target_file" {
                        out.push(Place::Number("/target_file/parameters/cores/value".into()));
                        continue;
                    }
                    walk(x, format!("{at}/{k}"), out);
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(v, String::new(), &mut out);
    for (p, pre) in v["preloads"].as_array().unwrap().iter().enumerate() {
        let count = pre["bytes"].as_str().unwrap().len() / 2 / pre["elem_bytes"].as_u64().unwrap() as usize;
        out.extend((0..count.min(3)).map(|index| Place::Constant { preload: p, index }));
    }
    out
}

/// Edge values for a number that was `x`.
fn edges(x: i64) -> [i64; 10] {
    [0, 1, x + 1, x - 1, x.saturating_mul(2), x / 2, 255, 65_536, i64::from(i32::MAX), i64::from(u32::MAX)]
}

fn mutate(v: &mut Value, place: &Place, choice: usize) {
    match place {
        Place::Number(at) => {
            let n = v.pointer_mut(at).unwrap();
            let x = n.as_i64().unwrap_or_else(|| n.as_f64().unwrap_or(0.0) as i64);
            *n = Value::from(edges(x)[choice % 10]);
        }
        Place::Constant { preload, index } => {
            let pre = &mut v["preloads"][*preload];
            let width = pre["elem_bytes"].as_u64().unwrap() as usize;
            let mut bytes: Vec<u8> = (0..pre["bytes"].as_str().unwrap().len() / 2)
                .map(|i| u8::from_str_radix(&pre["bytes"].as_str().unwrap()[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            let at = index * width;
            let old = {
                let mut b = [0u8; 8];
                b[..width].copy_from_slice(&bytes[at..at + width]);
                i64::from_le_bytes(b)
            };
            let new = [0, -1, i64::from(i32::MAX), i64::from(i32::MIN), old.saturating_mul(2), 127, -128, 1 << 20]
                [choice % 8];
            bytes[at..at + width].copy_from_slice(&new.to_le_bytes()[..width]);
            pre["bytes"] = Value::from(bytes.iter().map(|b| format!("{b:02x}")).collect::<String>());
        }
    }
}

/// The output and per-layer byte sums of the plan executor and the Rust kernels on `frame`;
/// `Err` when they disagree or either refuses a plan the validator accepted.
fn agree(plan: &DeployPlan, frame: &[u8]) -> Result<RustRun, String> {
    let x = Activation {
        dtype: DType::U8,
        shape: plan.io.input_shape.iter().map(|&d| d as usize).collect(),
        values: Values::Int(frame.iter().map(|&b| i64::from(b)).collect()),
    };
    let trace = execute(plan, &x).map_err(|e| format!("the plan executor refused a validated plan: {e}"))?;
    let Values::Int(expected) = &trace.output.values else { return Err("a float output".into()) };
    let ran = rust_kernels::run(plan, frame)?;
    if &ran.output != expected {
        return Err(format!("Rust kernels output {:?} != the plan executor's {expected:?}", ran.output));
    }
    rust_kernels::check_layers(&ran, &trace)?;
    Ok(ran)
}

/// The emitted C's output on the host for `frame`.
fn c_output(plan: &DeployPlan, frame: &[u8], name: &str) -> Result<Value, String> {
    let dir = scratch("mutants", name);
    frontnet_compiler::emit::write_folder(&frontnet_backends::c::CBackend::default(), plan, &dir)
        .map_err(|e| format!("emit: {e}"))?;
    let build = cbuild::host(&dir, Some("-O1 -std=c99 -Wall -Wextra -Werror"))?;
    std::fs::write(dir.join("input.bin"), frame).unwrap();
    let out = Command::new(build.join("network_host")).arg(dir.join("input.bin")).output().unwrap();
    if !out.status.success() {
        return Err(format!("the emitted C failed: {}", String::from_utf8_lossy(&out.stderr)));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let json = &text[text.find('{').unwrap_or(0)..text.rfind('}').map_or(0, |e| e + 1)];
    let _ = std::fs::remove_dir_all(&dir);
    serde_json::from_str(json).map_err(|e| format!("the emitted C printed no JSON ({e})"))
}

/// Mutants of one shipped model's plan under `policy`; panics with the broken promises.
fn mutants_of(model: &str, policy: Policy) {
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let graph = load(&project_root().join(format!("examples/frontnet-{model}/model.json")), &Default::default());
    let plan = build_plan(&graph, &target, &PlanOptions { policy, ..Default::default() }).unwrap();
    let base: Value = serde_json::from_str(&to_plan_json(&plan)).unwrap();
    let frame: Vec<u8> = Lcg(7).vec(plan.io.input_bytes as usize, 0, 255).into_iter().map(|v| v as u8).collect();
    let original = agree(&plan, &frame).unwrap().output;
    let all = places(&base);
    let per_plan: Option<usize> = match std::env::var("FRONTNET_PLAN_MUTANTS").as_deref() {
        Ok("all") => None,
        Ok(n) => Some(n.parse().expect("FRONTNET_PLAN_MUTANTS: a count or 'all'")),
        Err(_) => Some(24),
    };
    // Spread the sample over the plan: a stride through the places, a different edge each time.
    let picks: Vec<(usize, usize)> = match per_plan {
        None => (0..all.len()).map(|i| (i, i)).collect(),
        Some(n) => (0..n).map(|m| ((m * all.len()) / n.max(1) + m % 7, m)).collect(),
    };
    let (mut refused, mut accepted, mut through_c, mut changed) = (0, 0, 0, 0);
    let mut broken = Vec::new();
    for (k, (i, choice)) in picks.into_iter().enumerate() {
        let place = &all[i % all.len()];
        let mut v = base.clone();
        mutate(&mut v, place, choice);
        let parsed = from_plan_json(&serde_json::to_string(&v).unwrap());
        let Ok(mutant) = parsed else {
            refused += 1;
            continue;
        };
        if let Err(e) = validate(&mutant) {
            assert!(!e.0.is_empty(), "{place:?}: refused without a word");
            refused += 1;
            continue;
        }
        accepted += 1;
        let result = agree(&mutant, &frame).and_then(|ran| {
            // The emitted C for every fourth accepted mutant: its output and layer checksums.
            if accepted % 4 == 1 {
                through_c += 1;
                let c = c_output(&mutant, &frame, &format!("{model}-{policy:?}-{k}"))?;
                if c["output_int"] != serde_json::json!(ran.output) {
                    return Err(format!("the emitted C output {} != the executor's {:?}", c["output_int"], ran.output));
                }
                let sums: Vec<u64> = c["layers"]
                    .as_array()
                    .map_or(Vec::new(), |l| l.iter().filter_map(|x| x["byte_sum"].as_u64()).collect());
                if sums != ran.byte_sums.iter().map(|&s| u64::from(s)).collect::<Vec<_>>() {
                    return Err(format!("the emitted C's layer byte sums {sums:?} != {:?}", ran.byte_sums));
                }
            }
            Ok(ran.output)
        });
        match result {
            Ok(ints) => changed += usize::from(ints != original),
            Err(e) => broken.push(format!("{place:?} edge {choice}: {e}")),
        }
    }
    eprintln!(
        "{model} {policy:?}: {refused} mutants refused, {accepted} accepted ({changed} with another output, {through_c} through the C)"
    );
    assert!(broken.is_empty(), "validated plans that do not run the same everywhere:\n{}", broken.join("\n"));
}

test_per_case! { |(m, p)| mutants_of(m, p);
    mutants_160x32_default: ("160x32", Policy::Default),
    mutants_160x32_dory: ("160x32", Policy::Dory),
    mutants_160x16_default: ("160x16", Policy::Default),
    mutants_160x16_dory: ("160x16", Policy::Dory),
    mutants_80x32_default: ("80x32", Policy::Default),
    mutants_80x32_dory: ("80x32", Policy::Dory),
}

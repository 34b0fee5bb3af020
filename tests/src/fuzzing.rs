//! What the fuzz targets in `fuzz/` and the stable corpus and mutation tests check on one input:
//! the loaders never panic, and whatever loads keeps validation's promises — a model that loads
//! is a valid graph that round-trips through model.json and runs on the golden interpreter; a
//! model that plans gives a plan the plan validator accepts, that round-trips through plan.json,
//! and that the plan executor runs to the golden interpreter's result; a plan file that loads
//! runs on the executor; an input that loads has the model input's shape and range.
//!
//! A broken promise is an `Err` naming it; a panic is left to propagate (libFuzzer and the tests
//! report it).

use frontnet_compiler::front::onnx::{OnnxOptions, import_onnx};
use frontnet_compiler::tiler::{PlanOptions, build_plan};
use frontnet_ir::plan::{DeployPlan, from_plan_json, to_plan_json};
use frontnet_ir::{DType, Graph, Tensor};
use frontnet_runtime_host::executor::execute;
use frontnet_runtime_host::input::parse_input;
use frontnet_runtime_host::{Activation, Values, run};

use crate::random_layers::Lcg;

/// The formats the fuzz targets read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Onnx,
    ModelJson,
    PlanJson,
    /// An input file, its format chosen by the first byte (PGM, DORY text, `.npy`, raw).
    Input,
    /// A recording for `replay`: MCAP with image messages.
    Mcap,
    /// A compressed camera frame: PNG (by its signature) or JPEG.
    Image,
    /// A UART capture of the AI-deck application for `uart-decode`.
    Uart,
    /// A recording replayed end to end (16×12 frames through a small deployed network), its
    /// output read back with the mcap crate.
    Replay,
}

impl Format {
    pub const ALL: [Format; 8] = [
        Format::Onnx,
        Format::ModelJson,
        Format::PlanJson,
        Format::Input,
        Format::Mcap,
        Format::Image,
        Format::Uart,
        Format::Replay,
    ];

    /// The folder name of its corpus and the name of its fuzz target.
    pub fn name(self) -> &'static str {
        match self {
            Format::Onnx => "onnx",
            Format::ModelJson => "model_json",
            Format::PlanJson => "plan_json",
            Format::Input => "input",
            Format::Mcap => "mcap",
            Format::Image => "image",
            Format::Uart => "uart",
            Format::Replay => "replay",
        }
    }
}

/// Work above this many multiply-accumulates is not executed (a valid graph may be large; the
/// fuzzer looks for wrong answers and panics, not for slow ones).
const MAX_EXECUTED_MACS: u64 = 2_000_000;
/// Nor are tensors above this many elements materialised as inputs.
const MAX_EXECUTED_ELEMENTS: usize = 1 << 20;

/// Checks one input of `format`; `Err` names the promise that does not hold.
pub fn exercise(format: Format, bytes: &[u8]) -> Result<(), String> {
    match format {
        Format::Onnx => match import_onnx(bytes, "fuzz", &OnnxOptions::default()) {
            Ok(mut graph) => {
                if frontnet_compiler::passes::run(&mut graph, frontnet_compiler::passes::AFTER_IMPORT).is_ok() {
                    exercise_graph(&graph)?;
                }
                Ok(())
            }
            Err(_) => Ok(()),
        },
        Format::ModelJson => match std::str::from_utf8(bytes).map(frontnet_ir::json::from_json) {
            Ok(Ok(graph)) => exercise_graph(&graph),
            _ => Ok(()),
        },
        // A plan file loads when it parses and validates (as `load_model_or_plan` reads it).
        Format::PlanJson => match std::str::from_utf8(bytes).map(from_plan_json) {
            Ok(Ok(plan)) if frontnet_ir::plan_valid::validate(&plan).is_ok() => exercise_plan(&plan, None),
            _ => Ok(()),
        },
        Format::Input => exercise_input(bytes),
        Format::Mcap => exercise_recording(bytes),
        Format::Image => exercise_image(bytes),
        Format::Uart => exercise_uart(bytes),
        Format::Replay => exercise_replay(bytes),
    }
}

/// The plan every replayed recording runs: a 16×12 grey frame through a requantized linear
/// layer of 4 outputs (a pose's worth), planned once.
fn replay_plan() -> Result<&'static DeployPlan, String> {
    use crate::random_graphs::{Spec, Step};
    static PLAN: std::sync::OnceLock<Result<DeployPlan, String>> = std::sync::OnceLock::new();
    PLAN.get_or_init(|| {
        let spec = Spec { input: [12, 16, 1], steps: vec![Step::Linear { outs: 4, requant: true }], seed: 16 };
        let graph = spec.graph().ok_or("the replay network is not valid")?;
        let target = frontnet_compiler::target::builtin("gap8").map_err(|e| e.to_string())?;
        build_plan(&graph, &target, &PlanOptions::default()).map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// A recording that replays gives an output the mcap crate reads, with one input frame (that
/// decodes), pose and result per replayed frame and the counts in its metadata; one that does
/// not leaves no output behind. Recordings of odd length are written in protobuf, the others in
/// JSON.
fn exercise_replay(bytes: &[u8]) -> Result<(), String> {
    use frontnet_compiler::front::Loaded;
    use frontnet_compiler::replay::{ReplayOptions, replay};
    static CASE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let plan = replay_plan()?;
    let k = CASE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("frontnet-fuzz-replay-{}-{k}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let (recording, out) = (dir.join("in.mcap"), dir.join("out.mcap"));
    std::fs::write(&recording, bytes).map_err(|e| e.to_string())?;
    use frontnet_compiler::replay::write::Encoding;
    let encoding = if bytes.len() % 2 == 1 { Encoding::Protobuf } else { Encoding::Json };
    let opts = ReplayOptions { skip_bad: true, frame_id: "drone".into(), threads: 1, encoding, ..Default::default() };
    let target = frontnet_compiler::target::builtin("gap8").map_err(|e| e.to_string())?;
    let result = replay(Loaded::Plan(Box::new(plan.clone())), &recording, &out, &opts, &target);
    let checked = match result {
        Err(_) if out.exists() => Err("a failed replay left an output".to_string()),
        Err(_) => Ok(()),
        Ok(summary) => read_back(&out, summary.frames, summary.skipped),
    };
    let _ = std::fs::remove_dir_all(&dir);
    checked
}

/// The replay's output as the mcap crate reads it: `frames` messages on each per-frame topic,
/// every result JSON, and the counts in the metadata.
fn read_back(out: &std::path::Path, frames: usize, skipped: usize) -> Result<(), String> {
    let bytes = std::fs::read(out).map_err(|e| format!("the output cannot be read: {e}"))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| format!("the output is not MCAP: {e}"))?;
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for m in stream {
        let m = m.map_err(|e| format!("the output does not read back: {e}"))?;
        if m.channel.topic == "/frontnet/output" {
            serde_json::from_slice::<serde_json::Value>(&m.data).map_err(|e| format!("a result is not JSON: {e}"))?;
        }
        if m.channel.topic == "/frontnet/input" {
            let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
            frontnet_compiler::replay::decode::decode(schema, &m.channel.message_encoding, &m.data)
                .map_err(|e| format!("an input frame does not decode: {e}"))?;
        }
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    for topic in ["/frontnet/input", "/frontnet/pose", "/frontnet/output"] {
        if counts.get(topic).copied().unwrap_or(0) != frames {
            return Err(format!("{frames} frames replayed, {topic} holds {:?}", counts.get(topic)));
        }
    }
    let metadata = mcap::read::LinearReader::new(&bytes)
        .map_err(|e| e.to_string())?
        .filter_map(|r| match r {
            Ok(mcap::records::Record::Metadata(m)) => Some(m),
            _ => None,
        })
        .find(|m| m.name == "frontnet")
        .ok_or("no frontnet metadata")?;
    let said = |key: &str| metadata.metadata.get(key).cloned();
    if said("frames") != Some(frames.to_string()) || said("skipped") != Some(skipped.to_string()) {
        return Err(format!("the metadata says {:?} frames, {:?} skipped", said("frames"), said("skipped")));
    }
    Ok(())
}

/// A frame that decodes holds width × height pixels, no more than a frame may have.
fn exercise_image(bytes: &[u8]) -> Result<(), String> {
    use frontnet_compiler::replay::decode::{IMAGE_PIXEL_LIMIT, compressed_to_grey};
    let format = if bytes.starts_with(b"\x89PNG") { "png" } else { "jpeg" };
    let Ok(img) = compressed_to_grey(format, bytes) else { return Ok(()) };
    let pixels = u64::from(img.width) * u64::from(img.height);
    if img.pixels.len() as u64 != pixels || pixels > IMAGE_PIXEL_LIMIT {
        return Err(format!("a {}x{} {format} decoded to {} pixels", img.width, img.height, img.pixels.len()));
    }
    Ok(())
}

/// Every decoded pose is a whole message where the stream has one: its header at its offset, no
/// header inside its body, inside the stream, after the one before it.
fn exercise_uart(bytes: &[u8]) -> Result<(), String> {
    let d = frontnet_compiler::uart::decode(bytes);
    let mut end = 0;
    for p in &d.poses {
        let len = if p.version == 2 { 24 } else { 20 };
        let span = bytes.get(p.offset..p.offset + len).ok_or(format!("a pose at {} runs past the stream", p.offset))?;
        if p.offset < end || span[..3] != [0x90, 0x19, 0x08] {
            return Err(format!("a pose at {} is not a message of its own", p.offset));
        }
        if (4..len).any(|k| span[k..].starts_with(&[0x90, 0x19, 0x08]) && matches!(span.get(k + 3), Some(0x31 | 0x32)))
        {
            return Err(format!("the pose at {} is glued from two messages", p.offset));
        }
        end = p.offset + len;
    }
    if d.skipped_bytes > bytes.len() {
        return Err("more bytes skipped than the stream holds".into());
    }
    Ok(())
}

/// A recording that reads: every decoded frame holds width × height pixels, and fitting it to
/// the AI-deck's input keeps that promise (or says why not).
fn exercise_recording(bytes: &[u8]) -> Result<(), String> {
    use frontnet_compiler::replay::frames::{Fit, mcap_frames};
    let Ok(frames) = mcap_frames(std::path::Path::new("fuzz.mcap"), bytes, None) else { return Ok(()) };
    for f in frames {
        let Ok(img) = f.image else { continue };
        if img.pixels.len() as u64 != u64::from(img.width) * u64::from(img.height) {
            return Err(format!("a {}x{} frame decoded to {} pixels", img.width, img.height, img.pixels.len()));
        }
        if let Ok(fitted) = Fit::aideck(80, 48).and_then(|fit| fit.apply(&img))
            && fitted.pixels.len() as u64 != u64::from(fitted.width) * u64::from(fitted.height)
        {
            return Err("a fitted frame does not hold its pixels".into());
        }
    }
    Ok(())
}

/// A loaded model: valid, round-trips, runs, and plans to something the executor agrees with.
fn exercise_graph(graph: &Graph) -> Result<(), String> {
    frontnet_ir::validate::validate(graph).map_err(|e| format!("a loaded model fails validation: {e}"))?;
    let text = frontnet_ir::json::to_json(graph).map_err(|e| format!("a loaded model cannot be written: {e}"))?;
    let again = frontnet_ir::json::from_json(&text).map_err(|e| format!("a written model.json does not load: {e}"))?;
    if frontnet_ir::json::to_json(&again).ok().as_deref() != Some(text.as_str()) {
        return Err("model.json does not round-trip".into());
    }
    let Ok(totals) = frontnet_ir::counts::model_totals(graph) else { return Ok(()) };
    let [input] = graph.inputs.as_slice() else { return Ok(()) };
    let tensor = graph.tensor(input).map_err(|e| e.to_string())?;
    if totals.macs > MAX_EXECUTED_MACS || tensor.elements() > MAX_EXECUTED_ELEMENTS {
        return Ok(());
    }
    let x = frame_for(tensor.dtype, tensor.shape.clone());
    // The interpreter may refuse (an int32 overflow, say) but must not panic.
    let golden = run(graph, std::slice::from_ref(&x)).ok();
    if !graph.is_integer() {
        return Ok(());
    }
    let target = frontnet_compiler::target::builtin("gap8").map_err(|e| e.to_string())?;
    for l1_budget in [None, Some(8_000)] {
        let Ok(plan) = build_plan(graph, &target, &PlanOptions { l1_budget, ..Default::default() }) else { continue };
        frontnet_ir::plan_valid::validate(&plan).map_err(|e| format!("the tiler's plan fails validation: {e}"))?;
        let expected = golden.as_ref().and_then(|t| t.output_int.as_ref()).map(|o| &o.values);
        exercise_plan(&plan, expected)?;
    }
    Ok(())
}

/// A plan that loads: round-trips and runs; with `expected`, to that output.
fn exercise_plan(plan: &DeployPlan, expected: Option<&Values>) -> Result<(), String> {
    let text = to_plan_json(plan);
    let again = from_plan_json(&text).map_err(|e| format!("a written plan.json does not load: {e}"))?;
    if to_plan_json(&again) != text {
        return Err("plan.json does not round-trip".into());
    }
    let shape: Vec<usize> = plan.io.input_shape.iter().map(|&d| d as usize).collect();
    let macs: u64 = plan.layers.iter().map(|l| l.macs).sum();
    if macs > MAX_EXECUTED_MACS || shape.iter().product::<usize>() > MAX_EXECUTED_ELEMENTS {
        return Ok(());
    }
    match execute(plan, &frame_for(plan.io.input_dtype, shape)) {
        Ok(trace) => match expected {
            Some(v) if &trace.output.values != v => {
                Err("the plan executor disagrees with the golden interpreter".into())
            }
            _ => Ok(()),
        },
        // Arithmetic on the constants' values, which the validator does not re-derive (an int32
        // accumulator overflowing, a 32-bit requantization chosen for constants edited since):
        // refused by the executor, never a wrong answer. Anything else is a promise the plan
        // validator made and the executor found broken.
        Err(e) if ["overflows", "requantizes in 32 bits"].iter().any(|m| e.to_string().contains(m)) => Ok(()),
        Err(e) => Err(format!("a validated plan does not execute: {e}")),
    }
}

/// An input file read for a few model inputs: what loads has the input's shape and range.
fn exercise_input(bytes: &[u8]) -> Result<(), String> {
    let ext = match bytes.first() {
        Some(b'P') => "pgm",
        Some(0x93) => "npy",
        Some(b'#' | b'0'..=b'9' | b'-' | b' ') => "txt",
        _ => "bin",
    };
    let inputs = [
        Tensor::activation("x", DType::U8, vec![96, 160, 1]),
        Tensor::activation("x", DType::U8, vec![3, 4, 2]),
        Tensor::activation("x", DType::I8, vec![6]),
        Tensor::activation("x", DType::F32, vec![2, 2, 3]),
    ];
    for tensor in &inputs {
        let Ok(a) = parse_input(bytes, ext, "fuzz", tensor) else { continue };
        let len = match &a.values {
            Values::Int(v) => {
                let (lo, hi) = tensor.dtype.int_range().unwrap_or((i64::MIN, i64::MAX));
                if v.iter().any(|&x| x < lo || x > hi) {
                    return Err(format!("an input value lies outside {}", tensor.dtype));
                }
                v.len()
            }
            Values::Float(v) => v.len(),
        };
        if a.shape != tensor.shape || len != tensor.elements() || a.dtype != tensor.dtype {
            return Err(format!("an input loaded as {:?} ({len} values) for {:?}", a.shape, tensor.shape));
        }
    }
    Ok(())
}

/// A deterministic frame of `shape` in the range of `dtype`.
fn frame_for(dtype: DType, shape: Vec<usize>) -> Activation {
    let n = shape.iter().product();
    let values = match dtype.int_range() {
        Some((lo, hi)) => Values::Int(Lcg(7).vec(n, lo.max(-1000), hi.min(1000))),
        None => Values::Float(Lcg(7).vec(n, -100, 100).iter().map(|&v| v as f32 / 50.0).collect()),
    };
    Activation { dtype, shape, values }
}

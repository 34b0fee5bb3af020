//! `frontnet-compile run`: one inference on the golden interpreter, printed for people or as
//! the JSON contract `{"model", "output_int", "output", "layers": [{"name", "shape", "byte_sum"}]}`.

use std::fmt::Write;
use std::path::Path;

use frontnet_ir::Graph;
use frontnet_ir::plan::DeployPlan;
use frontnet_runtime_host::dump::dory_txt;
use frontnet_runtime_host::input::load_input;
use frontnet_runtime_host::{Trace, run};
use serde::Serialize;

use crate::error::{CompileError, Result};

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LayerSummary {
    pub name: String,
    pub shape: Vec<usize>,
    pub byte_sum: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    pub model: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub output_int: Option<Vec<i64>>,
    /// Every output's values, in order.
    pub output: Vec<f64>,
    /// Each output by name, when the model has several (or a slice of its output).
    #[serde(skip_serializing_if = "Vec::is_empty", serialize_with = "named_map")]
    pub outputs: Vec<(String, Vec<f64>)>,
    pub layers: Vec<LayerSummary>,
}

/// Named outputs as a JSON object in the model's order.
fn named_map<S: serde::Serializer>(outputs: &[(String, Vec<f64>)], s: S) -> std::result::Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut map = s.serialize_map(Some(outputs.len()))?;
    for (name, values) in outputs {
        map.serialize_entry(name, values)?;
    }
    map.end()
}

/// The outputs by name, if the model reports them so.
fn named(names: &[String], values: &[frontnet_runtime_host::Activation], always: bool) -> Vec<(String, Vec<f64>)> {
    if names.len() < 2 && !always {
        return Vec::new();
    }
    names.iter().cloned().zip(values.iter().map(|a| a.to_f64())).collect()
}

/// Runs the graph on the input file.
pub fn run_file(graph: &Graph, input: &Path) -> Result<Trace> {
    let name = graph.inputs.first().ok_or_else(|| CompileError::file(input.display(), "the model has no input"))?;
    let value = load_input(input, graph.tensor(name)?)?;
    Ok(run(graph, &[value])?)
}

/// Layers as DORY numbers them: compute nodes up to the integer output (views and host-side
/// float post-processing excluded for integer graphs). A requantization that only a pooling or
/// linear layer feeds is part of that layer, as in DORY (its "Pooling"/"FullyConnected" with the
/// following ReLU), and so is an add's second stage: the numbered value is the requantized one.
/// After a conv (which closes with its own requantization) a requantization is a layer.
pub fn numbered_layers(graph: &Graph, trace: &Trace) -> Vec<(String, frontnet_runtime_host::Activation)> {
    let int_out = graph.integer_output().map(str::to_string);
    let consumers = graph.consumers();
    let layers: Vec<_> = trace.compute_layers().collect();
    let folded_into_next = |k: usize| -> bool {
        let (l, Some(next)) = (layers[k], layers.get(k + 1)) else { return false };
        next.op == "QRequant"
            && matches!(l.op, "MaxPool" | "QAvgPool" | "QLinear" | "QAdd")
            && graph.nodes.iter().any(|n| n.name == next.node && n.inputs.first() == Some(&l.output))
            && consumers.get(l.output.as_str()).is_some_and(|c| c.len() == 1)
            && !graph.outputs.contains(&l.output)
    };
    let mut out = Vec::new();
    for (k, l) in layers.iter().enumerate() {
        if graph.is_integer() && matches!(l.op, "Dequantize" | "Sigmoid" | "Softmax" | "LogSoftmax") {
            continue;
        }
        if graph.is_integer() && int_out.as_deref() == Some(l.output.as_str()) {
            out.push((l.node.clone(), l.value.clone()));
            break;
        }
        if !folded_into_next(k) {
            out.push((l.node.clone(), l.value.clone()));
        }
    }
    out
}

pub fn summarize(graph: &Graph, trace: &Trace) -> RunSummary {
    RunSummary {
        model: graph.name.clone(),
        output_int: trace.output_int.as_ref().and_then(|a| a.as_int().map(<[i64]>::to_vec)),
        output: trace.outputs.iter().flat_map(|a| a.to_f64()).collect(),
        outputs: named(
            &graph.outputs,
            &trace.outputs,
            graph.nodes.iter().any(|n| matches!(n.op, frontnet_ir::Op::Slice { .. })),
        ),
        layers: numbered_layers(graph, trace)
            .into_iter()
            .map(|(name, v)| LayerSummary { byte_sum: v.byte_sum(), shape: v.shape.clone(), name })
            .collect(),
    }
}

/// Writes `out_layer{i}.txt` (DORY golden format) for every numbered layer, and `input.txt`.
pub fn dump(
    graph: &Graph,
    trace: &Trace,
    input_value: Option<&frontnet_runtime_host::Activation>,
    dir: &Path,
    inputs: &[&Path],
) -> Result<Vec<String>> {
    let mut files = Vec::new();
    if let Some(v) = input_value {
        files.push(("input.txt".to_string(), dory_txt("input", v)));
    }
    for (i, (name, v)) in numbered_layers(graph, trace).iter().enumerate() {
        files.push((format!("out_layer{i}.txt"), dory_txt(name, v)));
    }
    write_files(dir, files, inputs)
}

/// Writes `(file name, text)` pairs into `dir` (created if needed); the names written. No file
/// is written over one of `inputs` (`--dump-dir .` beside an `input.txt`) or a non-regular file.
fn write_files(dir: &Path, files: Vec<(String, String)>, inputs: &[&Path]) -> Result<Vec<String>> {
    for (file, _) in &files {
        crate::output::check_file_output(&dir.join(file), inputs)?;
    }
    std::fs::create_dir_all(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot create: {e}")))?;
    let mut written = Vec::new();
    for (file, text) in files {
        crate::output::write_file(&dir.join(&file), text.as_bytes(), inputs)?;
        written.push(file);
    }
    Ok(written)
}

pub fn render_text(s: &RunSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "model {}", s.model);
    let _ = writeln!(out, "{:<4} {:<32} {:<14} {:>10}", "#", "layer", "shape", "byte_sum");
    for (i, l) in s.layers.iter().enumerate() {
        let shape: Vec<String> = l.shape.iter().map(usize::to_string).collect();
        let _ = writeln!(out, "{:<4} {:<32} {:<14} {:>10}", i, l.name, shape.join("x"), l.byte_sum);
    }
    if let Some(ints) = &s.output_int {
        let _ = writeln!(out, "output_int  {ints:?}");
    }
    let floats: Vec<String> = s.output.iter().map(|v| format!("{v:.6}")).collect();
    let _ = writeln!(out, "output      [{}]", floats.join(", "));
    for (name, values) in &s.outputs {
        let floats: Vec<String> = values.iter().map(|v| format!("{v:.6}")).collect();
        let _ = writeln!(out, "  {name} = [{}]", floats.join(", "));
    }
    let dequantized = s.output_int.as_ref().is_none_or(|ints| ints.iter().zip(&s.output).any(|(&i, &f)| i as f64 != f));
    if s.output.len() == 4 && dequantized {
        let p = &s.output;
        let _ =
            writeln!(out, "pose        x = {:.4} m, y = {:.4} m, z = {:.4} m, phi = {:.4} rad", p[0], p[1], p[2], p[3]);
    }
    out
}

/// The result of running a DeployPlan on the plan executor, in the same shape as a golden run.
pub struct PlannedRun {
    pub plan: frontnet_ir::plan::DeployPlan,
    pub trace: frontnet_runtime_host::executor::PlanTrace,
    /// The float outputs after host-side dequantization and post-processing.
    pub outputs: Vec<frontnet_runtime_host::Activation>,
}

/// The host side of a plan's output — its dequantization and float post-processing — as a
/// graph whose input is the integer output, so that the golden interpreter's arithmetic runs it.
fn host_tail(plan: &DeployPlan) -> Option<Graph> {
    use frontnet_ir::{DType, Node, Op, Tensor, plan::PostOp};
    let io = &plan.io;
    // Heads of an integer output split it as they are (the golden values' floats).
    let unit = frontnet_ir::plan::Dequantize { scale: vec![1.0], offset: vec![0.0] };
    let d = match &io.dequantize {
        Some(d) => d,
        None if !io.heads.is_empty() => &unit,
        None => return None,
    };
    let shape: Vec<usize> = io.output_shape.iter().map(|&v| v as usize).collect();
    let mut tail = Graph { name: format!("{}-host", plan.model), ..Default::default() };
    tail.add_tensor(Tensor::activation(&io.output_name, io.output_dtype, shape.clone()));
    tail.inputs.push(io.output_name.clone());
    let mut at = io.output_name.clone();
    let steps = std::iter::once(Op::Dequantize { scale: d.scale.clone(), offset: d.offset.clone() }).chain(
        io.post.iter().map(|p| match p {
            PostOp::Sigmoid => Op::Sigmoid,
            PostOp::Softmax => Op::Softmax,
            PostOp::LogSoftmax => Op::LogSoftmax,
        }),
    );
    for (i, op) in steps.enumerate() {
        let out = format!("{}.host{i}", io.output_name);
        tail.add_tensor(Tensor::activation(&out, DType::F32, shape.clone()));
        tail.nodes.push(Node { name: format!("host{i}"), op, inputs: vec![at.clone()], outputs: vec![out.clone()] });
        at = out;
    }
    if io.heads.is_empty() {
        tail.outputs.push(at.clone());
    }
    // Each head: its run of the dequantized vector, then its own steps.
    for (h, head) in io.heads.iter().enumerate() {
        let mut from = at.clone();
        let slice = Op::Slice { start: head.start as usize, len: head.count as usize };
        let posts = head.post.iter().map(|p| match p {
            PostOp::Sigmoid => Op::Sigmoid,
            PostOp::Softmax => Op::Softmax,
            PostOp::LogSoftmax => Op::LogSoftmax,
        });
        for (i, op) in std::iter::once(slice).chain(posts).enumerate() {
            let out = format!("{}.head{h}.{i}", io.output_name);
            tail.add_tensor(Tensor::activation(&out, DType::F32, vec![head.count as usize]));
            let name = format!("head{h}.{i}");
            tail.nodes.push(Node { name, op, inputs: vec![from.clone()], outputs: vec![out.clone()] });
            from = out;
        }
        tail.outputs.push(from);
    }
    Some(tail)
}

/// Plans `graph` for `target` (the compile driver, the C backend sizing the code as `sizing`
/// says) and runs the plan on the executor.
pub fn run_planned(
    graph: &Graph,
    input: &Path,
    target: &crate::target::Target,
    opts: &crate::tiler::PlanOptions,
    sizing: crate::compile::CodeSizing,
) -> Result<PlannedRun> {
    let backend = frontnet_backends::c::CBackend::default();
    let plan = crate::compile::compile(graph, target, opts, Some(&backend), sizing)?;
    run_plan(plan, input)
}

/// Runs a plan on the executor: the input file read as the plan's input tensor, the integer
/// output dequantized and post-processed as the plan says.
pub fn run_plan(plan: DeployPlan, input: &Path) -> Result<PlannedRun> {
    let io = &plan.io;
    let x = frontnet_ir::Tensor::activation(
        &io.input_name,
        io.input_dtype,
        io.input_shape.iter().map(|&v| v as usize).collect(),
    );
    let value = load_input(input, &x)?;
    run_plan_on(plan, &value)
}

/// Runs a plan on the executor on an input value of the plan's input tensor.
pub fn run_plan_on(plan: DeployPlan, value: &frontnet_runtime_host::Activation) -> Result<PlannedRun> {
    let trace = frontnet_runtime_host::executor::execute(&plan, value)?;
    let outputs = match host_tail(&plan) {
        Some(tail) => run(&tail, std::slice::from_ref(&trace.output))?.outputs,
        None => vec![trace.output.clone()],
    };
    Ok(PlannedRun { plan, trace, outputs })
}

/// A plan's host side (dequantization, post-ops, named heads), built once to finish the
/// integer outputs of many frames as `run` finishes one.
pub struct HostSide {
    model: String,
    tail: Option<Graph>,
    heads: Vec<String>,
}

impl HostSide {
    pub fn new(plan: &DeployPlan) -> HostSide {
        HostSide {
            model: plan.model.clone(),
            tail: host_tail(plan),
            heads: plan.io.heads.iter().map(|h| h.name.clone()).collect(),
        }
    }

    /// `run`'s summary of a frame whose integer output and layer checksums are given.
    pub fn summary(&self, output: &frontnet_runtime_host::Activation, layers: Vec<LayerSummary>) -> Result<RunSummary> {
        let outputs = match &self.tail {
            Some(tail) => run(tail, std::slice::from_ref(output))?.outputs,
            None => vec![output.clone()],
        };
        Ok(RunSummary {
            model: self.model.clone(),
            output_int: output.as_int().map(<[i64]>::to_vec),
            output: outputs.iter().flat_map(|a| a.to_f64()).collect(),
            outputs: named(&self.heads, &outputs, !self.heads.is_empty()),
            layers,
        })
    }
}

pub fn summarize_planned(p: &PlannedRun) -> RunSummary {
    RunSummary {
        model: p.plan.model.clone(),
        output_int: p.trace.output.as_int().map(<[i64]>::to_vec),
        output: p.outputs.iter().flat_map(|a| a.to_f64()).collect(),
        outputs: {
            let names: Vec<String> = p.plan.io.heads.iter().map(|h| h.name.clone()).collect();
            named(&names, &p.outputs, !names.is_empty())
        },
        layers: p
            .trace
            .layers
            .iter()
            .map(|(name, v)| LayerSummary { name: name.clone(), shape: v.shape.clone(), byte_sum: v.byte_sum() })
            .collect(),
    }
}

/// Dumps a planned run's layers, numbered as the golden run numbers them (a fused conv's own
/// output never exists in memory, so its file is absent).
pub fn dump_planned(
    graph: &Graph,
    p: &PlannedRun,
    input: &frontnet_runtime_host::Activation,
    dir: &Path,
    inputs: &[&Path],
) -> Result<Vec<String>> {
    let golden = run(graph, std::slice::from_ref(input))?;
    let order: Vec<String> = numbered_layers(graph, &golden).into_iter().map(|(n, _)| n).collect();
    let mut files = vec![("input.txt".to_string(), dory_txt("input", input))];
    for (name, v) in &p.trace.layers {
        if let Some(i) = order.iter().position(|n| n == name) {
            files.push((format!("out_layer{i}.txt"), dory_txt(name, v)));
        }
    }
    write_files(dir, files, inputs)
}

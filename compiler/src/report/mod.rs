//! The per-layer report: shapes, MACs, parameters, activation and requantization bytes.
//!
//! `memory_bytes` is the Frontnet paper's "straightforward" footprint: the input, every conv
//! and linear weight and bias, every intermediate activation buffer and the output, one byte
//! per element. A conv's output that only feeds its own BatchNorm/ReLU epilogue is not a
//! buffer of its own (deployment fuses them), and float post-processing after `Dequantize`
//! runs on the host, so neither is counted.

pub mod csv;
pub mod html;
pub mod measured;
pub mod plan_summary;

use std::fmt::Write;

use frontnet_backends::Backend;
use frontnet_ir::Graph;
use frontnet_ir::counts::{model_totals, node_counts, unbuffered};
use frontnet_ir::plan::{DeployPlan, Engine, ModelTotals, Step, WeightsHome};
use serde::Serialize;

use crate::error::Result;
use crate::target::Target;
use crate::tiler::PlanOptions;

#[derive(Clone, Debug, Serialize)]
pub struct LayerRow {
    pub name: String,
    pub op: String,
    pub input_shape: Vec<usize>,
    pub output_shape: Vec<usize>,
    pub macs: u64,
    pub params: u64,
    /// Bytes of this node's output buffer as deployed (0 when fused into the next node).
    pub activation_bytes: u64,
    pub requant_bytes: u64,
    /// Where the layer lives and how it moves, for integer graphs (from the DeployPlan).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub deploy: Option<DeployRow>,
}

/// L2 bytes a layer needs while it runs, split as the Frontnet paper's memory figure.
#[derive(Clone, Debug, Serialize)]
pub struct L2Split {
    pub code: u64,
    pub weights: u64,
    pub weights_next: u64,
    pub input: u64,
    pub output: u64,
    pub total: u64,
}

/// Everything that occupies L2 while a layer runs, up to the highest byte in use then: what
/// memory.svg stacks. `total` is that highest byte (the code included); the largest over the
/// layers is the report's peak L2.
#[derive(Clone, Debug, Serialize)]
pub struct L2Resident {
    pub code: u64,
    /// This layer's weights (+ κ, λ, bias): resident, or copied in from L3 for it.
    pub weights: u64,
    /// The other layers' weights that stay in L2 for the whole run.
    pub weights_other: u64,
    /// The next layers' weights this layer's steps bring in from L3.
    pub weights_next: u64,
    /// Activations live during the layer (its inputs, its output and those kept for later).
    pub activations: u64,
    /// Bytes below the highest one in use that none of the above holds (between buffers; the
    /// staging of spilled activations).
    pub other: u64,
    pub total: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct DeployRow {
    /// The layer's place in the plan (0 runs first), the layers whose outputs it reads
    /// ("input": the network's input) and its output's element type.
    pub index: usize,
    pub inputs_from: Vec<String>,
    /// The element type of the layer's (first) input.
    pub input_dtype: String,
    pub output_dtype: String,
    /// How the layer turns its integer sums into its output, as the model has it (NEMO's
    /// integer form: `y = clamp((κ·acc + λ) >> d, min, max)` and its add and pool variants).
    pub quantization: Quantization,
    /// Bytes of every activation live while the layer runs: its inputs, its output and the
    /// ones kept for later layers (a residual branch's), wherever they are placed.
    pub live_activation_bytes: u64,
    pub tiles: u32,
    /// Output tile `[h, w, c]`.
    pub tile: [u32; 3],
    pub cores: u32,
    pub l1_bytes: u64,
    pub l2_bytes: L2Split,
    pub l2_resident: L2Resident,
    pub l3_bytes: u64,
    pub dma_in_bytes: u64,
    pub dma_out_bytes: u64,
    pub udma_bytes: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights_home: Option<&'static str>,
    /// Cluster cycles of the layer (the cost estimate), its time, throughput and energy.
    pub cycles: u64,
    pub latency_ms: f64,
    pub mac_per_cycle: f64,
    /// The layer's share of the frame's estimated cycles, %.
    pub frame_percent: f64,
    /// What limits the layer: the largest of its cores' computing ("compute"), their waits for
    /// the cluster DMA (L2 ↔ L1, "dma") and for the µDMA (L3, "l3") — the three cycle counts
    /// below, which add up to `cycles`.
    pub bound: &'static str,
    pub compute_cycles: u64,
    /// Cluster cycles the cores waited for the cluster DMA (L2 ↔ L1).
    pub dma_wait_cycles: u64,
    /// Cluster cycles the cores waited for the µDMA (L3).
    pub udma_wait_cycles: u64,
    pub energy_uj: f64,
}

/// A layer's integer requantization: `form` names the pre-activation (`kappa_lambda`: κ and λ
/// per output channel; `add`: `mul_a·a + mul_b·b`; `affine`: `mul·x + add`; `int32`: the
/// accumulator itself, not requantized; `none`: a max-pool, which keeps its input's values),
/// then the arithmetic shift `shift` (d) and the clip to `[min, max]`.
#[derive(Clone, Debug, Serialize)]
pub struct Quantization {
    pub form: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shift: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<i64>,
    /// `add`'s multipliers of its two inputs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mul_a: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mul_b: Option<i64>,
    /// `affine`'s multiplier and offset (the same for every channel).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mul: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub add: Option<i64>,
    /// A second requantization of the result (NEMO's residual add: two floors).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub then: Option<Box<Quantization>>,
}

impl Quantization {
    fn of(kernel: &frontnet_ir::plan::Kernel) -> Self {
        use frontnet_ir::plan::Kernel;
        let none = |form| Quantization {
            form,
            shift: None,
            min: None,
            max: None,
            mul_a: None,
            mul_b: None,
            mul: None,
            add: None,
            then: None,
        };
        let with = |form, r: &frontnet_ir::op::Requant| Quantization {
            shift: Some(r.shift),
            min: Some(r.min),
            max: Some(r.max),
            ..none(form)
        };
        let affine = |a: &frontnet_ir::plan::Affine| Quantization {
            mul: Some(a.mul),
            add: Some(a.add),
            ..with("affine", &a.requant)
        };
        match kernel {
            Kernel::Conv(c) => with("kappa_lambda", &c.requant),
            Kernel::AvgPool(a) => Quantization { mul: Some(a.mul), add: Some(a.add), ..with("affine", &a.requant) },
            Kernel::Add(a) => Quantization {
                mul_a: Some(a.mul_a),
                mul_b: Some(a.mul_b),
                then: a.then.as_ref().map(|t| Box::new(affine(t))),
                ..with("add", &a.requant)
            },
            Kernel::Requant(a) => affine(a),
            Kernel::Linear(l) => l.fused.as_ref().map_or_else(|| none("int32"), affine),
            Kernel::MaxPool(_) => none("none"),
        }
    }

    /// As the text table shows it: `>>d [min,max]`, the form first when it is not κ, λ.
    fn short(&self) -> String {
        let clip = match (self.shift, self.min, self.max) {
            (Some(d), Some(lo), Some(hi)) => format!(">>{d} [{lo},{hi}]"),
            _ => String::new(),
        };
        let own = match self.form {
            "kappa_lambda" => format!("κ,λ {clip}"),
            "int32" | "none" => self.form.to_string(),
            form => format!("{form} {clip}"),
        };
        match &self.then {
            Some(t) => format!("{own}, {}", t.short()),
            None => own,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Level {
    pub given: u64,
    pub used: u64,
}

pub use frontnet_ir::plan::{CodeBytes, CodeEstimate, ReserveSource};

#[derive(Clone, Debug, Serialize)]
pub struct DeployTotals {
    pub policy: String,
    pub peak_l2_bytes: u64,
    /// The largest of the layers' `live_activation_bytes`.
    pub peak_live_activation_bytes: u64,
    pub l3_traffic_bytes: u64,
    /// The L3-bound constants, which the C backend writes as a flash file (network_l3.bin).
    pub flash_bytes: u64,
    pub l1_tiles: u64,
    pub l1: Level,
    pub l2: Level,
    pub l3: Level,
    /// The L2 story, once: of the chip's `l2_physical_bytes`, the plan may fill
    /// `l2_plan_in_bytes` (less what the boot ROM keeps, `l2_boot_rom_bytes`; under --policy
    /// dory DORY's configured base), less `code_reserve_bytes` for the code, leaves `l2.given`
    /// for the plan's arrays (unless --l2-budget gave it), of which it uses `l2.used`;
    /// `peak_l2_bytes` is the arrays and the code reserve together.
    pub l2_physical_bytes: u64,
    pub l2_boot_rom_bytes: u64,
    pub l2_plan_in_bytes: u64,
    /// Whether --l2-budget gave `l2.given` (else it is `l2_plan_in_bytes - code_reserve_bytes`).
    pub l2_budget_given: bool,
    pub code_reserve_bytes: u64,
    /// Where the reservation came from: the target file, `--code-reserve`, the backend's
    /// estimate of its code, or the measured code.
    pub code_reserve_from: ReserveSource,
    /// What the code needs: the network's objects besides the arrays (estimated or measured)
    /// plus the rest of a firmware (the target's `app_runtime_bytes`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub code_needed_bytes: Option<u64>,
    /// The C backend's estimate of the network's objects besides the arrays, with its model's
    /// largest error (no compiler ran).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub code_estimate: Option<CodeEstimate>,
    /// The emitted C's sections on RV32, when --measure-code compiled it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub code_bytes: Option<CodeBytes>,
    /// The network's code besides the plan's arrays: those sections' (less the L2 array they
    /// hold) when measured, else the estimate's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub code_network_bytes: Option<u64>,
    pub cycles: u64,
    pub latency_ms: f64,
    pub fps: f64,
    pub power_mw: f64,
    pub energy_mj: f64,
    pub energy_fc_mj: f64,
    pub energy_cl_mj: f64,
    pub udma_wait_ms: f64,
    pub operating_point: crate::cost::operating_point::OperatingPoint,
}

#[derive(Clone, Debug, Serialize)]
pub struct Totals {
    /// The model's own totals (the plan's `totals`): MACs, parameters, memory, ...
    #[serde(flatten)]
    pub model: ModelTotals,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub deploy: Option<DeployTotals>,
}

/// The report JSON's `format` and `version` (a change of a key's meaning bumps the version).
pub const REPORT_FORMAT: &str = "frontnet-report";
pub const REPORT_VERSION: u32 = 1;

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub format: &'static str,
    pub version: u32,
    /// The tool and its version that made the report.
    pub tool: &'static str,
    pub model: String,
    pub target: String,
    /// Why the report has no deployment (a float model), and what to run instead.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// What a user should know of the deployment: that the cycles are estimates, layers whose
    /// weights stream from L3, layers far below the SIMD peak.
    pub notes: Vec<String>,
    pub totals: Totals,
    pub layers: Vec<LayerRow>,
    /// Measured cycles joined by layer name (`--measured FILE`), beside the estimate.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<measured::Measured>,
    /// The file the report was made from, as the command read it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_file: Option<ModelFile>,
}

/// A model (or plan) file by its path as given, size and SHA-256: which exact file a report,
/// a plan or an emitted folder came from.
#[derive(Clone, Debug, Serialize)]
pub struct ModelFile {
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
}

impl ModelFile {
    pub fn of(path: &str, bytes: &[u8]) -> ModelFile {
        ModelFile { path: path.to_string(), bytes: bytes.len() as u64, sha256: crate::sha256::sha256_hex(bytes) }
    }
}

const TOOL: &str = concat!("frontnet-compile ", env!("CARGO_PKG_VERSION"));

/// The note of a float model's report.
const FLOAT_NOTE: &str = "a float model: nothing is deployed for the GAP8 until it is quantized \
    (frontnet-compile quantize MODEL --calibrate IMAGES/ -o model.json, or --qat FILE); the \
    activation bytes below are its float32 ones, the memory total the integer network's";

/// Nodes whose output is not a buffer of its own: fused epilogues' producers, and everything
/// from `Dequantize` on.
/// The report with the built-in target of that name and the default plan options.
pub fn build(graph: &Graph, target: &str) -> Result<Report> {
    let t = crate::target::builtin(target)?;
    let op = crate::cost::operating_point::default_point(&t)?;
    build_with(graph, &t, &PlanOptions::default(), &op)
}

/// Whether the graph is an integer network the tiler deploys (else its report has no plan).
pub fn deployable(graph: &Graph) -> bool {
    graph.is_integer() || graph.inputs.iter().all(|i| graph.tensors.get(i).is_some_and(|t| !t.dtype.is_float()))
}

/// The report; integer graphs are planned for `target` (without measuring their code) and get
/// the deployment columns.
pub fn build_with(
    graph: &Graph,
    target: &Target,
    opts: &PlanOptions,
    op: &crate::cost::operating_point::OperatingPoint,
) -> Result<Report> {
    if deployable(graph) {
        let plan = crate::compile::compile(
            graph,
            target,
            opts,
            Some(&frontnet_backends::c::CBackend::default()),
            Default::default(),
        )?;
        return from_plan(&plan, op);
    }
    graph_report(graph, &target.name)
}

fn graph_report(graph: &Graph, target: &str) -> Result<Report> {
    let skip = unbuffered(graph);
    let mut layers = Vec::new();
    for idx in graph.topological_order()? {
        let node = &graph.nodes[idx];
        if node.op.is_view() {
            continue;
        }
        let counts = node_counts(graph, node)?;
        let x = graph.activation_inputs(node).next().map(|n| graph.tensor(n)).transpose()?;
        let out = graph.tensor(&node.outputs[0])?;
        layers.push(LayerRow {
            name: node.name.clone(),
            op: node.op.name().to_string(),
            input_shape: x.map(|t| t.shape.clone()).unwrap_or_default(),
            output_shape: out.shape.clone(),
            macs: counts.macs,
            params: counts.params,
            activation_bytes: if skip.contains(&idx) { 0 } else { out.size_bytes() as u64 },
            requant_bytes: counts.requant_bytes,
            deploy: None,
        });
    }
    Ok(Report {
        format: REPORT_FORMAT,
        version: REPORT_VERSION,
        tool: TOOL,
        model: graph.name.clone(),
        target: target.to_string(),
        note: Some(FLOAT_NOTE.to_string()),
        notes: Vec::new(),
        totals: Totals { model: model_totals(graph)?, deploy: None },
        layers,
        measured: None,
        model_file: None,
    })
}

/// The report of a plan: one row per planned layer with its deployment, the model's totals and
/// the plan's.
pub fn from_plan(plan: &DeployPlan, op: &crate::cost::operating_point::OperatingPoint) -> Result<Report> {
    let target = &plan.target_file;
    let mut r = Report {
        format: REPORT_FORMAT,
        version: REPORT_VERSION,
        tool: TOOL,
        model: plan.model.clone(),
        target: target.name.clone(),
        note: None,
        notes: Vec::new(),
        totals: Totals { model: plan.totals, deploy: None },
        layers: Vec::new(),
        measured: None,
        model_file: None,
    };
    let est = crate::cost::estimate::estimate(plan, op)?;
    let code = plan.budgets.code_reserve as u64;
    let buffer_bytes = |index: u32| -> u64 { plan.buffer(index).map_or(0, |b| b.bytes as u64) };
    let spans = live_spans(plan);
    let live = live_activation_bytes(plan, &spans);
    let mut rows = Vec::new();
    let (mut l1_tiles, mut l3_traffic) = (0u64, 0u64);
    for (i, lp) in plan.layers.iter().enumerate() {
        let mut row = LayerRow {
            name: lp.name.clone(),
            op: lp.op.clone(),
            input_shape: lp.in_shape.iter().map(|&d| d as usize).collect(),
            output_shape: lp.out_shape.iter().map(|&d| d as usize).collect(),
            macs: lp.macs,
            params: lp.params,
            activation_bytes: 0,
            requant_bytes: lp.requant_bytes,
            deploy: None,
        };
        row.activation_bytes = buffer_bytes(lp.l2.output_buffer);
        let (mut din, mut dout, mut udma) = (0u64, 0u64, 0u64);
        for s in &lp.steps {
            if let Step::Start(t) = s {
                match (t.engine, t.dst.level) {
                    (Engine::MicroDma, _) => udma += t.copy.bytes(),
                    (Engine::ClusterDma, frontnet_ir::plan::Level::L1) => din += t.copy.bytes(),
                    (Engine::ClusterDma, _) => dout += t.copy.bytes(),
                }
            }
        }
        let timeline = &est.layers[i].timeline;
        // The next layers' weights this layer's steps bring into L2 (the plan's decision).
        let next_weights = plan.prefetched_during(i);
        let inputs: u64 = lp.l2.input_buffers.iter().map(|&b| buffer_bytes(b)).sum();
        let l2 = L2Split {
            code,
            weights: lp.weight_bytes as u64,
            weights_next: next_weights,
            input: inputs,
            output: row.activation_bytes,
            total: code + lp.weight_bytes as u64 + next_weights + inputs + row.activation_bytes,
        };
        l1_tiles += lp.tiles as u64;
        l3_traffic += udma;
        // The layer before this one that writes buffer `b` (none: the network's input).
        let producer = |b: &u32| plan.layers[..i].iter().rev().find(|p| p.l2.output_buffer == *b);
        let inputs_from = lp
            .l2
            .input_buffers
            .iter()
            .map(|b| match producer(b) {
                Some(p) => p.name.clone(),
                None => "input".to_string(),
            })
            .collect();
        let input_dtype = match lp.l2.input_buffers.first().and_then(producer) {
            Some(p) => p.output.dtype.to_string(),
            None => plan.io.input_dtype.to_string(),
        };
        row.deploy = Some(DeployRow {
            index: i,
            inputs_from,
            input_dtype,
            output_dtype: lp.output.dtype.to_string(),
            quantization: Quantization::of(&lp.kernel),
            live_activation_bytes: live[i],
            tiles: lp.tiles,
            tile: [lp.tile.h, lp.tile.w, lp.tile.c],
            cores: lp.cores,
            l1_bytes: lp.l1_bytes as u64,
            l2_bytes: l2,
            l2_resident: l2_resident(plan, i, &spans, live[i]),
            l3_bytes: if lp.weights_home == Some(WeightsHome::L3) { lp.weight_bytes as u64 } else { 0 },
            dma_in_bytes: din,
            dma_out_bytes: dout,
            udma_bytes: udma,
            weights_home: lp.weights_home.map(|h| if h == WeightsHome::L2 { "L2" } else { "L3" }),
            cycles: timeline.cycles.round() as u64,
            latency_ms: timeline.cycles / op.cl_mhz / 1000.0,
            mac_per_cycle: if timeline.cycles > 0.0 { row.macs as f64 / timeline.cycles } else { 0.0 },
            frame_percent: if est.cycles > 0.0 { 100.0 * timeline.cycles / est.cycles } else { 0.0 },
            bound: limiter(timeline),
            compute_cycles: timeline.compute_cycles.round() as u64,
            dma_wait_cycles: (timeline.wait_cycles - timeline.udma_wait_cycles).max(0.0).round() as u64,
            udma_wait_cycles: timeline.udma_wait_cycles.round() as u64,
            energy_uj: est.layers[i].energy.total_uj(),
        });
        rows.push(row);
    }
    r.notes = deployment_notes(&rows, target)?;
    r.layers = rows;
    let b = plan.budgets;
    let l2 = crate::tiler::l2_plan_in(target, plan.policy)?;
    let (l2_boot, l2_plan_in) = (u64::from(l2.boot_rom), u64::from(l2.plan_in));
    r.totals.deploy = Some(DeployTotals {
        policy: plan.policy.name().to_string(),
        peak_l2_bytes: code + plan.used[1] as u64,
        peak_live_activation_bytes: live.iter().copied().max().unwrap_or(0),
        l3_traffic_bytes: l3_traffic,
        flash_bytes: plan.l3_constant_bytes(),
        l1_tiles,
        l1: Level { given: b.l1 as u64, used: plan.used[0] as u64 },
        l2: Level { given: b.l2 as u64, used: plan.used[1] as u64 },
        l3: Level { given: b.l3 as u64, used: plan.used[2] as u64 },
        l2_physical_bytes: u64::from(target.figures.l2_bytes),
        l2_boot_rom_bytes: l2_boot,
        l2_plan_in_bytes: l2_plan_in,
        l2_budget_given: u64::from(b.l2) + code != l2_plan_in,
        code_reserve_bytes: code,
        code_reserve_from: plan.code.reserve_from,
        code_needed_bytes: plan.code.needed_reserve.map(u64::from),
        code_estimate: plan.code.estimate,
        code_bytes: plan.code.measured,
        code_network_bytes: match (&plan.code.measured, &plan.code.estimate) {
            (Some(c), _) => Some(frontnet_backends::c::CBackend::default().code_besides_arrays(c, plan)),
            (None, Some(e)) => Some(e.bytes),
            (None, None) => None,
        },
        cycles: est.cycles.round() as u64,
        latency_ms: est.latency_ms,
        fps: est.fps,
        power_mw: est.power_mw,
        energy_mj: est.energy.total_uj() / 1000.0,
        energy_fc_mj: est.energy.fc_uj / 1000.0,
        energy_cl_mj: est.energy.cl_uj / 1000.0,
        udma_wait_ms: est.udma_wait_cycles / op.cl_mhz / 1000.0,
        operating_point: *op,
    });
    Ok(r)
}

fn shape(s: &[usize]) -> String {
    s.iter().map(usize::to_string).collect::<Vec<_>>().join("x")
}

/// Three significant digits in the paper's style: 303396 → "3.03e5", 77972 → "7.80e4".
pub fn scientific(n: u64) -> String {
    if n == 0 {
        return "0".into();
    }
    let exp = (n as f64).log10().floor() as i32;
    let mantissa = n as f64 / 10f64.powi(exp);
    // Rounding can carry into the next power (9.996e4 → 10.00e4).
    if format!("{mantissa:.2}").starts_with("10") {
        format!("1.00e{}", exp + 1)
    } else {
        format!("{mantissa:.2}e{exp}")
    }
}

/// Groups digits by thousands: 14138880 → "14,138,880".
pub fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

pub fn render_text(r: &Report) -> String {
    let headers = ["layer", "op", "input (HxWxC)", "output (HxWxC)", "MACs", "params", "act bytes", "requant B"];
    let rows: Vec<[String; 8]> = r
        .layers
        .iter()
        .map(|l| {
            [
                l.name.clone(),
                l.op.clone(),
                shape(&l.input_shape),
                shape(&l.output_shape),
                thousands(l.macs),
                thousands(l.params),
                thousands(l.activation_bytes),
                thousands(l.requant_bytes),
            ]
        })
        .collect();
    let mut out = String::new();
    let _ = writeln!(out, "model {}  target {}  ({})", r.model, r.target, r.tool);
    if let Some(f) = &r.model_file {
        let _ = writeln!(out, "file {}  {} B  sha256 {}", f.path, thousands(f.bytes), f.sha256);
    }
    if let Some(note) = &r.note {
        let _ = writeln!(out, "note: {note}");
    }
    table(&headers, &rows, 4, &mut out);
    if r.layers.iter().any(|l| l.deploy.is_some()) {
        render_deployment(r, &mut out);
    }
    if let Some(m) = &r.measured {
        render_measured(m, &mut out);
    }
    if !r.notes.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(out, "notes:");
        for n in &r.notes {
            let _ = writeln!(out, "  - {n}");
        }
    }
    let t = &r.totals.model;
    let _ = writeln!(out);
    let _ = writeln!(out, "operations   {:>12} MAC  ({:.1} MMAC)", thousands(t.macs), t.macs as f64 / 1e6);
    let _ = writeln!(out, "parameters   {:>12}      ({})", thousands(t.params), scientific(t.params));
    let _ = writeln!(
        out,
        "memory       {:>12} B    ({:.0} kB: input + weights + every activation buffer, 1 byte per element{})",
        thousands(t.memory_bytes),
        t.memory_bytes as f64 / 1e3,
        if r.note.is_some() { ", as the quantized network holds them" } else { "" }
    );
    let _ = writeln!(
        out,
        "requant      {:>12} B    (batch-norm / requantization parameters, not in memory)",
        thousands(t.requant_bytes)
    );
    out
}

fn render_deployment(r: &Report, out: &mut String) {
    let headers = [
        "layer",
        "tile HxWxC",
        "tiles",
        "cores",
        "in/out",
        "requant",
        "L1 B",
        "L2 W/in/out B",
        "live act B",
        "L3 B",
        "DMA in/out B",
        "home",
        "cycles",
        "% frame",
        "ms",
        "MAC/cyc",
        "limit: compute/DMA/L3 %",
        "energy µJ",
    ];
    let rows: Vec<[String; 18]> = r
        .layers
        .iter()
        .filter_map(|l| {
            let d = l.deploy.as_ref()?;
            Some([
                l.name.clone(),
                format!("{}x{}x{}", d.tile[0], d.tile[1], d.tile[2]),
                d.tiles.to_string(),
                d.cores.to_string(),
                format!("{}/{}", d.input_dtype, d.output_dtype),
                d.quantization.short(),
                thousands(d.l1_bytes),
                format!(
                    "{}/{}/{}",
                    thousands(d.l2_bytes.weights),
                    thousands(d.l2_bytes.input),
                    thousands(d.l2_bytes.output)
                ),
                thousands(d.live_activation_bytes),
                thousands(d.l3_bytes),
                format!("{}/{}", thousands(d.dma_in_bytes), thousands(d.dma_out_bytes)),
                d.weights_home.unwrap_or("-").to_string(),
                thousands(d.cycles),
                format!("{:.1}", d.frame_percent),
                format!("{:.3}", d.latency_ms),
                format!("{:.2}", d.mac_per_cycle),
                {
                    let pct = |c: u64| if d.cycles > 0 { 100.0 * c as f64 / d.cycles as f64 } else { 0.0 };
                    format!(
                        "{} {:.0}/{:.0}/{:.0}",
                        d.bound,
                        pct(d.compute_cycles),
                        pct(d.dma_wait_cycles),
                        pct(d.udma_wait_cycles)
                    )
                },
                format!("{:.1}", d.energy_uj),
            ])
        })
        .collect();
    let _ = writeln!(out);
    table(&headers, &rows, 2, out);
    if let Some(d) = &r.totals.deploy {
        let _ = writeln!(out);
        let op = &d.operating_point;
        let _ = writeln!(out, "policy {}: {} L1 tiles", d.policy, thousands(d.l1_tiles));
        let _ = writeln!(
            out,
            "estimated at FC {} MHz / cluster {} MHz / {} mV: {} cycles, {:.3} ms, {:.1} frame/s, {:.1} mW, {:.3} mJ/frame (FC {:.3}, cluster {:.3}); {:.3} ms waiting for L3",
            op.fc_mhz,
            op.cl_mhz,
            op.vdd_mv,
            thousands(d.cycles),
            d.latency_ms,
            d.fps,
            d.power_mw,
            d.energy_mj,
            d.energy_fc_mj,
            d.energy_cl_mj,
            d.udma_wait_ms
        );
        let _ = writeln!(
            out,
            "L1  given {:>9} B  used {:>9} B (largest layer)",
            thousands(d.l1.given),
            thousands(d.l1.used)
        );
        l2_story(d, out);
        let _ = writeln!(
            out,
            "L3  given {:>9} B  used {:>9} B  (traffic {} B per frame; {} B of constants from flash)",
            thousands(d.l3.given),
            thousands(d.l3.used),
            thousands(d.l3_traffic_bytes),
            thousands(d.flash_bytes)
        );
        let _ = writeln!(
            out,
            "activations  {} B live at the peak (a layer's inputs, output and those kept for later layers)",
            thousands(d.peak_live_activation_bytes)
        );
    }
}

/// Per layer, the bytes of the activations live while it runs: each from the layer that
/// writes it (the network's input from the start) to the last that reads it (the output to the end).
fn live_activation_bytes(plan: &DeployPlan, spans: &[(u32, usize, usize)]) -> Vec<u64> {
    let n = plan.layers.len();
    let bytes = |b: u32| plan.buffer(b).map_or(0, |b| u64::from(b.bytes));
    (0..n)
        .map(|i| spans.iter().filter(|(_, from, to)| (*from..=*to).contains(&i)).map(|&(b, ..)| bytes(b)).sum())
        .collect()
}

/// Each activation buffer's span: (buffer, the layer writing it or 0 for the input, the last
/// layer reading it).
fn live_spans(plan: &DeployPlan) -> Vec<(u32, usize, usize)> {
    let mut spans: Vec<(u32, usize, usize)> = Vec::new();
    for (i, lp) in plan.layers.iter().enumerate() {
        for &b in &lp.l2.input_buffers {
            match spans.iter_mut().find(|(buf, ..)| *buf == b) {
                Some(span) => span.2 = span.2.max(i),
                None => spans.push((b, 0, i)),
            }
        }
        spans.push((lp.l2.output_buffer, i, i));
    }
    spans
}

/// What occupies L2 during layer `i` (see [`L2Resident`]): the code, the weight blocks that
/// stay in L2 (every buffer that is not an activation), the activations live then, and the L2
/// destinations of the layer's own transfers (weights copied in from L3, spilled activations'
/// staging), up to the highest byte any of them reaches.
fn l2_resident(plan: &DeployPlan, i: usize, spans: &[(u32, usize, usize)], live: u64) -> L2Resident {
    use frontnet_ir::plan::Level;
    let lp = &plan.layers[i];
    let code = u64::from(plan.budgets.code_reserve);
    let activation = |b: usize| spans.iter().any(|s| s.0 as usize == b);
    let resident: Vec<(u64, u64)> = plan
        .buffers
        .iter()
        .enumerate()
        .filter(|(b, buf)| buf.addr.level == Level::L2 && !activation(*b))
        .map(|(_, buf)| (u64::from(buf.addr.offset), u64::from(buf.bytes)))
        .collect();
    let live_ends = spans.iter().filter(|s| (s.1..=s.2).contains(&i)).filter_map(|s| {
        let b = plan.buffer(s.0)?;
        (b.addr.level == Level::L2).then(|| u64::from(b.addr.offset) + u64::from(b.bytes))
    });
    let transfer_ends = lp.steps.iter().filter_map(|s| match s {
        Step::Start(t) if t.dst.level == Level::L2 => Some(u64::from(t.dst.offset) + t.copy.dst_span()),
        _ => None,
    });
    let high = resident.iter().map(|(a, n)| a + n).chain(live_ends).chain(transfer_ends).max().unwrap_or(0);
    let weights = u64::from(lp.weight_bytes);
    let resident_bytes: u64 = resident.iter().map(|r| r.1).sum();
    let weights_other = if lp.weights_home == Some(frontnet_ir::plan::WeightsHome::L2) {
        resident_bytes.saturating_sub(weights)
    } else {
        resident_bytes
    };
    let weights_next = plan.prefetched_during(i);
    let held = weights + weights_other + weights_next + live;
    L2Resident {
        code,
        weights,
        weights_other,
        weights_next,
        activations: live,
        other: high.saturating_sub(held),
        total: code + high.max(held),
    }
}

/// A layer below this share of the SIMD peak gets a note.
const LOW_THROUGHPUT_SHARE: f64 = 0.25;

/// The notes of a deployment's layers, in plan order after the one on estimates.
fn deployment_notes(rows: &[LayerRow], target: &Target) -> Result<Vec<String>> {
    let cores = target.figures.cores;
    let peak = f64::from(cores * frontnet_runtime_gap8::abi::SIMD_MACS_PER_CORE_CYCLE);
    let mut notes = vec![
        "cycles, times and energies are the cost model's estimates at the operating point, not measurements \
         (docs/cost-model.md gives its error against GVSoC)"
            .to_string(),
    ];
    for l in rows {
        let Some(d) = &l.deploy else { continue };
        if d.weights_home == Some("L3") {
            let share = if d.cycles > 0 { 100.0 * d.udma_wait_cycles as f64 / d.cycles as f64 } else { 0.0 };
            notes.push(format!(
                "{}: weights streamed from L3 every frame ({} B); the cores wait {} cycles ({share:.0} %) for the µDMA",
                l.name,
                thousands(d.l3_bytes),
                thousands(d.udma_wait_cycles)
            ));
        }
        if let Some(note) = saturating_add(l, d, rows) {
            notes.push(note);
        }
        if l.macs > 0 && d.mac_per_cycle < LOW_THROUGHPUT_SHARE * peak {
            notes.push(format!(
                "{}: {:.2} MAC/cycle, {:.0} % of the {peak:.0} MAC/cycle SIMD peak ({cores} cores × {})",
                l.name,
                d.mac_per_cycle,
                100.0 * d.mac_per_cycle / peak,
                frontnet_runtime_gap8::abi::SIMD_MACS_PER_CORE_CYCLE
            ));
        }
    }
    Ok(notes)
}

/// An add whose sum can pass its clip (each input at the largest its producer writes, 255 for
/// the network's input): the note that it saturates, with the largest sum.
fn saturating_add(l: &LayerRow, d: &DeployRow, rows: &[LayerRow]) -> Option<String> {
    let q = &d.quantization;
    let (Some(mul_a), Some(mul_b), Some(shift), Some(max)) = (q.mul_a, q.mul_b, q.shift, q.max) else { return None };
    let largest = |from: &String| -> i128 {
        let producer = rows.iter().find(|r| &r.name == from).and_then(|r| r.deploy.as_ref());
        i128::from(producer.and_then(|p| p.quantization.max).unwrap_or(255).max(0))
    };
    let [a, b] = [d.inputs_from.first()?, d.inputs_from.get(1)?].map(largest);
    let sum = (i128::from(mul_a) * a + i128::from(mul_b) * b) >> shift;
    (sum > i128::from(max)).then(|| {
        format!(
            "{}: the add saturates: ({mul_a}·a + {mul_b}·b) >> {shift} reaches {sum} for inputs at their largest ({a}, {b}), clipped to {max}",
            l.name
        )
    })
}

/// The measured cycles beside the estimate, per layer and for the frame.
fn render_measured(m: &measured::Measured, out: &mut String) {
    let pct = |e: Option<f64>| e.map_or("-".to_string(), |e| format!("{e:+.1}"));
    let mut rows: Vec<[String; 4]> = m
        .layers
        .iter()
        .map(|l| {
            [
                l.name.clone(),
                thousands(l.estimated_cycles),
                l.measured_cycles.map_or("-".to_string(), thousands),
                pct(l.error_percent),
            ]
        })
        .collect();
    rows.push(["network".to_string(), thousands(m.estimated_cycles), thousands(m.cycles), pct(m.error_percent)]);
    let _ = writeln!(out);
    let _ = writeln!(out, "measured ({}):", m.source);
    table(&["layer", "estimated", "measured", "error %"], &rows, 1, out);
}

/// The largest of a layer's computing, cluster-DMA waits and µDMA waits.
fn limiter(t: &crate::cost::Timeline) -> &'static str {
    let dma = t.wait_cycles - t.udma_wait_cycles;
    if t.compute_cycles >= dma && t.compute_cycles >= t.udma_wait_cycles {
        "compute"
    } else if dma >= t.udma_wait_cycles {
        "dma"
    } else {
        "l3"
    }
}

/// The L2 budget's arithmetic, once: what the plan may fill, the code reserve (and where it
/// came from), what is left for the plan's arrays, what they use, the peak.
fn l2_story(d: &DeployTotals, out: &mut String) {
    let from = if d.l2_boot_rom_bytes > 0 {
        format!("{} B less the {} B the boot ROM keeps", thousands(d.l2_physical_bytes), thousands(d.l2_boot_rom_bytes))
    } else {
        "DORY's configured L2 base".to_string()
    };
    let _ = writeln!(out, "L2  {:>9} B  to plan in ({from})", thousands(d.l2_plan_in_bytes));
    let rest = |code: u64| {
        d.code_needed_bytes.map_or(String::new(), |n| {
            format!(", + {} B for the rest of the firmware (app_runtime_bytes)", thousands(n.saturating_sub(code)))
        })
    };
    let why = match (d.code_reserve_from, d.code_estimate, d.code_bytes) {
        (ReserveSource::Estimated, Some(e), _) => format!(
            "estimated: the network's code {} B + {} B the model's largest error{}; --measure-code compiles it",
            thousands(e.bytes),
            thousands(e.error_bytes),
            rest(e.bound())
        ),
        (ReserveSource::Measured, _, Some(_)) => {
            let network = d.code_network_bytes.unwrap_or(0);
            format!("measured: the network's code {} B on rv32imc -O3{}", thousands(network), rest(network))
        }
        (ReserveSource::Given, ..) => "--code-reserve".to_string(),
        _ => "the target's figure".to_string(),
    };
    let _ = writeln!(out, "  - {:>9} B  for code ({why})", thousands(d.code_reserve_bytes));
    let budget = if d.l2_budget_given { " (--l2-budget)" } else { "" };
    let _ = writeln!(
        out,
        "  = {:>9} B  for the plan's arrays{budget}: {} B used; peak {} B with the code",
        thousands(d.l2.given),
        thousands(d.l2.used),
        thousands(d.peak_l2_bytes)
    );
    if let Some(c) = d.code_bytes {
        let _ = writeln!(
            out,
            "code  text {} B  data {} B  bss {} B  (the emitted C on rv32imc -O3, measured; data or bss hold the plan's arrays)",
            thousands(c.text),
            thousands(c.data),
            thousands(c.bss)
        );
    }
}

/// A text table: the first `left` columns left-aligned, the rest right-aligned. Headers and
/// rows have one length `N`, so a cell without a header cannot be dropped.
fn table<const N: usize>(headers: &[&str; N], rows: &[[String; N]], left: usize, out: &mut String) {
    let mut widths: Vec<usize> = headers.iter().map(|h| h.len()).collect();
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let line = |cells: &[String], out: &mut String| {
        let parts: Vec<String> = cells
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(i, (c, w))| if i < left { format!("{c:<w$}") } else { format!("{c:>w$}") })
            .collect();
        let _ = writeln!(out, "{}", parts.join("  ").trim_end());
    };
    line(&headers.iter().map(|h| h.to_string()).collect::<Vec<_>>(), out);
    line(&widths.iter().map(|w| "-".repeat(*w)).collect::<Vec<_>>(), out);
    for row in rows {
        line(row, out);
    }
}

//! The `frontnet-compile` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use frontnet_compiler::front::{ImportOptions, Loaded, load_model, load_model_or_plan};
use frontnet_compiler::replay::engine::EngineChoice;
use frontnet_compiler::{CompileError, report, run};
use frontnet_ir::plan::DeployPlan;

/// Compile a trained CNN (ONNX, NEMO integer ONNX, DORY bundle or model.json) for the GAP8.
///
/// Without a subcommand, prints the per-layer report of MODEL for the target:
///
///   frontnet-compile examples/frontnet-160x32/model.json --target gap8
#[derive(Parser)]
#[command(name = "frontnet-compile", version, args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    report: ReportArgs,
}

#[derive(Args)]
struct ReportArgs {
    /// Model: .onnx (float or NEMO integer-deployable), model.json, or a DORY bundle manifest.json.
    #[arg(required = true)]
    model: Option<PathBuf>,
    /// Target chip.
    #[arg(long, default_value = "gap8", value_parser = ["gap8"])]
    target: String,
    /// Output format: the text tables, the report as JSON, or one CSV row per layer (a header
    /// row of the JSON's key names; nested keys as `l2_bytes.weights`).
    #[arg(long, value_enum, default_value_t = TableFormat::Text)]
    format: TableFormat,
    /// Emit the deployment into this folder, as C by default: network.h/.c, the runtime (kernels,
    /// PMSIS layer), an example main.c, network.mk for gap_sdk, network_l3.bin (the L3 constants, a
    /// flash file) and a Makefile that builds the same sources against a PMSIS shim (`make host`,
    /// `make qemu INPUT=f.pgm`); with --backend rust a Cargo package instead. See its README.md.
    /// With the RV32 cross compiler installed the report adds the measured code size. To save the
    /// report itself, redirect it (`--format json > report.json`): -o is always a folder.
    #[arg(short, long, value_name = "DIR", verbatim_doc_comment)]
    output: Option<PathBuf>,
    /// What -o writes: c (the folder above) or rust (a Cargo package on the no_std Rust kernels:
    /// `cargo run --release --example host -- f.pgm`, a bare-metal QEMU example, and a staticlib
    /// with the same network.h for gap_sdk firmware; see its README.md). Both run the same plan.
    #[arg(long, value_enum, default_value_t = BackendArg::C, requires = "output")]
    backend: BackendArg,
    /// Write the paper's figures of the deployment as SVG into this folder: memory.svg (L2 per
    /// layer stacked as code, weights, next layer's weights, input, output; the L2 size dashed;
    /// the L3 total beside), timeline.svg (per layer compute, DMA waits and DMA activity as a
    /// Gantt chart) and layers.svg (MACs, cycles and MAC/cycle per layer).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// With -o: add an application to the folder. aideck: the AI-deck demonstrator loop (HM01B0
    /// camera in half mode, the frame cropped to the input, the network on the cluster while the
    /// next frame is captured, the pose to the STM32 over the UART), with the clocks and voltage
    /// of --fc-mhz/--cl-mhz; `make aideck-host FRAMES=...` runs it off the chip (see aideck.mk).
    #[arg(long, value_enum, requires = "output")]
    app: Option<AppArg>,
    /// The AI-deck application's UART baud rate.
    #[arg(long, default_value_t = 115200, value_parser = clap::value_parser!(u32).range(1200..=4_000_000))]
    uart_baud: u32,
    /// The AI-deck application's pose message: v2 (24 bytes: 90 19 08 32, u32 timestamp in µs,
    /// f32 x y z phi) or v1 (20 bytes: 90 19 08 31, f32 x y z phi).
    #[arg(long, value_enum, default_value_t = UartFormat::V2)]
    uart_format: UartFormat,
    #[command(flatten)]
    import: ImportArgs,
    #[command(flatten)]
    deploy: DeployArgs,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum BackendArg {
    C,
    Rust,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum AppArg {
    Aideck,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum UartFormat {
    V2,
    V1,
}

#[derive(Args, Clone)]
struct ImportArgs {
    /// QExport's output_dequant.txt: scale and float bias of each output (NEMO ONNX only).
    #[arg(long, value_name = "FILE")]
    dequant: Option<PathBuf>,
    /// Model NEMO's intent for the final Gemm bias: drop the rounded integer bias from the
    /// accumulator (output_int = NEMO's pure accumulator) and add the float bias after
    /// dequantization. Default: run the ONNX as written. Needs --dequant.
    #[arg(long)]
    nemo_fc_bias: bool,
}

impl ImportArgs {
    fn options(&self) -> ImportOptions {
        ImportOptions { dequant_file: self.dequant.clone(), nemo_fc_bias: self.nemo_fc_bias }
    }
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum CalibrationMethod {
    Max,
    Percentile,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum Format {
    Text,
    Json,
}

/// The formats of commands whose output is a table.
#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum TableFormat {
    Text,
    Json,
    Csv,
}

#[derive(Subcommand)]
enum Command {
    /// Convert a model to model.json (the IR, validated). A QDQ ONNX is lowered to the integer
    /// form, and each of its quantized tensors compared with the model as onnxruntime runs it.
    ///
    ///   frontnet-compile import frontnet-160x32.nemo-id.onnx -o model.json
    ///   frontnet-compile import resnet.qdq.onnx -o model.json --compare-input frame.npy
    Import {
        /// .onnx (float, NEMO integer or QDQ), model.json or DORY bundle manifest.json
        input: PathBuf,
        /// Where to write model.json.
        #[arg(short, long)]
        output: PathBuf,
        /// QDQ models: the frame (any `run` input) on which each quantized tensor of the integer
        /// lowering is compared with the model as onnxruntime executes it. Default: a fixed
        /// pseudo-random frame.
        #[arg(long)]
        compare_input: Option<PathBuf>,
        #[command(flatten)]
        import: ImportArgs,
    },
    /// Quantize a float model to the integer-deployable form (NEMO semantics).
    ///
    ///   frontnet-compile quantize frontnet-160x32.qat-float.onnx --qat frontnet-160x32.qat.json -o model.json
    ///   frontnet-compile quantize frontnet-160x32.float.onnx --calibrate images/ -o model.json
    ///
    /// Prints a per-layer quantization error table (MAE and QSNR against the float model) over
    /// the --eval images (default: the calibration images).
    #[command(group(clap::ArgGroup::new("source").required(true).args(["qat", "calibrate"])))]
    Quantize {
        /// The float model: .onnx as PyTorch exports it, or a float model.json.
        model: PathBuf,
        /// QAT parameter file (PACT alphas, weight bits and ranges, NEMO's batch-norm integers).
        #[arg(long, value_name = "FILE")]
        qat: Option<PathBuf>,
        /// Calibrate activation ranges over the images in this folder (.pgm, .npy, .bin, .txt).
        #[arg(long, value_name = "DIR")]
        calibrate: Option<PathBuf>,
        /// Calibration statistic: the maximum, or a percentile (see --percentile).
        #[arg(long, value_enum, default_value_t = CalibrationMethod::Max)]
        method: CalibrationMethod,
        /// Percentile for --method percentile.
        #[arg(long, default_value_t = 99.99)]
        percentile: f64,
        /// Weight bits for calibration (QAT files give their own): 2..=8.
        #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u32).range(2..=8))]
        weight_bits: u32,
        /// Use the formula's batch-norm integers even when the QAT file carries NEMO's own
        /// (which differ by float32 rounding, at most ±1 in κ and ±2 in λ).
        #[arg(long)]
        formula_bn: bool,
        /// Images for the error table (default: the --calibrate folder).
        #[arg(long, value_name = "DIR")]
        eval: Option<PathBuf>,
        /// Where to write the integer model.json.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Sweep the operating points: FC and cluster clocks in 25 MHz steps up to their maxima, the
    /// lowest VDD for each pair; frame rate, power and energy per frame at each.
    ///
    ///   frontnet-compile sweep examples/frontnet-80x32/model.json --policy dory
    Sweep {
        /// An integer model (model.json, NEMO ONNX or a DORY bundle).
        model: PathBuf,
        /// Text, JSON, or CSV (one row per operating point).
        #[arg(long, value_enum, default_value_t = TableFormat::Text)]
        format: TableFormat,
        /// Clock step, MHz.
        #[arg(long, default_value_t = 25.0)]
        step: f64,
        /// Write energy.svg (energy per frame over the FC × cluster clocks, the best point
        /// marked) and throughput.svg (frames/s against power, lines of equal energy per frame)
        /// into this folder.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
        #[command(flatten)]
        import: ImportArgs,
        #[command(flatten)]
        deploy: DeployArgs,
    },
    /// Refit the power model to the target's calibration points and print the residuals.
    ///
    ///   frontnet-compile fit-power --write compiler/targets/gap8.json
    FitPower {
        /// Folder with the calibration models as <model>/model.json.
        #[arg(long, default_value = "examples")]
        examples: PathBuf,
        /// Calibration points (JSON; default: the built-in GAP8 points of docs/gap8.md).
        #[arg(long, value_name = "FILE")]
        calibration: Option<PathBuf>,
        /// Target description to start from (default: the built-in gap8).
        #[arg(long, value_name = "FILE")]
        target_file: Option<PathBuf>,
        /// Write the target file with the fitted coefficients here.
        #[arg(long, value_name = "FILE")]
        write: Option<PathBuf>,
    },
    /// Refit the cycle model to cycles measured on the GAP8 simulator and print the residuals
    /// per layer and per frame.
    ///
    ///   frontnet-compile fit-cycles --write compiler/targets/gap8.json
    ///
    /// Each measured run names its model (relative to --root), policy, L1 budget and the
    /// parameters its plan was made with (scripts/gvsoc_cycles.py writes the file).
    FitCycles {
        /// Measured cycles (JSON; default: the built-in GVSoC measurements,
        /// compiler/targets/gap8-gvsoc-cycles.json).
        #[arg(long, value_name = "FILE")]
        measurements: Option<PathBuf>,
        /// Folder the runs' model paths are relative to.
        #[arg(long, default_value = ".")]
        root: PathBuf,
        /// Target description to start from (default: the built-in gap8).
        #[arg(long, value_name = "FILE")]
        target_file: Option<PathBuf>,
        /// Write the target file with the fitted coefficients here.
        #[arg(long, value_name = "FILE")]
        write: Option<PathBuf>,
    },
    /// Write the deployment plan as a plan file (JSON): every layer's lowered kernel, tiles,
    /// transfers and addresses, the constants' bytes, the I/O block and the target. Every
    /// command after the tiler takes it in place of the model (the report, run, sweep, -o), and
    /// gives what it gives for the model. The format: docs/plan-format.md.
    ///
    ///   frontnet-compile plan examples/frontnet-160x32/model.json -o plan.json
    ///   frontnet-compile plan.json -o out/
    Plan {
        /// .onnx (NEMO integer), model.json or DORY bundle manifest.json
        model: PathBuf,
        /// Where to write plan.json.
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        import: ImportArgs,
        #[command(flatten)]
        deploy: DeployArgs,
    },
    /// Run one inference on the golden host interpreter (a plan file: on the plan executor).
    ///
    ///   frontnet-compile run model.json --input image.pgm --dump-dir out/
    ///   frontnet-compile run plan.json --input image.pgm
    Run {
        /// .onnx, model.json or DORY bundle manifest.json
        model: PathBuf,
        /// Input: .pgm (P5), DORY input.txt, raw .bin (uint8, HWC) or .npy.
        #[arg(long)]
        input: PathBuf,
        /// Write every layer's activation here in DORY's golden format (out_layerN.txt).
        #[arg(long, value_name = "DIR")]
        dump_dir: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
        /// Run the DeployPlan on the plan executor (simulated L1/L2/L3 and DMA, hazard checks)
        /// instead of the golden interpreter; the results must be the same bit for bit.
        #[arg(long)]
        plan: bool,
        #[command(flatten)]
        import: ImportArgs,
        #[command(flatten)]
        deploy: DeployArgs,
    },
    /// Decode a UART byte stream captured from the AI-deck application (--app aideck) into
    /// poses: one line per message (x, y, z in m, phi in rad, and the v2 timestamp in µs).
    /// Garbage between messages is skipped and counted; a message cut short at the end is
    /// counted as truncated (on stderr).
    ///
    ///   frontnet-compile uart-decode uart.bin --format json
    UartDecode {
        /// The captured bytes.
        file: PathBuf,
        /// text: a table; json: one JSON object per message.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Run the deployed integer network on every camera frame of a recording and write what it
    /// saw and said as an MCAP file for Foxglove: /frontnet/input (foxglove.RawImage),
    /// /frontnet/pose (foxglove.PoseInFrame), /tf (foxglove.FrameTransform), /frontnet/output
    /// (run's JSON) and /frontnet/profile (the target's per-layer cycles, latency, energy), each
    /// at its frame's log time. RECORDING: an .mcap with foxglove.RawImage or
    /// foxglove.CompressedImage (protobuf or JSON; png, jpeg) or ROS 2 sensor_msgs/msg/Image or
    /// CompressedImage (CDR) messages, or a folder of .pgm/.png images. Colour frames become grey
    /// with BT.601 weights.
    ///
    ///   frontnet-compile replay examples/frontnet-160x32/model.json flight.mcap -o replay.mcap
    ///   frontnet-compile replay plan.json flight.mcap -o replay.mcap --preset aideck --skip-bad
    Replay {
        /// Anything `run` takes: a model or a plan.json (run on the plan executor).
        model: PathBuf,
        /// An .mcap recording or a folder of images.
        recording: PathBuf,
        /// The MCAP file to write (written whole or not at all).
        #[arg(short, long)]
        output: PathBuf,
        /// The image topic (default: the recording's only one).
        #[arg(long)]
        topic: Option<String>,
        /// Crop X,Y,W,H of each frame first.
        #[arg(long, value_name = "X,Y,W,H", value_parser = parse_crop)]
        crop: Option<[u32; 4]>,
        /// Then average N×N blocks.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
        scale: Option<u32>,
        /// aideck: the AI-deck's own preprocessing (HM01B0 162×162 half-mode frame cropped to
        /// 160×160 at (1, 1), scaled to the input width, the network reading the top rows).
        #[arg(long, value_enum)]
        preset: Option<Preset>,
        /// Skip frames that cannot be decoded or do not fit, and count them.
        #[arg(long)]
        skip_bad: bool,
        /// The pose's frame of reference.
        #[arg(long, default_value = "drone")]
        frame_id: String,
        /// A topic with the true poses (foxglove.PoseInFrame, geometry_msgs/msg/PoseStamped),
        /// matched to frames by log time: per-frame errors on /frontnet/error, MAE and R² of x,
        /// y, z and phi printed and in the file's metadata.
        #[arg(long, value_name = "TOPIC")]
        truth: Option<String>,
        /// The furthest a truth message may be from its frame.
        #[arg(long, value_name = "MS", default_value_t = 50.0)]
        truth_tolerance_ms: f64,
        /// fast: the fast host runtime (SIMD dot products: AVX-VNNI, AVX2 or portable) on the
        /// deployed plan, checked on the first frame against the reference down to every
        /// layer's checksum. reference: the golden interpreter (a model) or the plan executor
        /// (a plan file) on every frame.
        #[arg(long, value_enum, default_value_t = EngineChoice::Fast)]
        engine: EngineChoice,
        /// Threads running frames in parallel (the output is the same for any number).
        #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
        threads: u32,
        /// A float model (e.g. examples/frontnet-160x32/model.float.json) to run beside the
        /// deployed network: its pose on /frontnet/float/pose, its output and the deployed
        /// output minus it on /frontnet/float, the mean absolute difference (and, with
        /// --truth, its own MAE and R²) in the summary.
        #[arg(long, value_name = "FLOAT_MODEL")]
        float: Option<PathBuf>,
        /// No progress bar (it is drawn only when stderr is a terminal).
        #[arg(long)]
        no_progress: bool,
        /// text: a sentence; json: {"frames", "skipped", "fps", "truth"}.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
        #[command(flatten)]
        import: ImportArgs,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Preset {
    Aideck,
}

fn parse_crop(s: &str) -> Result<[u32; 4], String> {
    let v: Vec<u32> =
        s.split(',').map(|p| p.trim().parse::<u32>()).collect::<Result<_, _>>().map_err(|e| format!("{e}"))?;
    <[u32; 4]>::try_from(v).map_err(|v| format!("expected X,Y,W,H (four numbers), got {}", v.len()))
}

/// Deployment options: the target and how to plan for it.
#[derive(Args, Clone)]
struct DeployArgs {
    /// Target description file (JSON, as compiler/targets/gap8.json) instead of the built-in one.
    #[arg(long, value_name = "FILE")]
    target_file: Option<PathBuf>,
    /// default: conv+pool fusion, weights in L2 when they fit, double-buffered DMA.
    /// dory: DORY's GAP8 deployment (weights from L3 per layer, blocking single-buffered DMA).
    #[arg(long, value_enum, default_value_t = PolicyArg::Default)]
    policy: PolicyArg,
    /// Usable L1 bytes (default: 64,000 minus the cluster stacks of the policy).
    #[arg(long, value_name = "BYTES")]
    l1_budget: Option<u32>,
    /// Usable L2 bytes (default: the target's L2 less the top the boot ROM keeps, l2_boot_rom_bytes,
    /// less the code reservation; on gap8 512 KiB - 32 KiB - the reservation. --policy dory:
    /// DORY's configured base less its code figure).
    #[arg(long, value_name = "BYTES")]
    l2_budget: Option<u32>,
    /// L2 bytes reserved for code (default: 80,000; 132,000 with --policy dory; where the RV32
    /// cross compiler and picolibc are installed, the default policy reserves the emitted C's
    /// measured size instead, cached on disk by content).
    #[arg(long, value_name = "BYTES")]
    code_reserve: Option<u32>,
    /// FC (SoC) clock for the estimate, MHz (default: the target's, 250).
    #[arg(long, value_name = "MHZ", allow_negative_numbers = true)]
    fc_mhz: Option<f64>,
    /// Cluster clock for the estimate, MHz (default: the target's, 175).
    #[arg(long, value_name = "MHZ", allow_negative_numbers = true)]
    cl_mhz: Option<f64>,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum PolicyArg {
    Default,
    Dory,
}

impl DeployArgs {
    fn target(&self, name: &str) -> Result<frontnet_compiler::target::Target, CompileError> {
        use frontnet_compiler::target::Target;
        match &self.target_file {
            Some(f) => {
                let text = std::fs::read_to_string(f)
                    .map_err(|e| CompileError::file(f.display(), format!("cannot read: {e}")))?;
                Target::parse(&text, &f.display().to_string())
            }
            None => Target::builtin(name),
        }
    }

    /// The operating point: the given clocks (or the target's) at the lowest VDD allowing them.
    fn operating_point(
        &self,
        t: &frontnet_compiler::target::Target,
    ) -> Result<frontnet_compiler::cost::operating_point::OperatingPoint, CompileError> {
        let fc = match self.fc_mhz {
            Some(f) => f,
            None => t.get("fc_mhz")?,
        };
        let cl = match self.cl_mhz {
            Some(f) => f,
            None => t.get("cluster_mhz")?,
        };
        frontnet_compiler::cost::operating_point::operating_point(t, fc, cl)
    }

    fn options(&self) -> frontnet_compiler::tiler::PlanOptions {
        use frontnet_compiler::tiler::{PlanOptions, Policy};
        PlanOptions {
            policy: match self.policy {
                PolicyArg::Default => Policy::Default,
                PolicyArg::Dory => Policy::Dory,
            },
            l1_budget: self.l1_budget,
            l2_budget: self.l2_budget,
            code_reserve: self.code_reserve,
        }
    }
}

/// The plan of a loaded model (the compile driver, code measured by the C backend when its
/// toolchain is installed) or the plan file itself, with the target it was made for.
/// The C backend, with the application `-o` adds (if any): its camera and field of view from
/// the target file, its clocks and voltage from the operating point, its UART from the options.
fn c_backend(
    args: &ReportArgs,
    target: &frontnet_compiler::target::Target,
) -> Result<frontnet_backends::c::CBackend, CompileError> {
    let Some(AppArg::Aideck) = args.app else { return Ok(frontnet_backends::c::CBackend::default()) };
    let point = args.deploy.operating_point(target)?;
    let hz = |mhz: f64| (mhz * 1e6).round() as u32;
    Ok(frontnet_backends::c::CBackend::with_app(frontnet_backends::c::aideck::AideckApp {
        camera_px: target.int("aideck_camera_px")?,
        field_origin_px: target.int("aideck_field_origin_px")?,
        field_side_px: target.int("aideck_field_side_px")?,
        replaces_bytes: target.int("app_example_main_bytes")?,
        fc_hz: hz(point.fc_mhz),
        cl_hz: hz(point.cl_mhz),
        vdd_mv: point.vdd_mv,
        uart_baud: args.uart_baud,
        uart_v2: args.uart_format == UartFormat::V2,
    }))
}

/// The plan of a model through the compile driver, `backend` measuring the code it emits (so that
/// the L2 reservation is that folder's), or a plan file as it is; with the target it was made for.
fn planned(
    loaded: Loaded,
    deploy: &DeployArgs,
    target_name: &str,
) -> Result<(DeployPlan, frontnet_compiler::target::Target), CompileError> {
    planned_for(loaded, deploy, target_name, |_| Ok(frontnet_backends::c::CBackend::default())).map(|(p, t, _)| (p, t))
}

fn planned_for(
    loaded: Loaded,
    deploy: &DeployArgs,
    target_name: &str,
    backend: impl Fn(&frontnet_compiler::target::Target) -> Result<frontnet_backends::c::CBackend, CompileError>,
) -> Result<(DeployPlan, frontnet_compiler::target::Target, frontnet_backends::c::CBackend), CompileError> {
    match loaded {
        Loaded::Model(graph) => {
            let target = deploy.target(target_name)?;
            let backend = backend(&target)?;
            let plan = frontnet_compiler::compile::compile(&graph, &target, &deploy.options(), Some(&backend))?;
            Ok((plan, target, backend))
        }
        Loaded::Plan(plan) => {
            let planning = deploy.target_file.is_some()
                || deploy.policy != PolicyArg::Default
                || deploy.l1_budget.is_some()
                || deploy.l2_budget.is_some()
                || deploy.code_reserve.is_some();
            if planning {
                return Err(CompileError::file(
                    "plan file",
                    "is already planned: --target-file, --policy, --l1-budget, --l2-budget and --code-reserve apply to models",
                ));
            }
            let text = serde_json::to_string(&plan.target_file).unwrap_or_default();
            let target = frontnet_compiler::target::Target::parse(&text, "the plan's target_file")?;
            let backend = backend(&target)?;
            Ok((*plan, target, backend))
        }
    }
}

/// `run` on the golden interpreter.
fn run_golden(
    graph: &frontnet_ir::Graph,
    input: &std::path::Path,
    dump_dir: Option<&std::path::Path>,
    format: Format,
) -> Result<(), CompileError> {
    let trace = run::run_file(graph, input)?;
    for w in &trace.warnings {
        eprintln!("warning: {w}");
    }
    let summary = run::summarize(graph, &trace);
    if let Some(dir) = dump_dir {
        let input_value = frontnet_runtime_host::input::load_input(input, graph.tensor(&graph.inputs[0])?)?;
        let files = run::dump(graph, &trace, Some(&input_value), dir)?;
        eprintln!("wrote {} files to {}", files.len(), dir.display());
    }
    match format {
        Format::Json => println!("{}", to_json(&summary)?),
        Format::Text => print!("{}", run::render_text(&summary)),
    }
    Ok(())
}

/// The measured code needs more L2 than the user reserved: say so.
fn warn_reserve(plan: &DeployPlan) {
    if let Some(needed) = plan.code.needed_reserve.filter(|&n| n > plan.budgets.code_reserve) {
        eprintln!(
            "warning: the emitted network needs {needed} B of L2 besides the plan's arrays (its measured \
             rv32imc objects plus the target's app_runtime_bytes), more than the {} B reserved for code; \
             pass --code-reserve {needed} (or more) to plan with it",
            plan.budgets.code_reserve
        );
    }
}

fn to_json<T: serde::Serialize>(v: &T) -> Result<String, CompileError> {
    serde_json::to_string_pretty(v).map_err(|e| CompileError::Onnx(format!("cannot serialise output: {e}")))
}

/// Writes to a temporary sibling first and renames it: a failure never leaves a half-written file.
fn write_atomically(path: &std::path::Path, text: &str) -> Result<(), CompileError> {
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, text).map_err(|e| CompileError::file(tmp.display(), format!("cannot write: {e}")))?;
    std::fs::rename(&tmp, path).map_err(|e| CompileError::file(path.display(), format!("cannot write: {e}")))
}

/// The text of `file`, or the built-in `default` when none is given.
fn file_or(file: &Option<PathBuf>, default: &str) -> Result<String, CompileError> {
    match file {
        Some(f) => std::fs::read_to_string(f).map_err(|e| CompileError::file(f.display(), format!("cannot read: {e}"))),
        None => Ok(default.to_string()),
    }
}

fn main_inner(cli: Cli) -> Result<(), CompileError> {
    match cli.command {
        Some(Command::Import { input, output, compare_input, import }) => {
            let graph = load_model(&input, &import.options())?;
            if let Some(reference) = frontnet_compiler::front::load_qdq_reference(&input)? {
                use frontnet_compiler::front::qdq_compare;
                let (frame, what) = match &compare_input {
                    Some(f) => (
                        frontnet_runtime_host::input::load_input(f, graph.tensor(&graph.inputs[0])?)?,
                        f.display().to_string(),
                    ),
                    None => (qdq_compare::default_frame(&graph)?, "a fixed pseudo-random frame".to_string()),
                };
                let differences = qdq_compare::compare(&graph, &reference, &frame)?;
                eprint!("{}", qdq_compare::render(&differences, &what));
            } else if compare_input.is_some() {
                return Err(CompileError::file(input.display(), "--compare-input is for QDQ models only"));
            }
            write_atomically(&output, &frontnet_ir::json::to_json(&graph)?)?;
            eprintln!("wrote {} ({} nodes, {} tensors)", output.display(), graph.nodes.len(), graph.tensors.len());
        }
        Some(Command::Quantize {
            model,
            qat,
            calibrate,
            method,
            percentile,
            weight_bits,
            formula_bn,
            eval,
            output,
        }) => {
            use frontnet_compiler::quantize::{self, calibrate as cal, error_table};
            let float = load_model(&model, &ImportOptions::default())?;
            let params = match (&qat, &calibrate) {
                (Some(file), _) => quantize::params::from_qat_file(file)?,
                (None, Some(dir)) => {
                    let m = match method {
                        CalibrationMethod::Max => cal::Method::Max,
                        CalibrationMethod::Percentile => cal::Method::Percentile(percentile),
                    };
                    cal::calibrate(&float, dir, m, weight_bits)?
                }
                (None, None) => unreachable!("clap requires --qat or --calibrate"),
            };
            let q = quantize::quantize(&float, &params, !formula_bn)?;
            for a in &q.bn_agreement {
                eprintln!(
                    "{}: formula vs NEMO's stored integers: κ max |Δ| {} ({} values differ), λ max |Δ| {}{}",
                    a.module,
                    a.kappa_max_diff,
                    a.kappa_mismatches,
                    a.lambda_max_diff,
                    if formula_bn { "" } else { " → using NEMO's" }
                );
            }
            if let Some(dir) = eval.as_ref().or(calibrate.as_ref()) {
                let images = cal::images_in(dir)?;
                let table = error_table::evaluate(&float, &q, &images)?;
                print!("{}", error_table::render_text(&table, &["x", "y", "z", "phi"]));
            } else {
                eprintln!("no --eval images: quantization error table skipped");
            }
            write_atomically(&output, &frontnet_ir::json::to_json(&q.graph)?)?;
            eprintln!("wrote {} ({} nodes)", output.display(), q.graph.nodes.len());
        }
        Some(Command::Sweep { model, format, step, plot, import, deploy }) => {
            if !(step > 0.0 && step.is_finite()) {
                return Err(CompileError::file("--step", format!("{step} must be a positive number of MHz")));
            }
            let loaded = load_model_or_plan(&model, &import.options())?;
            let (plan, target) = planned(loaded, &deploy, "gap8")?;
            let s = frontnet_compiler::cost::sweep::sweep(&plan, &target, step)?;
            if let Some(dir) = &plot {
                let files = frontnet_compiler::plot::operating_points(&s, &plan.model, dir)?;
                eprintln!("wrote {} figures to {}", files.len(), dir.display());
            }
            match format {
                TableFormat::Json => println!("{}", to_json(&s)?),
                TableFormat::Csv => print!("{}", frontnet_compiler::report::csv::to_csv(&s.points)?),
                TableFormat::Text => print!("{}", frontnet_compiler::cost::sweep::render_text(&s, &plan.model)),
            }
        }
        Some(Command::FitPower { examples, calibration, target_file, write }) => {
            use frontnet_compiler::{cost::fit, target::Target};
            let target_text = file_or(&target_file, frontnet_compiler::target::GAP8_JSON)?;
            let target = Target::parse(&target_text, "target")?;
            let cal = file_or(&calibration, fit::GAP8_CALIBRATION)?;
            let r = fit::fit_power(&target, &cal, &examples)?;
            println!("power model P = k*f*V^2 + L*V^gamma per domain, least squares on relative residuals:");
            println!("  FC      k = {:.6} mW/(MHz*V^2)   L = {:.4} mW at 1 V", r.fc_dynamic, r.fc_leakage);
            println!("  cluster k = {:.6} mW/(MHz*V^2)   L = {:.4} mW at 1 V", r.cl_dynamic, r.cl_leakage);
            println!("{:<70} {:>10} {:>10} {:>8}", "measurement", "measured", "model", "error");
            for x in r.power.iter().chain(&r.timing) {
                println!("{:<70} {:>10.3} {:>10.3} {:>7.1}%", x.what, x.measured, x.predicted, 100.0 * x.relative());
            }
            if let Some(out) = write {
                write_atomically(&out, &fit::with_coefficients(&target_text, &r)?)?;
                eprintln!("wrote {}", out.display());
            }
        }
        Some(Command::FitCycles { measurements, root, target_file, write }) => {
            use frontnet_compiler::{cost::fit_cycles, target::Target};
            let target_text = file_or(&target_file, frontnet_compiler::target::GAP8_JSON)?;
            let target = Target::parse(&target_text, "target")?;
            let text = file_or(&measurements, fit_cycles::GAP8_GVSOC_CYCLES)?;
            let r = fit_cycles::fit_cycles(&target, &text, &root)?;
            println!("cycle model, least squares on relative residuals (cluster cycles):");
            for (k, v) in &r.values {
                println!("  {k:<34} {v:>12.4}");
            }
            print!("{}", fit_cycles::render_residuals(&r.layers, &r.frames));
            if let Some(out) = write {
                write_atomically(&out, &fit_cycles::with_values(&target_text, &r)?)?;
                eprintln!("wrote {}", out.display());
            }
        }
        Some(Command::Run { model, input, dump_dir, format, plan: on_plan, import, deploy }) => {
            let loaded = load_model_or_plan(&model, &import.options())?;
            if let (false, Loaded::Model(graph)) = (on_plan, &loaded) {
                return run_golden(graph, &input, dump_dir.as_deref(), format);
            }
            let graph = match &loaded {
                Loaded::Model(g) => Some(g.clone()),
                Loaded::Plan(_) if dump_dir.is_some() => {
                    return Err(CompileError::file(
                        model.display(),
                        "--dump-dir numbers layers as the golden interpreter does, which needs the model, not a plan file",
                    ));
                }
                Loaded::Plan(_) => None,
            };
            let (plan, _) = planned(loaded, &deploy, "gap8")?;
            let planned = run::run_plan(plan, &input)?;
            let summary = run::summarize_planned(&planned);
            if let (Some(dir), Some(graph)) = (dump_dir, &graph) {
                let input_value = frontnet_runtime_host::input::load_input(&input, graph.tensor(&graph.inputs[0])?)?;
                let files = run::dump_planned(graph, &planned, &input_value, &dir)?;
                eprintln!("wrote {} files to {}", files.len(), dir.display());
            }
            eprintln!(
                "plan executor: {} layers, {} transfers, {} kernel calls, no hazard",
                planned.plan.layers.len(),
                planned.trace.transfers,
                planned.trace.kernel_calls
            );
            match format {
                Format::Json => println!("{}", to_json(&summary)?),
                Format::Text => print!("{}", run::render_text(&summary)),
            }
        }
        Some(Command::Replay {
            model,
            recording,
            output,
            topic,
            crop,
            scale,
            preset,
            skip_bad,
            frame_id,
            truth,
            truth_tolerance_ms,
            engine,
            threads,
            float,
            no_progress,
            format,
            import,
        }) => {
            use frontnet_compiler::replay::{ReplayOptions, replay};
            let loaded = frontnet_compiler::front::load_model_or_plan(&model, &import.options())?;
            if !(truth_tolerance_ms.is_finite() && truth_tolerance_ms >= 0.0) {
                return Err(CompileError::file(
                    "--truth-tolerance-ms",
                    format!("{truth_tolerance_ms} is not a duration"),
                ));
            }
            let truth_tolerance_ns = (truth_tolerance_ms * 1e6) as u64;
            let opts = ReplayOptions {
                topic,
                crop,
                scale,
                aideck: preset.is_some(),
                skip_bad,
                frame_id,
                truth,
                truth_tolerance_ns,
                engine,
                threads: threads as usize,
                progress: !no_progress,
                float: float.map(|f| load_model(&f, &import.options())).transpose()?,
            };
            let target = frontnet_compiler::target::Target::builtin("gap8")?;
            let s = replay(loaded, &recording, &output, &opts, &target)?;
            match format {
                Format::Json => println!("{}", s.to_json()),
                Format::Text => {
                    println!(
                        "replayed {} frames ({} skipped) in {:.2} s, {:.1} frames/s on the {} ({} thread{}): {}",
                        s.frames,
                        s.skipped,
                        s.seconds,
                        s.fps(),
                        s.engine,
                        s.threads,
                        if s.threads == 1 { "" } else { "s" },
                        output.display()
                    );
                    let axes = ["x (m)", "y (m)", "z (m)", "phi (rad)"];
                    if let Some(t) = &s.truth {
                        println!("against the truth ({} frames matched):", t.matched);
                        for (k, axis) in axes.iter().enumerate() {
                            println!("  {axis:<10} MAE {:.4}  R2 {:.4}", t.mae[k], t.r2[k]);
                        }
                    }
                    if let Some(f) = &s.float {
                        let d: Vec<String> = f.mean_abs_difference.iter().map(|d| format!("{d:.4}")).collect();
                        println!("deployed minus float, mean |difference| per output: {}", d.join(", "));
                        if let Some(t) = &f.truth {
                            println!("the float model against the truth:");
                            for (k, axis) in axes.iter().enumerate() {
                                println!("  {axis:<10} MAE {:.4}  R2 {:.4}", t.mae[k], t.r2[k]);
                            }
                        }
                    }
                }
            }
        }
        Some(Command::UartDecode { file, format }) => {
            let bytes =
                std::fs::read(&file).map_err(|e| CompileError::file(file.display(), format!("cannot read: {e}")))?;
            let d = frontnet_compiler::uart::decode(&bytes);
            for p in &d.poses {
                match format {
                    Format::Json => {
                        println!("{}", serde_json::to_string(p).map_err(|e| CompileError::Onnx(e.to_string()))?)
                    }
                    Format::Text => println!(
                        "{:>8}  v{}  {:>12}  x {:>10.4}  y {:>10.4}  z {:>10.4}  phi {:>8.4}",
                        p.offset,
                        p.version,
                        p.timestamp_us.map_or("-".to_string(), |t| format!("{t} us")),
                        p.x,
                        p.y,
                        p.z,
                        p.phi
                    ),
                }
            }
            eprintln!(
                "{}: {} messages, {} bytes skipped, {} truncated",
                file.display(),
                d.poses.len(),
                d.skipped_bytes,
                d.truncated
            );
        }
        Some(Command::Plan { model, output, import, deploy }) => {
            let loaded = load_model_or_plan(&model, &import.options())?;
            let (plan, _) = planned(loaded, &deploy, "gap8")?;
            warn_reserve(&plan);
            write_atomically(&output, &frontnet_ir::plan::to_plan_json(&plan))?;
            eprintln!("wrote {} ({} layers, policy {})", output.display(), plan.layers.len(), plan.policy.name());
        }
        None => {
            let args = cli.report;
            let model = args.model.clone().ok_or_else(|| CompileError::Onnx("no model given".into()))?;
            let loaded = load_model_or_plan(&model, &args.import.options())?;
            let r = match loaded {
                Loaded::Model(graph) if !report::deployable(&graph) => {
                    if let Some(dir) = args.output.as_ref().or(args.plot.as_ref()) {
                        return Err(CompileError::file(
                            dir.display(),
                            "the model is a float network: quantize it first (frontnet-compile quantize)",
                        ));
                    }
                    let target = args.deploy.target(&args.target)?;
                    report::build_with(&graph, &target, &args.deploy.options(), &args.deploy.operating_point(&target)?)?
                }
                loaded => {
                    // The backend that writes the folder also measures it: the plan reserves L2
                    // for what that folder holds (the application's buffers too).
                    if let Some(dir) = &args.output {
                        check_output_folder(dir)?;
                    }
                    let (plan, target, backend) =
                        planned_for(loaded, &args.deploy, &args.target, |t| c_backend(&args, t))?;
                    if let Some(dir) = &args.output {
                        let rust = frontnet_backends::rust::RustBackend;
                        let writer: &dyn frontnet_backends::Backend = match args.backend {
                            BackendArg::C => &backend,
                            BackendArg::Rust if args.app.is_some() => {
                                return Err(CompileError::file(
                                    dir.display(),
                                    "--app aideck is a C application: it needs --backend c",
                                ));
                            }
                            // The same plan as the C folder's (its L2 reserve measured on the C
                            // build), so both backends run one plan.
                            BackendArg::Rust => &rust,
                        };
                        let n = frontnet_compiler::emit::write_folder(writer, &plan, dir)?;
                        eprintln!("wrote {n} files to {}", dir.display());
                    }
                    warn_reserve(&plan);
                    let op = args.deploy.operating_point(&target)?;
                    let r = report::from_plan(&plan, &target, &op)?;
                    if let Some(dir) = &args.plot {
                        let files = frontnet_compiler::plot::deployment(&plan, &r, &target, &op, dir)?;
                        eprintln!("wrote {} figures to {}", files.len(), dir.display());
                    }
                    r
                }
            };
            match args.format {
                TableFormat::Json => println!("{}", to_json(&r)?),
                TableFormat::Csv => print!("{}", frontnet_compiler::report::csv::to_csv(&r.layers)?),
                TableFormat::Text => print!("{}", report::render_text(&r)),
            }
        }
    }
    Ok(())
}

/// A reader that stops early (`frontnet-compile ... | head`) closes our standard output; the
/// print macros then panic. End quietly instead, as other command-line tools do.
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.contains("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    quiet_on_closed_stdout();
    let cli = Cli::parse();
    match main_inner(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The report's `-o` is the folder the deployment is emitted into: a path that reads as a
/// report file (or is a file) is refused with the spelling that writes one.
fn check_output_folder(dir: &std::path::Path) -> Result<(), CompileError> {
    let report_like = ["json", "csv", "txt", "md", "svg", "html"];
    let ext = dir.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    if let Some(ext) = ext.filter(|e| report_like.contains(&e.as_str())) {
        let format = if ext == "csv" { "csv" } else { "json" };
        return Err(CompileError::file(
            dir.display(),
            format!(
                "-o names the folder the deployment is emitted into, and this path reads as a .{ext} file; \
                 to save the report, redirect it: --format {format} > {}",
                dir.display()
            ),
        ));
    }
    if dir.is_file() {
        return Err(CompileError::file(
            dir.display(),
            "-o names the folder the deployment is emitted into, and this is a file",
        ));
    }
    Ok(())
}

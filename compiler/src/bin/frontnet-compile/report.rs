//! The main job: the per-layer report of a model or plan (text, JSON or CSV), and with -o the
//! emitted folder, with --plot the figures.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use frontnet_compiler::CompileError;
use frontnet_compiler::front::{Loaded, load_model_or_plan};
use frontnet_compiler::report;

use crate::common::{DeployArgs, ImportArgs, TableFormat, planned_for, to_json, warn_reserve};

#[derive(Args)]
pub struct ReportArgs {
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
    /// With --measure-code the report adds the emitted C's measured sections. To save the
    /// report itself, redirect it (`--format json > report.json`): -o is always a folder.
    #[arg(short, long, value_name = "DIR", verbatim_doc_comment)]
    output: Option<PathBuf>,
    /// What -o writes: c (the folder above) or rust (a Cargo package on the no_std Rust kernels:
    /// `cargo run --release --example host -- f.pgm`, a bare-metal QEMU example, and a staticlib
    /// with the same network.h for gap_sdk firmware; see its README.md). Both run the same plan.
    #[arg(long, value_enum, default_value_t = BackendArg::C, requires = "output")]
    backend: BackendArg,
    /// Write the paper's figures of the deployment as SVG into this folder: memory.svg
    /// (everything in L2 while each layer runs, up to the peak; the budget and the physical L2
    /// as lines), timeline.svg (per layer compute, DMA waits and DMA activity as a Gantt chart,
    /// each row with its time and wait share) and layers.svg (each layer's share of the frame,
    /// MAC/cycle against the SIMD peak).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Write the report as one self-contained HTML page (no network, no other file): the layer
    /// table (click a header to sort), the notes, the figures inline and the whole text report.
    #[arg(long, value_name = "FILE")]
    html: Option<PathBuf>,
    /// Join measured cycles to the report by layer name: the JSON the emitted GAP8 main prints
    /// on GVSoC or the board ({"layers": [{"name", "cycles", ...}], "network_cycles"}; e.g.
    /// the result.json of ../shared/tools/gvsoc/10-run-emitted.sh). Each layer's measured
    /// cycles and the estimate's error are shown beside the estimate.
    #[arg(long, value_name = "FILE")]
    measured: Option<PathBuf>,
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
        camera_px: target.figures.aideck_camera_px,
        field_origin_px: target.figures.aideck_field_origin_px,
        field_side_px: target.figures.aideck_field_side_px,
        replaces_bytes: target.figures.app_example_main_bytes,
        fc_hz: hz(point.fc_mhz),
        cl_hz: hz(point.cl_mhz),
        vdd_mv: point.vdd_mv,
        uart_baud: args.uart_baud,
        uart_v2: args.uart_format == UartFormat::V2,
    }))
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

impl ReportArgs {
    /// Prints the report; writes the folder and the figures it is asked for.
    pub fn run(self) -> Result<(), CompileError> {
        let args = self;
        let model = args.model.clone().ok_or_else(|| CompileError::Onnx("no model given".into()))?;
        let loaded = load_model_or_plan(&model, &args.import.options())?;
        // The figures the HTML page shows (a deployment's; none for a float model).
        let mut figures = Vec::new();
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
                let (plan, backend) = planned_for(loaded, &args.deploy, &args.target, |t| c_backend(&args, t))?;
                // Every option is checked (the report made) before the folder is written.
                let op = args.deploy.operating_point(&plan.target_file)?;
                let r = report::from_plan(&plan, &op)?;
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
                        // The same plan as the C folder's (its L2 reserve sized on the C
                        // build), so both backends run one plan.
                        BackendArg::Rust => &rust,
                    };
                    let n = frontnet_compiler::emit::write_folder_from(writer, &plan, dir, &[&model])?;
                    eprintln!("wrote {n} files to {}", dir.display());
                }
                warn_reserve(&plan);
                if let Some(dir) = &args.plot {
                    let files = frontnet_compiler::plot::deployment(&plan, &r, &op, dir)?;
                    eprintln!("wrote {} figures to {}", files.len(), dir.display());
                }
                if args.html.is_some() {
                    figures = frontnet_compiler::plot::deployment_svgs(&plan, &r, &op)?;
                }
                r
            }
        };
        let mut r = r;
        {
            // The exact file the report describes (read again: hashing is a millisecond).
            use frontnet_runtime_host::files::{MODEL_FILE_LIMIT, read_regular};
            let bytes = read_regular(&model, MODEL_FILE_LIMIT).map_err(|e| CompileError::file(model.display(), e))?;
            r.model_file = Some(report::ModelFile::of(&model.display().to_string(), &bytes));
        }
        if let Some(file) = &args.measured {
            use frontnet_runtime_host::files::{INPUT_FILE_LIMIT, read_regular};
            let bytes = read_regular(file, INPUT_FILE_LIMIT).map_err(|e| CompileError::file(file.display(), e))?;
            let text = String::from_utf8(bytes).map_err(|_| CompileError::file(file.display(), "not UTF-8 text"))?;
            report::measured::join(&mut r, &file.display().to_string(), &text)?;
        }
        if let Some(file) = &args.html {
            let page = report::html::render(&r, &report::render_text(&r), &figures);
            std::fs::write(file, page).map_err(|e| CompileError::file(file.display(), format!("cannot write: {e}")))?;
            eprintln!("wrote {}", file.display());
        }
        match args.format {
            TableFormat::Json => println!("{}", to_json(&r)?),
            TableFormat::Csv => print!("{}", frontnet_compiler::report::csv::report_csv(&r)?),
            TableFormat::Text => print!("{}", report::render_text(&r)),
        }
        Ok(())
    }
}

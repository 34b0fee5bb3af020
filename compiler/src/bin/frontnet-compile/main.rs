//! The `frontnet-compile` command line: one module per command, the options they share in
//! `common`.

mod common;
mod fit;
mod import_model;
mod plan;
mod quantize;
mod replay;
mod report;
mod run;
mod sweep;
mod uart_decode;

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use frontnet_compiler::CompileError;

/// Compile a trained CNN (ONNX, NEMO integer ONNX, DORY bundle or model.json) for the GAP8.
///
/// Without a subcommand, prints the per-layer report of MODEL for the target:
///
///   frontnet-compile examples/frontnet-160x32/model.json --target gap8
#[derive(Parser)]
#[command(
    name = "frontnet-compile",
    version,
    max_term_width = 100,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    report: report::ReportArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Convert a model to model.json (the IR, validated). A QDQ ONNX is lowered to the integer
    /// form, and each of its quantized tensors compared with the model as onnxruntime runs it.
    ///
    ///   frontnet-compile import frontnet-160x32.nemo-id.onnx -o model.json
    ///
    ///   frontnet-compile import resnet.qdq.onnx -o model.json --compare-input frame.npy
    Import(import_model::Import),
    /// Quantize a float model to the integer-deployable form (NEMO semantics).
    ///
    ///   frontnet-compile quantize frontnet-160x32.qat-float.onnx --qat frontnet-160x32.qat.json -o model.json
    ///
    ///   frontnet-compile quantize frontnet-160x32.float.onnx --calibrate images/ -o model.json
    ///
    /// Prints a per-layer quantization error table (MAE and QSNR against the float model) over
    /// the --eval images (default: the calibration images).
    Quantize(quantize::Quantize),
    /// Sweep the operating points: FC and cluster clocks in 25 MHz steps up to their maxima, the
    /// lowest VDD for each pair; frame rate, power and energy per frame at each.
    ///
    ///   frontnet-compile sweep examples/frontnet-80x32/model.json --policy dory
    Sweep(sweep::Sweep),
    /// Refit the power model to the target's calibration points and print the residuals.
    ///
    ///   frontnet-compile fit-power --write compiler/targets/gap8.json
    FitPower(fit::FitPower),
    /// Refit the cycle model to cycles measured on the GAP8 simulator and print the residuals
    /// per layer and per frame.
    ///
    ///   frontnet-compile fit-cycles --write compiler/targets/gap8.json
    ///
    /// Each measured run names its model (relative to --root), policy, L1 budget and the
    /// parameters its plan was made with (scripts/gvsoc_cycles.py writes the file).
    FitCycles(fit::FitCycles),
    /// Write the deployment plan as a plan file (JSON): every layer's lowered kernel, tiles,
    /// transfers and addresses, the constants' bytes, the I/O block and the target. Every
    /// command after the tiler takes it in place of the model (the report, run, sweep, -o), and
    /// gives what it gives for the model. The format: docs/plan-format.md.
    ///
    ///   frontnet-compile plan examples/frontnet-160x32/model.json -o plan.json
    ///
    ///   frontnet-compile plan.json -o out/
    Plan(plan::Plan),
    /// Run one inference on the golden host interpreter (a plan file: on the plan executor).
    ///
    ///   frontnet-compile run model.json --input image.pgm --dump-dir out/
    ///
    ///   frontnet-compile run plan.json --input image.pgm
    Run(run::Run),
    /// Decode a UART byte stream captured from the AI-deck application (--app aideck) into
    /// poses: one line per message (x, y, z in m, phi in rad, and the v2 timestamp in µs).
    /// Garbage between messages is skipped and counted; a message cut short by the next
    /// message's header (a reset) is counted as cut and dropped; one cut by the end of the
    /// stream is counted as truncated (counts on stderr).
    ///
    ///   frontnet-compile uart-decode uart.bin --format json
    UartDecode(uart_decode::UartDecode),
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
    ///
    ///   frontnet-compile replay plan.json flight.mcap -o replay.mcap --preset aideck --skip-bad
    Replay(replay::Replay),
}

fn main_inner(cli: Cli) -> Result<(), CompileError> {
    match cli.command {
        Some(Command::Import(c)) => c.run(),
        Some(Command::Quantize(c)) => c.run(),
        Some(Command::Sweep(c)) => c.run(),
        Some(Command::FitPower(c)) => c.run(),
        Some(Command::FitCycles(c)) => c.run(),
        Some(Command::Plan(c)) => c.run(),
        Some(Command::Run(c)) => c.run(),
        Some(Command::UartDecode(c)) => c.run(),
        Some(Command::Replay(c)) => c.run(),
        None => cli.report.run(),
    }
}

/// A reader that stops early (`frontnet-compile ... | head`) closes our standard output; the
/// print macros then panic. End quietly (status 0) instead, as other command-line tools do. Any
/// other failure to print (`> /dev/full`: no space left) is an error: status 1 and a message.
fn exit_cleanly_when_printing_fails() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.contains("failed printing to std") {
            if message.contains("Broken pipe") {
                std::process::exit(0);
            }
            // stderr may be what failed: then the status alone says it.
            let _ = writeln!(std::io::stderr(), "error: {message}");
            std::process::exit(1);
        }
        default(info);
    }));
}

/// Flushes what standard output still buffers: a failure there is the command's failure too.
fn flush_stdout() -> ExitCode {
    match std::io::stdout().flush() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: cannot write the standard output: {e}");
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    exit_cleanly_when_printing_fails();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help, --version or a usage error: clap's own text, and a failure to print it is one.
        Err(e) => {
            return match e.print() {
                Ok(()) if e.use_stderr() => ExitCode::from(2),
                Ok(()) => flush_stdout(),
                Err(p) if p.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
                Err(p) => {
                    let _ = writeln!(std::io::stderr(), "error: cannot write the standard output: {p}");
                    ExitCode::FAILURE
                }
            };
        }
    };
    match main_inner(cli) {
        Ok(()) => flush_stdout(),
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e}");
            ExitCode::FAILURE
        }
    }
}

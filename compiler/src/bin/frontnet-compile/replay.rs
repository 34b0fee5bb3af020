//! `replay`: the deployed network over a recording, written as MCAP for Foxglove.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use frontnet_compiler::CompileError;
use frontnet_compiler::front::load_model;
use frontnet_compiler::replay::engine::EngineChoice;

use crate::common::{Format, ImportArgs};

#[derive(Clone, Copy, ValueEnum)]
enum Preset {
    Aideck,
}

fn parse_crop(s: &str) -> Result<[u32; 4], String> {
    let v: Vec<u32> =
        s.split(',').map(|p| p.trim().parse::<u32>()).collect::<Result<_, _>>().map_err(|e| format!("{e}"))?;
    <[u32; 4]>::try_from(v).map_err(|v| format!("expected X,Y,W,H (four numbers), got {}", v.len()))
}

#[derive(Args)]
pub struct Replay {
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
    /// 160×160 at (1, 1), scaled to the input width, the network reading the top rows; a
    /// frame of another size does not fit).
    #[arg(long, value_enum, conflicts_with_all = ["crop", "scale"])]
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
    /// How the Foxglove-typed topics (/frontnet/input, the poses, /tf) are encoded: protobuf
    /// (Foxglove's own .proto schemas as FileDescriptorSets, as the Foxglove SDK writes them;
    /// images as raw bytes) or json (JSON Schemas, readable as text; images in base64: a
    /// larger file, and a 2,000-frame replay 15 % slower). frontnet's own topics are JSON
    /// either way.
    #[arg(long, value_enum, default_value_t = MessageEncoding::Protobuf)]
    encoding: MessageEncoding,
    /// No progress bar (it is drawn only when stderr is a terminal).
    #[arg(long)]
    no_progress: bool,
    /// Read an MCAP recording whose chunk or data-section CRCs do not match (a damaged file:
    /// by default that is an error, as the mcap libraries make it).
    #[arg(long)]
    no_crc_check: bool,
    /// text: a sentence; json: {"frames", "skipped", "fps", "truth"}.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    format: Format,
    #[command(flatten)]
    import: ImportArgs,
}

impl Replay {
    /// Replays a recording into an MCAP file.
    pub fn run(self) -> Result<(), CompileError> {
        let Self {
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
            encoding,
            no_progress,
            no_crc_check,
            format,
            import,
        } = self;
        use frontnet_compiler::replay::{ReplayOptions, replay};
        let inputs: Vec<&std::path::Path> =
            [Some(&model), Some(&recording), float.as_ref()].into_iter().flatten().map(|p| p.as_path()).collect();
        frontnet_compiler::output::check_file_output(&output, &inputs)?;
        let loaded = frontnet_compiler::front::load_model_or_plan(&model, &import.options())?;
        if !(truth_tolerance_ms.is_finite() && truth_tolerance_ms >= 0.0) {
            return Err(CompileError::file("--truth-tolerance-ms", format!("{truth_tolerance_ms} is not a duration")));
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
            mcap: frontnet_compiler::replay::source::McapChecks { crcs: !no_crc_check },
            encoding: match encoding {
                MessageEncoding::Json => frontnet_compiler::replay::write::Encoding::Json,
                MessageEncoding::Protobuf => frontnet_compiler::replay::write::Encoding::Protobuf,
            },
        };
        let target = frontnet_compiler::target::builtin("gap8")?;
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
                if let Some(t) = &s.truth {
                    println!("against the truth ({} frames matched):", t.matched);
                    print_truth(t);
                }
                if let Some(f) = &s.float {
                    let d: Vec<String> = f.mean_abs_difference.iter().map(|d| format!("{d:.4}")).collect();
                    println!("deployed minus float, mean |difference| per output: {}", d.join(", "));
                    if let Some(t) = &f.truth {
                        println!("the float model against the truth:");
                        print_truth(t);
                    }
                }
            }
        }
        Ok(())
    }
}

/// MAE and R² per axis ("-" where a figure means nothing), then the note saying why.
fn print_truth(t: &frontnet_compiler::replay::truth::Summary) {
    let figure = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    for (k, axis) in ["x (m)", "y (m)", "z (m)", "phi (rad)"].iter().enumerate() {
        println!("  {axis:<10} MAE {:>8}  R2 {:>8}", figure(t.mae[k]), figure(t.r2[k]));
    }
    if let Some(note) = &t.note {
        println!("  ({note})");
    }
}

/// `--encoding`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum MessageEncoding {
    Json,
    Protobuf,
}

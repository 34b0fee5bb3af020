//! `frontnet-compile replay`: the deployed integer network on every camera frame of a recording
//! (MCAP, or a folder of images), written as an MCAP recording for Foxglove — the frame as the
//! network saw it, the pose, `run`'s JSON result and the target's per-layer estimate, each with
//! its frame's log time.

pub mod decode;
pub mod engine;
mod foxglove_proto;
pub mod frames;
pub mod source;
pub mod truth;
pub mod write;

use std::collections::BTreeMap;
use std::path::Path;

use frontnet_ir::DType;
use frontnet_ir::plan::DeployPlan;
use frontnet_runtime_host::{Activation, Values};
use serde_json::json;

use crate::error::{CompileError, Result};
use crate::front::Loaded;
use crate::run::RunSummary;
use crate::target::Target;
use engine::{Engine, EngineChoice, Reference};
use frames::{Fit, Frame, Image};
use write::Recording;

/// How frames reach the network.
#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// The image topic (default: the recording's only one).
    pub topic: Option<String>,
    /// `X,Y,W,H` cropped first.
    pub crop: Option<[u32; 4]>,
    /// Area-average downscale by this factor.
    pub scale: Option<u32>,
    /// The AI-deck's own preprocessing (see [`Fit::aideck`]).
    pub aideck: bool,
    /// Go on past a frame that does not fit, counting it.
    pub skip_bad: bool,
    /// The pose's frame of reference.
    pub frame_id: String,
    /// A topic of the recording with the true poses (matched by log time).
    pub truth: Option<String>,
    /// The furthest a truth message may be from its frame, ns.
    pub truth_tolerance_ns: u64,
    /// What runs the network.
    pub engine: EngineChoice,
    /// Threads across frames (1: one).
    pub threads: usize,
    /// A progress bar when stderr is a terminal.
    pub progress: bool,
    /// The float model to run beside the deployed network (its input as the network's).
    pub float: Option<frontnet_ir::Graph>,
    /// How an MCAP recording is checked as it is read (CRCs).
    pub mcap: source::McapChecks,
    /// How the output's Foxglove-typed channels are encoded.
    pub encoding: write::Encoding,
}

/// What a replay did.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplaySummary {
    pub frames: usize,
    pub skipped: usize,
    pub seconds: f64,
    /// Against the ground truth, when a truth topic was given.
    pub truth: Option<truth::Summary>,
    /// What ran the frames, and on how many threads.
    pub engine: String,
    pub threads: usize,
    /// With a float model: the mean absolute difference of each output (deployed minus
    /// float), and the float model against the truth.
    pub float: Option<FloatSummary>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct FloatSummary {
    pub frames: usize,
    pub mean_abs_difference: Vec<f64>,
    pub truth: Option<truth::Summary>,
}

impl ReplaySummary {
    pub fn fps(&self) -> f64 {
        if self.seconds > 0.0 { self.frames as f64 / self.seconds } else { 0.0 }
    }

    /// `{"frames", "skipped", "fps", "truth": {"matched", "mae": [4], "r2": [4], "note"}}` (`truth`
    /// null without a truth topic; a figure that means nothing is null, and the note says why).
    pub fn to_json(&self) -> serde_json::Value {
        let truth = |t: &truth::Summary| json!({"matched": t.matched, "mae": t.mae, "r2": t.r2, "note": t.note});
        let float = self.float.as_ref().map(|f| {
            json!({"frames": f.frames, "mean_abs_difference": f.mean_abs_difference,
                "truth": f.truth.as_ref().map(truth)})
        });
        let truth = self.truth.as_ref().map(truth);
        json!({"frames": self.frames, "skipped": self.skipped, "fps": self.fps(), "truth": truth, "float": float})
    }
}

/// The network's input tensor: name and shape, and whether it takes floats.
fn network_input(reference: &Reference) -> Result<(String, Vec<usize>, bool)> {
    Ok(match reference {
        Reference::Golden(g) => {
            let name = g.inputs.first().ok_or_else(|| CompileError::file(&g.name, "the model has no input"))?;
            let t = g.tensor(name)?;
            (name.clone(), t.shape.clone(), t.dtype.is_float())
        }
        Reference::Executor(p) => (
            p.io.input_name.clone(),
            p.io.input_shape.iter().map(|&d| d as usize).collect(),
            p.io.input_dtype.is_float(),
        ),
    })
}

/// The reference to replay against, and the deployed plan if there is one (it carries its
/// target).
fn plan_for(loaded: Loaded, target: &Target) -> Result<(Reference, Option<DeployPlan>)> {
    Ok(match loaded {
        // A float model still replays, without a profile; an integer one that does not deploy
        // is an error (naming why), not a float model.
        Loaded::Model(g) => {
            let plan = if crate::report::deployable(&g) {
                Some(crate::compile::compile(
                    &g,
                    target,
                    &crate::tiler::PlanOptions::default(),
                    Some(&frontnet_backends::c::CBackend::default()),
                    Default::default(),
                )?)
            } else {
                None
            };
            (Reference::Golden(g), plan)
        }
        Loaded::Plan(p) => ((Reference::Executor(p.clone())), Some(*p)),
    })
}

/// True poses by log time (ns).
type TruthPoses = Vec<(u64, truth::Pose)>;

/// What is known of a recording before its frames are read: the image files of a folder, or an
/// MCAP file's chosen topic, message count and true poses (one pass over the file, CRCs checked).
enum Surveyed {
    Folder(Vec<std::path::PathBuf>),
    Mcap { topic: String, frames: u64, truth: Option<TruthPoses> },
}

impl Surveyed {
    /// The frames the replay will read.
    fn frames(&self) -> u64 {
        match self {
            Surveyed::Folder(files) => files.len() as u64,
            Surveyed::Mcap { frames, .. } => *frames,
        }
    }
}

fn survey_recording(recording: &Path, opts: &ReplayOptions) -> Result<Surveyed> {
    if recording.is_dir() {
        if opts.truth.is_some() {
            return Err(CompileError::file(recording.display(), "--truth needs an MCAP recording, not a folder"));
        }
        return Ok(Surveyed::Folder(source::folder_images(recording)?));
    }
    let found = source::survey(source::open_mcap(recording, opts.mcap)?, opts.truth.as_deref())?;
    let topic = source::choose_topic(recording, &found.image_topics, opts.topic.as_deref())?;
    let frames = found.messages.get(&topic).copied().unwrap_or(0);
    Ok(Surveyed::Mcap { topic, frames, truth: found.truth })
}

/// Windows of frames, in order; an empty window ends the recording.
type Windows = std::sync::mpsc::Receiver<Result<Vec<Frame>>>;

/// Reads the surveyed recording on a thread of `scope`, `window` frames at a time, into a queue
/// one window deep: frames are decoded while the window before runs, and no more than three
/// windows (queued, being read, running) are ever held.
fn read_windows<'s>(
    scope: &'s std::thread::Scope<'s, '_>,
    recording: &'s Path,
    surveyed: Surveyed,
    checks: source::McapChecks,
    window: usize,
) -> Windows {
    let (queue, windows) = std::sync::mpsc::sync_channel(1);
    scope.spawn(move || {
        let mut frames: Box<dyn Iterator<Item = Result<Frame>>> = match surveyed {
            Surveyed::Folder(files) => Box::new(source::folder_frames(files)),
            Surveyed::Mcap { topic, .. } => match source::open_mcap(recording, checks) {
                Ok(messages) => Box::new(source::mcap_frames(messages, topic)),
                Err(e) => Box::new(std::iter::once(Err(e))),
            },
        };
        loop {
            let next: Result<Vec<Frame>> = frames.by_ref().take(window).collect();
            let last = next.as_ref().map_or(true, Vec::is_empty);
            // A closed queue: the replay stopped (an error); so does the reading.
            if queue.send(next).is_err() || last {
                break;
            }
        }
    });
    windows
}

/// Replays `recording` through the model into `out` (written whole or not at all).
pub fn replay(
    loaded: Loaded,
    recording: &Path,
    out: &Path,
    opts: &ReplayOptions,
    target: &Target,
) -> Result<ReplaySummary> {
    // The plan is made (the tiler's search) while the recording is surveyed.
    let (planned, read) = std::thread::scope(|s| {
        let reading = s.spawn(|| survey_recording(recording, opts));
        (plan_for(loaded, target), reading.join())
    });
    let (reference, plan) = planned?;
    let mut surveyed = read.map_err(|_| CompileError::file(recording.display(), "reading the recording failed"))??;
    let truth = match &mut surveyed {
        Surveyed::Folder(_) => None,
        Surveyed::Mcap { truth, .. } => truth.take(),
    };
    let (_, shape, _) = network_input(&reference)?;
    let [h, w, c] = <[usize; 3]>::try_from(shape.clone()).map_err(|_| {
        CompileError::file(recording.display(), format!("replay feeds camera frames; the network's input is {shape:?}"))
    })?;
    if c != 1 {
        return Err(CompileError::file(
            recording.display(),
            format!("replay feeds grey frames; the network's input has {c} channels"),
        ));
    }
    if opts.aideck && (opts.crop.is_some() || opts.scale.is_some()) {
        return Err(CompileError::file(
            "--preset aideck",
            "sets the crop and the scale itself: give no --crop or --scale",
        ));
    }
    let fit = if opts.aideck {
        Some(Fit::aideck(w as u32, h as u32).map_err(|e| CompileError::file("--preset aideck", e.to_string()))?)
    } else if opts.crop.is_some() || opts.scale.is_some() {
        Some(Fit { frame: None, crop: opts.crop, scale: opts.scale.unwrap_or(1), top_rows: None })
    } else {
        None
    };
    let deployment = plan.as_ref().map(deployment).transpose()?;

    // The output is staged beside its destination (its folder made if missing, as `-o` makes
    // an emitted folder) and renamed over it only once whole; the recording is never replaced.
    let (staged, file) = crate::output::Staged::create(out, &[recording])?;
    if let Some(g) = &opts.float {
        let input = g.inputs.first().and_then(|i| g.tensors.get(i));
        if input.is_none_or(|t| t.shape != shape || !t.dtype.is_float()) {
            return Err(CompileError::file(
                &g.name,
                format!(
                    "--float: the float model's input is {}, the deployed network's {shape:?} (a float input of that shape is expected)",
                    input.map_or("missing".to_string(), |t| format!("{:?} {:?}", t.shape, t.dtype))
                ),
            ));
        }
    }
    let engine = Engine::new(reference, plan.as_ref(), opts.engine)?;
    let window = WINDOW_FRAMES_PER_THREAD * opts.threads.max(1);
    let summary = std::thread::scope(|s| {
        let total_frames = surveyed.frames();
        let windows = read_windows(s, recording, surveyed, opts.mcap, window);
        write_replay(
            engine,
            (windows, total_frames),
            truth.as_deref(),
            fit.as_ref(),
            (w, h),
            deployment.as_ref(),
            opts,
            (file, staged.path()),
            recording,
        )
    })?;
    staged.commit()?;
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
fn write_replay(
    mut engine: Engine,
    (windows, total_frames): (Windows, u64),
    truth: Option<&[(u64, truth::Pose)]>,
    fit: Option<&Fit>,
    (w, h): (usize, usize),
    deployment: Option<&Deployment>,
    opts: &ReplayOptions,
    (file, tmp): (std::fs::File, &Path),
    recording: &Path,
) -> Result<ReplaySummary> {
    let (input_name, shape, float_input) = network_input(engine.reference())?;
    let werr = |m: String| CompileError::file(tmp.display(), m);
    let mut rec = Recording::new(file, opts.encoding).map_err(werr)?;
    let profile = deployment.map(|d| &d.profile);
    let started = std::time::Instant::now();

    // Each frame fitted to the input, or why it does not fit.
    let prepare = |f: &Frame| -> Prepared {
        let fitted = f.image.clone().map_err(|e| e.to_string()).and_then(|img| match fit {
            Some(fit) => fit.apply(&img).map_err(|e| e.to_string()),
            None => Ok(img),
        });
        let img = match fitted {
            Ok(img) if (img.width as usize, img.height as usize) == (w, h) => img,
            Ok(img) => {
                return Err(format!(
                    "is {}x{}, the network's input '{input_name}' is {w}x{h} (fit it with --crop X,Y,W,H, --scale N or --preset aideck)",
                    img.width, img.height
                ));
            }
            Err(m) => return Err(m),
        };
        // A float model reads the pixel values as floats (as `run` reads a PGM).
        let value = if float_input {
            let values = Values::Float(img.pixels.iter().map(|&p| f32::from(p)).collect());
            Activation { dtype: DType::F32, shape: shape.clone(), values }
        } else {
            let values = Values::Int(img.pixels.iter().map(|&p| i64::from(p)).collect());
            Activation { dtype: DType::U8, shape: shape.clone(), values }
        };
        Ok((img, value))
    };
    let progress = progress_bar(opts.progress, total_frames);
    let deployed: Option<Vec<&str>> = profile
        .and_then(|p| p["layers"].as_array())
        .map(|layers| layers.iter().filter_map(|l| l["name"].as_str()).collect());
    let (mut done, mut skipped) = (0, 0);
    let mut first_skip: Option<String> = None;
    let (mut matched, mut float_matched) = (truth::Accumulator::default(), truth::Accumulator::default());
    let mut float_abs: Vec<f64> = Vec::new();
    let threads = opts.threads.max(1);
    let mut verified = false;
    // A window of frames at a time: run (on the threads) and written while the next is read.
    for window in windows.iter() {
        let window = window?;
        if window.is_empty() {
            break;
        }
        if !verified && let Some(first) = window.iter().find_map(|f| prepare(f).ok()) {
            engine.verify(&first.1)?;
            verified = true;
        }
        let results = run_frames(&engine, opts.float.as_ref(), &window, threads, &prepare, &progress);
        for (f, r) in window.iter().zip(results) {
            let (img, result, float_out) = match r {
                Ok(v) => v,
                Err(FrameError::Fit(why)) => {
                    if opts.skip_bad {
                        skipped += 1;
                        first_skip.get_or_insert_with(|| {
                            format!("topic {} sequence {}: the frame {why}", f.topic, f.sequence)
                        });
                        continue;
                    }
                    return Err(CompileError::file(
                        recording.display(),
                        format!(
                            "topic {} sequence {} (log time {} ns): the frame {why}; --skip-bad goes on",
                            f.topic, f.sequence, f.log_time
                        ),
                    ));
                }
                Err(FrameError::Run(e)) => return Err(e),
            };
            // Logged at the source's log time; each message's own timestamp is the camera's
            // (the source header's where it has one), and the input keeps the camera's frame.
            let t = f.log_time;
            let stamp = f.header.stamp_ns.unwrap_or(t);
            let camera = if f.header.frame_id.is_empty() { "camera" } else { f.header.frame_id.as_str() };
            rec.image(t, stamp, camera, &img).map_err(werr)?;
            if let Some(fo) = &float_out {
                let difference: Vec<f64> = result.output.iter().zip(fo).map(|(a, b)| a - b).collect();
                float_abs.resize(difference.len().max(float_abs.len()), 0.0);
                for (acc, d) in float_abs.iter_mut().zip(&difference) {
                    *acc += d.abs();
                }
                let model = opts.float.as_ref().map_or("", |g| g.name.as_str());
                let msg = json!({"timestamp": write::timestamp(stamp), "model": model, "output": fo,
                "difference": difference, "abs_difference": difference.iter().map(|d| d.abs()).collect::<Vec<_>>()});
                rec.write(write::FLOAT_TOPIC, t, &msg).map_err(werr)?;
                if let [x, y, z, phi] = fo[..] {
                    let pose = write::Pose { stamp, frame_id: &opts.frame_id, xyz: [x, y, z], yaw: phi };
                    rec.pose(write::FLOAT_POSE_TOPIC, t, &pose).map_err(werr)?;
                    if let Some(real) = truth.and_then(|tr| truth::nearest(tr, t, opts.truth_tolerance_ns)) {
                        float_matched.add(truth::Pose { xyz: [x, y, z], yaw: phi }, real);
                    }
                }
            }
            if let [x, y, z, phi] = result.output[..] {
                let pose = write::Pose { stamp, frame_id: &opts.frame_id, xyz: [x, y, z], yaw: phi };
                rec.pose(write::POSE_TOPIC, t, &pose).map_err(werr)?;
                rec.transform(t, &pose, "frontnet_subject").map_err(werr)?;
                let predicted = truth::Pose { xyz: [x, y, z], yaw: phi };
                if let Some(real) = truth.and_then(|tr| truth::nearest(tr, t, opts.truth_tolerance_ns)) {
                    // The truth beside the prediction, for the 3-D panel to overlay them.
                    let pose = write::Pose { stamp, frame_id: &opts.frame_id, xyz: real.xyz, yaw: real.yaw };
                    rec.pose(write::TRUTH_POSE_TOPIC, t, &pose).map_err(werr)?;
                    rec.transform(t, &pose, "frontnet_truth").map_err(werr)?;
                    let e = truth::error(predicted, real);
                    let msg = json!({"timestamp": write::timestamp(stamp), "error": e,
                    "abs_error": e.iter().map(|v| v.abs()).collect::<Vec<_>>(),
                    "truth": [real.xyz[0], real.xyz[1], real.xyz[2], real.yaw]});
                    rec.write(write::ERROR_TOPIC, t, &msg).map_err(werr)?;
                    matched.add(predicted, real);
                }
            }
            // A deployed network's layers are the plan's, named and counted as the profile's.
            let mut result = result;
            if let Some(names) = &deployed {
                result.layers.retain(|l| names.contains(&l.name.as_str()));
            }
            let output = serde_json::to_vec(&result).map_err(|e| werr(e.to_string()))?;
            rec.write_bytes(write::OUTPUT_TOPIC, t, &output).map_err(werr)?;
            if let Some(profile) = profile {
                rec.write(write::PROFILE_TOPIC, t, profile).map_err(werr)?;
            }
            done += 1;
        }
    }
    progress.finish_and_clear();
    if done == 0 {
        return Err(CompileError::file(
            recording.display(),
            format!(
                "no frame replayed: all {skipped} were skipped ({}, the first)",
                first_skip.as_deref().unwrap_or("no frame on the topic")
            ),
        ));
    }
    let seconds = started.elapsed().as_secs_f64();
    let summary = truth.map(|_| matched.summary());
    let float = opts.float.as_ref().map(|_| FloatSummary {
        frames: done,
        mean_abs_difference: float_abs.iter().map(|s| s / done.max(1) as f64).collect(),
        truth: truth.map(|_| float_matched.summary()),
    });
    let mut metadata = BTreeMap::new();
    if let Some(f) = &float {
        for (k, d) in f.mean_abs_difference.iter().enumerate() {
            metadata.insert(format!("float_mean_abs_difference_{k}"), format!("{d}"));
        }
        if let Some(t) = &f.truth {
            truth_metadata(&mut metadata, "float_", t);
        }
    }
    if let Some(s) = &summary {
        metadata.insert("truth_matched".to_string(), s.matched.to_string());
        truth_metadata(&mut metadata, "", s);
    }
    metadata.insert("frames".to_string(), done.to_string());
    metadata.insert("skipped".to_string(), skipped.to_string());
    metadata.insert("source".to_string(), recording.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string());
    // Not the engine: the file is the same whichever ran the frames (they agree bit for bit).
    if let Some(d) = deployment {
        metadata.extend(d.metadata.clone());
        for (name, data) in &d.attachments {
            rec.attach(name, "application/json", 0, data).map_err(werr)?;
        }
    }
    rec.finish(metadata).map_err(werr)?;
    Ok(ReplaySummary {
        frames: done,
        skipped,
        seconds,
        truth: summary,
        engine: engine.describe(),
        threads: opts.threads.max(1),
        float,
    })
}

/// `{prefix}mae_x` … `{prefix}r2_phi` (a figure that means nothing is left out) and the note.
fn truth_metadata(metadata: &mut BTreeMap<String, String>, prefix: &str, t: &truth::Summary) {
    for (k, axis) in ["x", "y", "z", "phi"].iter().enumerate() {
        if let Some(mae) = t.mae[k] {
            metadata.insert(format!("{prefix}mae_{axis}"), format!("{mae}"));
        }
        if let Some(r2) = t.r2[k] {
            metadata.insert(format!("{prefix}r2_{axis}"), format!("{r2}"));
        }
    }
    if let Some(note) = &t.note {
        metadata.insert(format!("{prefix}truth_note"), note.clone());
    }
}

/// Why a frame produced no output.
enum FrameError {
    /// It does not fit the input (`--skip-bad` skips it).
    Fit(String),
    Run(CompileError),
}

/// A frame fitted to the network's input (the image and the value fed), or why not.
type Prepared = std::result::Result<(Image, Activation), String>;

/// A frame's input, the deployed network's result and the float model's output.
type FrameResult = std::result::Result<(Image, RunSummary, Option<Vec<f64>>), FrameError>;

/// Every frame through the network, on `threads` threads (each with its own buffers, taking
/// every `threads`-th frame); the results in frame order.
fn run_frames(
    engine: &Engine,
    float: Option<&frontnet_ir::Graph>,
    frames: &[Frame],
    threads: usize,
    prepare: &(dyn Fn(&Frame) -> Prepared + Sync),
    progress: &indicatif::ProgressBar,
) -> Vec<FrameResult> {
    let one = |state: &mut frontnet_runtime_host::fast::State, f: &Frame| -> FrameResult {
        // Every frame counts towards the progress, the ones that do not fit too.
        progress.inc(1);
        let (img, value) = prepare(f).map_err(FrameError::Fit)?;
        let result = engine.run(state, &value).map_err(FrameError::Run)?;
        let float_out = float
            .map(|g| {
                let values = Values::Float(img.pixels.iter().map(|&p| f32::from(p)).collect());
                let x = Activation { dtype: DType::F32, shape: value.shape.clone(), values };
                let trace = frontnet_runtime_host::run(g, std::slice::from_ref(&x))?;
                Ok(trace.outputs.iter().flat_map(|a| a.to_f64()).collect())
            })
            .transpose()
            .map_err(|e: frontnet_runtime_host::RuntimeError| FrameError::Run(e.into()))?;
        Ok((img, result, float_out))
    };
    if threads == 1 {
        let mut state = engine.state();
        return frames.iter().map(|f| one(&mut state, f)).collect();
    }
    let mut slots: Vec<Option<FrameResult>> = (0..frames.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                let one = &one;
                s.spawn(move || {
                    let mut state = engine.state();
                    frames
                        .iter()
                        .enumerate()
                        .skip(t)
                        .step_by(threads)
                        .map(|(i, f)| (i, one(&mut state, f)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for w in workers {
            // A worker only panics on a bug; its frames then report it.
            for (i, r) in w.join().unwrap_or_default() {
                slots[i] = Some(r);
            }
        }
    });
    slots
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err(FrameError::Run(CompileError::file("replay", "a worker thread failed")))))
        .collect()
}

/// Frames read, run and written at a time, per thread: what a replay holds in memory (besides the
/// output's message index, 16 B a message, and the truth poses, 40 B each).
pub const WINDOW_FRAMES_PER_THREAD: usize = 32;

/// A progress bar on stderr when it is a terminal (and `--progress` allows it): the share of
/// the `total` frames done (counted by the survey), the frame rate in whole frames a second and
/// the time left.
fn progress_bar(show: bool, total: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !show || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    let rate = |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
        let _ = write!(w, "{:.0} frames/s", state.per_sec());
    };
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}% {pos}/{len} frames, {rate}, {eta} left")
    {
        bar.set_style(style.with_key("rate", rate));
    }
    bar
}

/// What the output says of the deployment besides the frames: the profile message, the plan
/// and the report attached whole, and the metadata naming the model, policy, target and
/// operating point.
struct Deployment {
    profile: serde_json::Value,
    attachments: Vec<(&'static str, Vec<u8>)>,
    metadata: BTreeMap<String, String>,
}

/// The target's per-layer estimate (the report's cycles, latency and energy per layer, its
/// totals as the report's own) and the rest of [`Deployment`].
fn deployment(plan: &DeployPlan) -> Result<Deployment> {
    let target = &plan.target_file;
    let op = crate::cost::operating_point::default_point(target)?;
    let report = crate::report::from_plan(plan, &op)?;
    let layers: Vec<serde_json::Value> = report
        .layers
        .iter()
        .filter_map(|l| {
            let d = l.deploy.as_ref()?;
            Some(json!({"name": l.name, "cycles": d.cycles, "latency_ms": d.latency_ms, "energy_uj": d.energy_uj}))
        })
        .collect();
    let totals = report.totals.deploy.as_ref();
    let profile = json!({"target": target.name, "cycles": totals.map_or(0, |t| t.cycles),
        "latency_ms": totals.map_or(0.0, |t| t.latency_ms),
        "energy_uj": totals.map_or(0.0, |t| t.energy_mj * 1000.0), "layers": layers});
    let report_json = serde_json::to_vec_pretty(&report).map_err(|e| CompileError::file("replay", e.to_string()))?;
    let plan_json = frontnet_ir::plan::to_plan_json(plan).into_bytes();
    let metadata = BTreeMap::from([
        ("model".to_string(), plan.model.clone()),
        ("policy".to_string(), plan.policy.name().to_string()),
        ("target".to_string(), target.name.clone()),
        ("fc_mhz".to_string(), format!("{}", op.fc_mhz)),
        ("cl_mhz".to_string(), format!("{}", op.cl_mhz)),
        ("vdd_mv".to_string(), op.vdd_mv.to_string()),
    ]);
    Ok(Deployment { profile, attachments: vec![("plan.json", plan_json), ("report.json", report_json)], metadata })
}

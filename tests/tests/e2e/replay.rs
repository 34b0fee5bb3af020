//! `replay` on recordings written by independent tools (the Foxglove SDK's protobuf RawImage and
//! CompressedImage, the mcap library's JSON RawImage with padded RGB rows, mcap-ros2-support's
//! sensor_msgs/msg/Image beside another topic; scripts/make_replay_fixtures.py) and on a folder of
//! PGMs: OUT.mcap read back holds one output per frame at the frame's log time, the frame the
//! network saw, and `output_int` equal to `run` on that frame; bad recordings are named errors
//! that leave nothing behind.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};

use base64::Engine;
use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::replay::{ReplayOptions, ReplaySummary};
use frontnet_tests::*;

const RECORDINGS: [&str; 4] =
    ["foxglove_raw_protobuf", "foxglove_compressed_protobuf", "foxglove_raw_json", "ros2_image"];

fn model() -> PathBuf {
    project_root().join("examples/frontnet-160x32/model.json")
}

/// The frames the recordings hold, and their log times.
fn expected_frames() -> (Vec<Vec<u8>>, Vec<u64>) {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("replay/frames.json")).unwrap()).unwrap();
    let frames = v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| base64::engine::general_purpose::STANDARD.decode(f.as_str().unwrap()).unwrap())
        .collect();
    let times = v["log_times"].as_array().unwrap().iter().map(|t| t.as_u64().unwrap()).collect();
    (frames, times)
}

/// `run`'s `output_int` on one frame of the shipped 160x96 model.
fn run_int(pixels: &[u8]) -> Vec<i64> {
    let graph = load(&model(), &ImportOptions::default());
    let x = frontnet_runtime_host::Activation {
        dtype: frontnet_ir::DType::U8,
        shape: vec![96, 160, 1],
        values: frontnet_runtime_host::Values::Int(pixels.iter().map(|&p| i64::from(p)).collect()),
    };
    let trace = frontnet_runtime_host::run(&graph, &[x]).unwrap();
    trace.output_int.unwrap().as_int().unwrap().to_vec()
}

/// A file in a fresh scratch folder of its own.
fn out_file(name: &str) -> PathBuf {
    scratch("replay", name).join("out.mcap")
}

/// `replay MODEL RECORDING -o OUT` with `opts`, as the CLI calls it.
fn replay(recording: &Path, out: &Path, opts: &ReplayOptions) -> Result<ReplaySummary, String> {
    let loaded = frontnet_compiler::front::load_model_or_plan(&model(), &ImportOptions::default()).unwrap();
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    frontnet_compiler::replay::replay(loaded, recording, out, opts, &target).map_err(|e| e.to_string())
}

fn defaults() -> ReplayOptions {
    ReplayOptions { frame_id: "drone".into(), ..Default::default() }
}

/// Messages of `topic` in OUT.mcap: (log time, JSON payload).
fn messages(out: &Path, topic: &str) -> Vec<(u64, serde_json::Value)> {
    let bytes = std::fs::read(out).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == topic)
        .map(|m| {
            assert_eq!(m.channel.message_encoding, "json");
            (m.log_time, serde_json::from_slice(&m.data).unwrap())
        })
        .collect()
}

#[test]
fn every_recording_format_replays_to_one_output_per_frame_equal_to_run() {
    let (frames, times) = expected_frames();
    let expected: Vec<Vec<i64>> = frames.iter().map(|f| run_int(f)).collect();
    for name in RECORDINGS {
        let out = out_file(name);
        let summary = replay(&fixture(&format!("replay/{name}.mcap")), &out, &defaults())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((summary.frames, summary.skipped), (3, 0), "{name}");
        let outputs = messages(&out, "/frontnet/output");
        assert_eq!(outputs.iter().map(|(t, _)| *t).collect::<Vec<_>>(), times, "{name}: log times kept");
        for ((_, o), e) in outputs.iter().zip(&expected) {
            assert_eq!(o["output_int"], serde_json::json!(e), "{name}");
        }
        let inputs = messages(&out, "/frontnet/input");
        for ((t, img), (f, ft)) in inputs.iter().zip(frames.iter().zip(&times)) {
            assert_eq!(t, ft);
            assert_eq!(
                (img["width"].as_u64(), img["height"].as_u64(), img["encoding"].as_str()),
                (Some(160), Some(96), Some("mono8"))
            );
            let data = base64::engine::general_purpose::STANDARD.decode(img["data"].as_str().unwrap()).unwrap();
            assert_eq!(&data, f, "{name}: the frame the network saw");
        }
        let poses = messages(&out, "/frontnet/pose");
        assert_eq!(poses.len(), 3, "{name}");
        let q = &poses[0].1["pose"]["orientation"];
        let norm: f64 = ["x", "y", "z", "w"].iter().map(|k| q[k].as_f64().unwrap().powi(2)).sum();
        assert!((norm - 1.0).abs() < 1e-9, "{name}: a unit quaternion");
        assert_eq!(messages(&out, "/tf").len(), 3);
        let profile = messages(&out, "/frontnet/profile");
        assert!(profile[0].1["layers"].as_array().unwrap().len() > 3 && profile[0].1["cycles"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn replay_is_deterministic_and_reads_a_folder_of_images() {
    let rec = fixture("replay/ros2_image.mcap");
    let (a, b) = (out_file("same-a"), out_file("same-b"));
    replay(&rec, &a, &defaults()).unwrap();
    replay(&rec, &b, &defaults()).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "same input, same bytes");

    let (frames, _) = expected_frames();
    let dir = scratch("replay", "folder");
    for (k, f) in frames.iter().enumerate() {
        let mut pgm = b"P5\n160 96\n255\n".to_vec();
        pgm.extend_from_slice(f);
        std::fs::write(dir.join(format!("frame{k:03}.pgm")), pgm).unwrap();
    }
    let out = out_file("folder-out");
    replay(&dir, &out, &defaults()).unwrap();
    let outputs = messages(&out, "/frontnet/output");
    assert_eq!(outputs.len(), 3);
    assert_eq!(outputs[1].1["output_int"], serde_json::json!(run_int(&frames[1])));
}

/// The fast runtime on 1 or 3 threads writes the very bytes the golden interpreter does, on the
/// fixtures and on 40 frames unlike the training data (noise, flat, saturated).
#[test]
fn every_engine_and_thread_count_writes_the_same_file() {
    use frontnet_compiler::replay::engine::EngineChoice;
    let dir = scratch("replay", "engines");
    let mut seed = 0x2545_f491_u32;
    for k in 0..40u32 {
        let mut pgm = b"P5\n160 96\n255\n".to_vec();
        pgm.extend((0..160 * 96).map(|i| {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            match k % 4 {
                0 => (seed >> 24) as u8,
                1 => (k * 6) as u8,
                2 => {
                    if i % 7 < 3 {
                        255
                    } else {
                        0
                    }
                }
                _ => ((i % 160) as u32 * 255 / 159) as u8 ^ (seed >> 28) as u8,
            }
        }));
        std::fs::write(dir.join(format!("frame{k:03}.pgm")), pgm).unwrap();
    }
    let recordings = [fixture("replay/foxglove_raw_protobuf.mcap"), fixture("replay/ros2_image.mcap"), dir];
    for (i, rec) in recordings.iter().enumerate() {
        let file = |engine, threads| {
            let out = out_file(&format!("engines-{i}-{engine:?}-{threads}"));
            replay(rec, &out, &ReplayOptions { engine, threads, ..defaults() }).unwrap();
            std::fs::read(&out).unwrap()
        };
        let reference = file(EngineChoice::Reference, 1);
        assert_eq!(file(EngineChoice::Fast, 1), reference, "{}: fast, 1 thread", rec.display());
        assert_eq!(file(EngineChoice::Fast, 3), reference, "{}: fast, 3 threads", rec.display());
    }
}

/// `--float`: the float model's output per frame equals the golden float run, the difference is
/// the deployed output minus it, and its pose is published beside the deployed one.
#[test]
fn the_float_model_runs_beside_the_deployed_network() {
    let float_path = project_root().join("examples/frontnet-160x32/model.float.json");
    let float = frontnet_compiler::front::load_model(&float_path, &ImportOptions::default()).unwrap();
    let out = out_file("float");
    let opts = ReplayOptions {
        float: Some(float.clone()),
        truth: Some("/truth".into()),
        truth_tolerance_ns: 50_000_000,
        ..defaults()
    };
    let s = replay(&fixture("replay/foxglove_raw_protobuf.mcap"), &out, &opts).unwrap();
    let (frames, _) = expected_frames();
    let compared = messages(&out, "/frontnet/float");
    let deployed = messages(&out, "/frontnet/output");
    assert_eq!((compared.len(), messages(&out, "/frontnet/float/pose").len()), (3, 3));
    let mut mean = [0.0; 4];
    for (k, f) in frames.iter().enumerate() {
        let x = frontnet_runtime_host::Activation {
            dtype: frontnet_ir::DType::F32,
            shape: vec![96, 160, 1],
            values: frontnet_runtime_host::Values::Float(f.iter().map(|&p| f32::from(p)).collect()),
        };
        let golden: Vec<f64> = frontnet_runtime_host::run(&float, &[x]).unwrap().outputs[0].to_f64();
        let got: Vec<f64> = serde_json::from_value(compared[k].1["output"].clone()).unwrap();
        assert_eq!(got, golden, "frame {k}");
        let int: Vec<f64> = serde_json::from_value(deployed[k].1["output"].clone()).unwrap();
        let diff: Vec<f64> = serde_json::from_value(compared[k].1["difference"].clone()).unwrap();
        for i in 0..4 {
            assert_eq!(diff[i], int[i] - golden[i], "frame {k} output {i}");
            mean[i] += diff[i].abs() / 3.0;
        }
    }
    let f = s.float.unwrap();
    for i in 0..4 {
        assert!((f.mean_abs_difference[i] - mean[i]).abs() < 1e-12, "{:?} {mean:?}", f.mean_abs_difference);
    }
    assert_eq!(f.truth.unwrap().matched, 3);
    // A float model of another input size is refused by name.
    let other = project_root().join("examples/frontnet-80x32/model.float.json");
    let other = frontnet_compiler::front::load_model(&other, &ImportOptions::default()).unwrap();
    let err = replay(
        &fixture("replay/foxglove_raw_protobuf.mcap"),
        &out_file("float-bad"),
        &ReplayOptions { float: Some(other), ..defaults() },
    )
    .unwrap_err();
    assert!(err.contains("--float") && err.contains("[48, 80, 1]"), "{err}");
}

#[test]
fn bad_recordings_are_named_errors_and_leave_nothing_behind() {
    let out = out_file("bad");
    let check = |recording: &Path, opts: &ReplayOptions, says: &str| {
        let err = replay(recording, &out, opts).expect_err("an error");
        assert!(err.contains(says), "expected '{says}' in: {err}");
        assert!(!out.exists(), "{err}: a half-written output");
        let dir = out.parent().unwrap();
        assert!(!std::fs::read_dir(dir).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().contains("partial")));
    };
    check(&project_root().join("Cargo.toml"), &defaults(), "MCAP");
    let whole = std::fs::read(fixture("replay/ros2_image.mcap")).unwrap();
    let cut = scratch("replay", "truncated").join("cut.mcap");
    std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
    check(&cut, &defaults(), "MCAP");
    // A record length that overflows inside a chunk (libFuzzer; mcap's in-memory reader
    // panicked on it): past the record limit, before anything is allocated.
    check(
        &project_root().join("fuzz/corpus/mcap/regression-record-length-past-chunk.mcap"),
        &defaults(),
        "length exceeds limit",
    );
    let rec = fixture("replay/ros2_image.mcap");
    check(&rec, &ReplayOptions { topic: Some("/status".into()), ..defaults() }, "no image topic '/status'");
    // A frame that does not fit names the topic, the sequence and both sizes.
    let crop = ReplayOptions { crop: Some([0, 0, 80, 48]), ..defaults() };
    check(&rec, &crop, "topic /camera/image_raw sequence 0");
    check(&rec, &crop, "80x48, the network's input 'image' is 160x96");
    // --skip-bad goes on and counts them; with every frame skipped there is nothing to write.
    check(&rec, &ReplayOptions { skip_bad: true, ..crop }, "no frame replayed: all 3 were skipped");
}

/// Ground truth in the three pose formats (foxglove.PoseInFrame in protobuf from the Foxglove SDK
/// and in JSON from the mcap library, geometry_msgs/msg/PoseStamped in CDR from
/// mcap-ros2-support), 5 ms after each frame: every frame matched, one error message each, and
/// MAE and R² as computed here from `run`'s poses and the true ones.
#[test]
fn ground_truth_in_every_pose_format_gives_the_papers_summary() {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("replay/frames.json")).unwrap()).unwrap();
    let truth: Vec<Vec<f64>> = v["truth"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect();
    let (frames, _) = expected_frames();
    let graph = load(&model(), &ImportOptions::default());
    let predicted: Vec<Vec<f64>> = frames
        .iter()
        .map(|f| {
            let x = frontnet_runtime_host::Activation {
                dtype: frontnet_ir::DType::U8,
                shape: vec![96, 160, 1],
                values: frontnet_runtime_host::Values::Int(f.iter().map(|&p| i64::from(p)).collect()),
            };
            frontnet_runtime_host::run(&graph, &[x]).unwrap().outputs[0].to_f64()
        })
        .collect();
    let wrap = |d: f64| (d + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    let mae: Vec<f64> = (0..4)
        .map(|k| {
            let e = |i: usize| predicted[i][k] - truth[i][k];
            (0..3).map(|i| if k == 3 { wrap(e(i)).abs() } else { e(i).abs() }).sum::<f64>() / 3.0
        })
        .collect();
    for (name, topic) in [
        ("foxglove_raw_protobuf", "/camera/image"),
        ("foxglove_raw_json", "/camera/rgb"),
        ("ros2_image", "/camera/image_raw"),
    ] {
        let out = out_file(&format!("truth-{name}"));
        let opts = ReplayOptions {
            topic: Some(topic.into()),
            truth: Some("/truth".into()),
            truth_tolerance_ns: 10_000_000,
            ..defaults()
        };
        let s = replay(&fixture(&format!("replay/{name}.mcap")), &out, &opts).unwrap_or_else(|e| panic!("{name}: {e}"));
        let t = s.truth.expect("a truth summary");
        assert_eq!(t.matched, 3, "{name}");
        for (k, (ours, here)) in t.mae.iter().zip(&mae).enumerate() {
            let ours = ours.expect("an MAE");
            assert!((ours - here).abs() < 1e-9, "{name} axis {k}: MAE {ours} vs {here}");
        }
        assert_eq!(messages(&out, "/frontnet/error").len(), 3, "{name}");
        // 5 ms apart and a 1 ms tolerance: nothing matches.
        let strict = ReplayOptions { truth_tolerance_ns: 1_000_000, ..opts };
        assert_eq!(replay(&fixture(&format!("replay/{name}.mcap")), &out, &strict).unwrap().truth.unwrap().matched, 0);
    }
    let err = replay(
        &fixture("replay/ros2_image.mcap"),
        &out_file("truth-bad"),
        &ReplayOptions { truth: Some("/status".into()), ..defaults() },
    )
    .unwrap_err();
    assert!(err.contains("std_msgs/msg/String") && err.contains("/status"), "{err}");
}

/// A float model replays too (the golden float interpreter), without a target profile, as the
/// tiler does not deploy it.
#[test]
fn a_float_model_replays_without_a_profile() {
    let loaded = frontnet_compiler::front::load_model_or_plan(
        &project_root().join("examples/frontnet-160x32/model.float.json"),
        &ImportOptions::default(),
    )
    .unwrap();
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let out = out_file("float");
    let s = frontnet_compiler::replay::replay(loaded, &fixture("replay/ros2_image.mcap"), &out, &defaults(), &target)
        .unwrap();
    assert_eq!(s.frames, 3);
    assert_eq!(messages(&out, "/frontnet/pose").len(), 3);
    assert!(messages(&out, "/frontnet/profile").is_empty());
}

/// What Foxglove shows: with --truth, the truth beside the prediction as PoseInFrame on its own
/// topic (and in /tf); the plan and the report attached; the model, policy and operating point
/// in the metadata; the profile's totals the report's; no channel declared that holds nothing.
#[test]
fn the_output_carries_the_truth_the_plan_and_no_empty_channel() {
    let out = out_file("foxglove");
    let rec = fixture("replay/foxglove_raw_protobuf.mcap");
    let opts = ReplayOptions {
        topic: Some("/camera/image".into()),
        truth: Some("/truth".into()),
        truth_tolerance_ns: 10_000_000,
        ..defaults()
    };
    replay(&rec, &out, &opts).unwrap();
    let (predicted, truth) = (messages(&out, "/frontnet/pose"), messages(&out, "/frontnet/truth/pose"));
    assert_eq!((predicted.len(), truth.len()), (3, 3));
    let (_, frames) = expected_frames();
    for ((t, p), (u, q)) in predicted.iter().zip(&truth) {
        assert_eq!(t, u, "truth and prediction at the frame's log time");
        assert!(frames.contains(t));
        assert!(p["pose"]["position"]["x"].is_f64() && q["pose"]["position"]["x"].is_f64());
    }
    let children: Vec<String> =
        messages(&out, "/tf").iter().map(|(_, m)| m["child_frame_id"].as_str().unwrap().to_string()).collect();
    assert!(children.contains(&"frontnet_truth".to_string()) && children.contains(&"frontnet_subject".to_string()));
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("an indexed summary");
    let names: Vec<&str> = summary.attachment_indexes.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["plan.json", "report.json"]);
    let plan = summary.attachment_indexes.iter().find(|a| a.name == "plan.json").unwrap();
    let attached = mcap::read::attachment(&bytes, plan).unwrap();
    let plan = frontnet_ir::plan::from_plan_json(std::str::from_utf8(&attached.data).unwrap()).unwrap();
    assert_eq!(plan.model, "frontnet-160x32");
    let report = summary.attachment_indexes.iter().find(|a| a.name == "report.json").unwrap();
    let report: serde_json::Value =
        serde_json::from_slice(&mcap::read::attachment(&bytes, report).unwrap().data).unwrap();
    let (_, profile) = &messages(&out, "/frontnet/profile")[0];
    assert_eq!(profile["cycles"], report["totals"]["cycles"], "the profile's total is the report's");
    let metadata = mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .filter_map(|r| match r {
            Ok(mcap::records::Record::Metadata(m)) => Some(m),
            _ => None,
        })
        .find(|m| m.name == "frontnet")
        .unwrap();
    for key in ["model", "policy", "target", "fc_mhz", "cl_mhz", "vdd_mv"] {
        assert!(metadata.metadata.contains_key(key), "no {key} in the metadata");
    }
    // Without --truth (or --float) no error, truth or float channel is declared.
    replay(&rec, &out, &ReplayOptions { topic: Some("/camera/image".into()), ..defaults() }).unwrap();
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let topics: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
    for absent in ["/frontnet/error", "/frontnet/truth/pose", "/frontnet/float", "/frontnet/float/pose"] {
        assert!(!topics.contains(&absent), "{absent} declared: {topics:?}");
    }
}

/// The camera's own header goes through: each message's timestamp is the source message's
/// (not its log time) and the republished input keeps the source's frame_id; the MCAP log
/// time, by which truth is matched, stays the source's log time.
#[test]
fn source_header_timestamps_and_frame_ids_are_kept() {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("replay/frames.json")).unwrap()).unwrap();
    let (frames, _) = expected_frames();
    let (w, h) = (v["width"].as_u64().unwrap(), v["height"].as_u64().unwrap());
    let rec = scratch("replay", "stamped-recording").join("stamped.mcap");
    let mut writer =
        mcap::WriteOptions::new().create(std::io::BufWriter::new(std::fs::File::create(&rec).unwrap())).unwrap();
    let schema = writer.add_schema("foxglove.RawImage", "jsonschema", b"{}").unwrap();
    let channel = writer.add_channel(schema, "/himax", "json", &Default::default()).unwrap();
    // Exposure stamps 40 ms before the log times, on the epoch scale; one message without a header.
    let stamps = [Some((1_700_000_000u64, 5u64)), Some((1_700_000_000, 33_333_338)), None];
    for (k, (pixels, stamp)) in frames.iter().zip(stamps).enumerate() {
        let mut msg = serde_json::json!({"width": w, "height": h, "encoding": "mono8", "step": w,
            "data": base64::engine::general_purpose::STANDARD.encode(pixels)});
        if let Some((sec, nsec)) = stamp {
            msg["timestamp"] = serde_json::json!({"sec": sec, "nsec": nsec});
            msg["frame_id"] = "himax_optical".into();
        }
        let log_time = 5_000_000_000 + k as u64 * 33_333_333;
        let header =
            mcap::records::MessageHeader { channel_id: channel, sequence: k as u32, log_time, publish_time: log_time };
        writer.write_to_known_channel(&header, msg.to_string().as_bytes()).unwrap();
    }
    writer.finish().unwrap();
    drop(writer);
    let out = out_file("stamped");
    replay(&rec, &out, &defaults()).unwrap();
    let input = messages(&out, "/frontnet/input");
    let pose = messages(&out, "/frontnet/pose");
    assert_eq!((input.len(), pose.len()), (3, 3));
    for (k, ((log_in, img), (log_pose, p))) in input.iter().zip(&pose).enumerate() {
        let log_time = 5_000_000_000 + k as u64 * 33_333_333;
        assert_eq!((*log_in, *log_pose), (log_time, log_time), "frame {k}: the source's log time");
        let (stamp, frame) = match stamps[k] {
            Some((sec, nsec)) => (serde_json::json!({"sec": sec, "nsec": nsec}), "himax_optical"),
            None => (serde_json::json!({"sec": log_time / 1_000_000_000, "nsec": log_time % 1_000_000_000}), "camera"),
        };
        assert_eq!(img["timestamp"], stamp, "frame {k}: the input's timestamp");
        assert_eq!(p["timestamp"], stamp, "frame {k}: the pose's timestamp");
        assert_eq!(img["frame_id"], frame, "frame {k}: the input's frame_id");
        assert_eq!(p["frame_id"], "drone", "frame {k}: the pose stays in --frame-id");
    }
}

/// `--encoding protobuf`: the Foxglove-typed topics in protobuf with Foxglove's schemas (a
/// FileDescriptorSet each), frontnet's own in JSON; the same images and poses as the JSON file,
/// in a smaller file.
#[test]
fn protobuf_output_carries_the_same_frames_and_poses_in_less_space() {
    use frontnet_compiler::replay::write::Encoding;
    let rec = fixture("replay/foxglove_raw_protobuf.mcap");
    let base = ReplayOptions {
        topic: Some("/camera/image".into()),
        truth: Some("/truth".into()),
        truth_tolerance_ns: 10_000_000,
        ..defaults()
    };
    let (json_out, proto_out) = (out_file("encoding-json"), out_file("encoding-protobuf"));
    replay(&rec, &json_out, &base).unwrap();
    replay(&rec, &proto_out, &ReplayOptions { encoding: Encoding::Protobuf, ..base }).unwrap();
    let bytes = std::fs::read(&proto_out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("an indexed summary");
    for channel in summary.channels.values() {
        let schema = channel.schema.as_ref().unwrap();
        let protobuf = schema.name.starts_with("foxglove.");
        let (want_channel, want_schema) = if protobuf { ("protobuf", "protobuf") } else { ("json", "jsonschema") };
        assert_eq!(
            (channel.message_encoding.as_str(), schema.encoding.as_str()),
            (want_channel, want_schema),
            "{}",
            channel.topic
        );
    }
    let (_, frames) = expected_frames();
    let by_topic = |topic: &str| -> Vec<(u64, String, Vec<u8>)> {
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == topic)
            .map(|m| (m.log_time, m.channel.schema.as_ref().unwrap().name.clone(), m.data.to_vec()))
            .collect()
    };
    let images = by_topic("/frontnet/input");
    let json_images = messages(&json_out, "/frontnet/input");
    assert_eq!(images.len(), 3);
    for ((t, schema, data), (u, j)) in images.iter().zip(&json_images) {
        assert_eq!(t, u);
        assert!(frames.contains(t));
        let (img, header) = frontnet_compiler::replay::decode::decode(schema, "protobuf", data).unwrap();
        let pixels = base64::engine::general_purpose::STANDARD.decode(j["data"].as_str().unwrap()).unwrap();
        assert_eq!(img.pixels, pixels, "the same frame at {t}");
        assert_eq!(header.frame_id, j["frame_id"].as_str().unwrap());
        let stamp = j["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000 + j["timestamp"]["nsec"].as_u64().unwrap();
        assert_eq!(header.stamp_ns, Some(stamp));
    }
    for topic in ["/frontnet/pose", "/frontnet/truth/pose"] {
        let poses = by_topic(topic);
        let json_poses = messages(&json_out, topic);
        assert_eq!(poses.len(), 3, "{topic}");
        for ((_, schema, data), (_, j)) in poses.iter().zip(&json_poses) {
            let p = frontnet_compiler::replay::truth::decode_pose(schema, "protobuf", data).unwrap();
            let q = frontnet_compiler::replay::truth::decode_pose(schema, "json", j.to_string().as_bytes()).unwrap();
            assert_eq!(p, q, "{topic}: the same pose in both encodings");
        }
    }
    assert_eq!(by_topic("/tf").len(), 6, "a transform for the prediction and one for the truth per frame");
    let output = messages(&proto_out, "/frontnet/output");
    assert_eq!(output, messages(&json_out, "/frontnet/output"), "frontnet's own topics stay JSON");
    let (json_len, proto_len) = (std::fs::metadata(&json_out).unwrap().len(), bytes.len() as u64);
    assert!(proto_len < json_len, "protobuf {proto_len} B, JSON {json_len} B");
}

//! The AI-deck application (`--app aideck`) off the chip: five camera frames through the
//! emitted application on the host (`make aideck-host`) and on RV32 under QEMU (`make
//! aideck-qemu`), for each shipped model. The UART stream decodes to one pose per frame, in
//! order, with increasing timestamps, equal bit for bit (float32) to `run`'s dequantized output
//! on the frame as the AI-deck preprocessing crops it (computed here independently); the shim's
//! timeline shows frame N+1 captured while frame N runs.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

use frontnet_backends::c::CBackend;
use frontnet_backends::c::aideck::AideckApp;
use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::PlanOptions;
use frontnet_tests::*;

fn scratch(name: &str) -> PathBuf {
    frontnet_tests::scratch("aideck", name)
}

fn pgm(w: usize, h: usize, pixels: &[u8]) -> Vec<u8> {
    [format!("P5\n{w} {h}\n255\n").as_bytes(), pixels].concat()
}

/// The 160x96 pixels of a reference image.
fn reference_pixels(name: &str) -> Vec<u8> {
    let bytes = std::fs::read(reference(&format!("pulp-frontnet/images/{name}.160x96.pgm"))).unwrap();
    bytes[bytes.len() - 160 * 96..].to_vec()
}

/// The camera's side, pixels (the target file's `aideck_camera_px`).
fn camera_side() -> usize {
    frontnet_compiler::target::builtin("gap8").unwrap().figures.aideck_camera_px as usize
}

/// The application as `--app aideck` configures it from the target file, with these clocks,
/// voltage and UART.
fn app(fc_hz: u32, cl_hz: u32, vdd_mv: u32, uart_baud: u32, uart_v2: bool) -> AideckApp {
    let t = frontnet_compiler::target::builtin("gap8").unwrap();
    AideckApp {
        camera_px: t.figures.aideck_camera_px,
        field_origin_px: t.figures.aideck_field_origin_px,
        field_side_px: t.figures.aideck_field_side_px,
        replaces_bytes: t.figures.app_example_main_bytes,
        fc_hz,
        cl_hz,
        vdd_mv,
        uart_baud,
        uart_v2,
    }
}

/// The folder `-o DIR --app aideck` writes: planned by the compile driver with the app's backend
/// (so its L2 reservation holds the app's buffers), then emitted.
fn emit_app(graph: &frontnet_ir::Graph, app: AideckApp, dir: &Path) -> Result<(), String> {
    let backend = CBackend::with_app(app);
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let plan = frontnet_compiler::compile::compile(
        graph,
        &target,
        &PlanOptions::default(),
        Some(&backend),
        Default::default(),
    )
    .map_err(|e| e.to_string())?;
    frontnet_compiler::emit::write_folder(&backend, &plan, dir).map(|_| ()).map_err(|e| e.to_string())
}

/// A 162x162 camera frame holding `image` (160x96) at (1, 1), the rest a pattern.
fn camera_frame(image: &[u8], k: usize) -> Vec<u8> {
    let [w, h] = [camera_side(), camera_side()];
    let mut f: Vec<u8> = (0..w * h).map(|i| ((i * 7 + k * 31) % 256) as u8).collect();
    for y in 0..96 {
        f[(y + 1) * w + 1..(y + 1) * w + 161].copy_from_slice(&image[y * 160..(y + 1) * 160]);
    }
    f
}

/// The network input of a camera frame as the preset defines it: the 160-wide field from (1, 1),
/// `scale`x`scale` blocks averaged (rounding down).
fn preprocess(frame: &[u8], [h, w]: [usize; 2], scale: usize) -> Vec<u8> {
    let stride = camera_side();
    let mut out = Vec::with_capacity(h * w);
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0u32;
            for dy in 0..scale {
                for dx in 0..scale {
                    sum += u32::from(frame[(1 + y * scale + dy) * stride + 1 + x * scale + dx]);
                }
            }
            out.push((sum / (scale * scale) as u32) as u8);
        }
    }
    out
}

fn make(dir: &Path, target: &str, frames: &[PathBuf], uart: &Path) -> String {
    let list: Vec<String> = frames.iter().map(|p| p.display().to_string()).collect();
    let out = Command::new("make")
        .args(["-s", target, &format!("FRAMES={}", list.join(" ")), &format!("UART={}", uart.display())])
        .current_dir(dir)
        .output()
        .unwrap();
    let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "make {target} in {}: {said}", dir.display());
    said
}

test_per_case! { application_sends_poses_frame_by_frame;
    the_160x32_application_sends_poses_frame_by_frame_on_host_and_qemu: "160x32",
    #[ignore = "full tier (scripts/test-full.sh); CI runs the other models"]
    the_160x16_application_sends_poses_frame_by_frame_on_host_and_qemu: "160x16",
    #[ignore = "full tier (scripts/test-full.sh); CI runs the other models"]
    the_80x32_application_sends_poses_frame_by_frame_on_host_and_qemu: "80x32",
}

fn application_sends_poses_frame_by_frame(v: &str) {
    let images = ["sample-87", "himax-test0", "himax-test13", "himax-test5000", "sample-87"];
    let app = app(250_000_000, 175_000_000, 1200, 115_200, true);
    let model = project_root().join(format!("examples/frontnet-{v}/model.json"));
    let graph = load(&model, &ImportOptions::default());
    let input = graph.tensor(&graph.inputs[0]).unwrap();
    let (hw, scale) = ([input.shape[0], input.shape[1]], 160 / input.shape[1]);
    let dir = scratch(v);
    emit_app(&graph, app, &dir).unwrap();
    let mut frames = Vec::new();
    let mut expected = Vec::new();
    for (k, name) in images.iter().enumerate() {
        // The last frame flipped, so that no two neighbours are alike.
        let mut pixels = reference_pixels(name);
        if k == 4 {
            pixels.reverse();
        }
        let frame = camera_frame(&pixels, k);
        let path = dir.join(format!("camera{k}.pgm"));
        std::fs::write(&path, pgm(camera_side(), camera_side(), &frame)).unwrap();
        frames.push(path);
        let net_in = dir.join(format!("input{k}.pgm"));
        std::fs::write(&net_in, pgm(hw[1], hw[0], &preprocess(&frame, hw, scale))).unwrap();
        let golden = frontnet_compiler::run::summarize(&graph, &run(&graph, &net_in));
        expected.push(golden.output.iter().map(|&o| o as f32).collect::<Vec<f32>>());
    }
    for build in ["aideck-host", "aideck-qemu"] {
        let uart = dir.join(format!("{build}.bin"));
        let said = make(&dir, build, &frames, &uart);
        let timeline =
            if build == "aideck-qemu" { std::fs::read_to_string(dir.join("aideck_qemu.log")).unwrap() } else { said };
        let decoded = frontnet_compiler::uart::decode(&std::fs::read(&uart).unwrap());
        assert_eq!((decoded.skipped_bytes, decoded.truncated), (0, 0), "{v} {build}");
        assert_eq!(decoded.poses.len(), images.len(), "{v} {build}: one message per frame");
        let mut last = None;
        for (k, (p, e)) in decoded.poses.iter().zip(&expected).enumerate() {
            let got = [p.x, p.y, p.z, p.phi];
            assert_eq!(got.map(f32::to_bits), [e[0], e[1], e[2], e[3]].map(f32::to_bits), "{v} {build} frame {k}");
            let t = p.timestamp_us.expect("a v2 message");
            assert!(last.is_none_or(|l| t > l), "{v} {build}: timestamps {last:?} then {t}");
            last = Some(t);
        }
        // Frame k+1's capture is queued before frame k goes to the cluster, and lands after.
        let at = |needle: &str| timeline.find(needle).unwrap_or_else(|| panic!("{v} {build}: no '{needle}'"));
        for k in 0..images.len() - 1 {
            let queued = at(&format!("capture queued, frame {}\n", k + 1));
            let started = at(&format!("cluster: task started, frame {k}\n"));
            let done = at(&format!("cluster: task done, frame {k}\n"));
            let landed = at(&format!("frame captured, frame {} ", k + 1));
            assert!(queued < started && done < landed, "{v} {build}: no overlap at frame {k}:\n{timeline}");
        }
    }
}

/// The v1 message (no timestamp), and a model the preset cannot feed (PenguiNet_32, a 160x96
/// grey network with a dequantized 4-value output, can be: it is Frontnet's predecessor).
#[test]
fn the_v1_message_and_an_unfit_model_are_handled() {
    let graph = load(&project_root().join("examples/frontnet-80x32/model.json"), &ImportOptions::default());
    let app = app(100_000_000, 100_000_000, 1000, 9600, false);
    let dir = scratch("v1");
    emit_app(&graph, app.clone(), &dir).unwrap();
    let frame = camera_frame(&reference_pixels("himax-test13"), 0);
    let path = dir.join("camera.pgm");
    std::fs::write(&path, pgm(camera_side(), camera_side(), &frame)).unwrap();
    let uart = dir.join("uart.bin");
    make(&dir, "aideck-host", &[path.clone(), path], &uart);
    let bytes = std::fs::read(&uart).unwrap();
    assert_eq!(bytes.len(), 2 * 20);
    assert_eq!(&bytes[..4], &[0x90, 0x19, 0x08, 0x31]);
    let decoded = frontnet_compiler::uart::decode(&bytes);
    assert!(decoded.poses.iter().all(|p| p.version == 1 && p.timestamp_us.is_none()));

    // A 3-channel 9x9 input: not a crop of the grey camera frame.
    let other = load(&fixture("synthetic/integer_ops.onnx"), &ImportOptions::default());
    let err = emit_app(&other, app, &scratch("unfit")).unwrap_err();
    assert!(err.contains("--app aideck"), "{err}");
}

/// The README's AI-deck commands on the shipped camera frame: `examples/sample-87.162x162.pgm`
/// (a PGM with a comment line, as scripts/make_aideck_frame.py writes it) holds the shipped
/// sample at the field's origin, and the application's pose for it is `run`'s on the sample.
#[test]
fn the_shipped_camera_frame_gives_the_samples_pose() {
    let frame_file = project_root().join("examples/sample-87.162x162.pgm");
    let sample = project_root().join("examples/frontnet-160x32/sample-87.pgm");
    let bytes = std::fs::read(&frame_file).unwrap_or_else(|e| panic!("{}: {e}", frame_file.display()));
    assert!(bytes.starts_with(b"P5\n#"), "the shipped frame keeps its comment line");
    let side = camera_side();
    let pixels = &bytes[bytes.len() - side * side..];
    let sample_bytes = std::fs::read(&sample).unwrap();
    let sample_pixels = &sample_bytes[sample_bytes.len() - 160 * 96..];
    for y in 0..96 {
        assert_eq!(
            &pixels[(y + 1) * side + 1..(y + 1) * side + 161],
            &sample_pixels[y * 160..(y + 1) * 160],
            "row {y}"
        );
    }
    let graph = load(&project_root().join("examples/frontnet-160x32/model.json"), &ImportOptions::default());
    let dir = scratch("shipped-frame");
    emit_app(&graph, app(250_000_000, 175_000_000, 1200, 115_200, true), &dir).unwrap();
    let uart = dir.join("uart.bin");
    make(&dir, "aideck-host", &[frame_file], &uart);
    let decoded = frontnet_compiler::uart::decode(&std::fs::read(&uart).unwrap());
    assert_eq!(decoded.poses.len(), 1);
    let golden = frontnet_compiler::run::summarize(&graph, &run(&graph, &sample));
    let p = &decoded.poses[0];
    let expected: Vec<u32> = golden.output.iter().map(|&o| (o as f32).to_bits()).collect();
    assert_eq!([p.x, p.y, p.z, p.phi].map(f32::to_bits).to_vec(), expected);
}

//! Hostile inputs and outputs, as a user's mistakes or a damaged file make them: each runs the
//! binary under a 1 GiB address-space limit and must end with a named error and exit status 1
//! (or the right answer), never a crash, a hang, a huge allocation or a destroyed file. The
//! crafted inputs are tests/fixtures/hostile (made by scripts/make_hostile_fixtures.py).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The address space each run may use: far below what the crafted inputs once allocated.
const ADDRESS_SPACE_KIB: u64 = 1 << 20;
/// Longer than any of these runs takes (under a second each); only a hang reaches it.
const HANG_GUARD: Duration = Duration::from_secs(60);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn hostile(name: &str) -> String {
    let p = root().join("tests/fixtures/hostile").join(name);
    assert!(p.exists(), "missing fixture {} (scripts/make_hostile_fixtures.py makes it)", p.display());
    p.to_str().unwrap().to_string()
}

fn fixture(rel: &str) -> String {
    let p = root().join("tests/fixtures").join(rel);
    assert!(p.exists(), "missing fixture {}", p.display());
    p.to_str().unwrap().to_string()
}

fn model() -> String {
    root().join("examples/frontnet-160x32/model.json").to_str().unwrap().to_string()
}

fn scratch(test: &str) -> PathBuf {
    let run_root = std::env::var_os("FRONTNET_TEST_SCRATCH").map(PathBuf::from).unwrap_or_else(|| {
        let run = std::env::var("NEXTEST_RUN_ID").unwrap_or_else(|_| format!("pid-{}", std::process::id()));
        root().join("target/test-scratch").join(run)
    });
    let dir = run_root.join(format!("hostile-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the binary with `args` under the address-space limit, stdout to `stdout` (a path) or
/// captured; killed (and failed) if it outlives the hang guard.
fn limited_to(args: &[&str], stdout: Option<&str>) -> Output {
    let bin = env!("CARGO_BIN_EXE_frontnet-compile");
    let script = match stdout {
        Some(path) => format!("ulimit -v {ADDRESS_SPACE_KIB} && exec \"$0\" \"$@\" > {path}"),
        None => format!("ulimit -v {ADDRESS_SPACE_KIB} && exec \"$0\" \"$@\""),
    };
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(bin)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > HANG_GUARD {
            let _ = child.kill();
            panic!("{args:?} still ran after {HANG_GUARD:?}: it hangs");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn limited(args: &[&str]) -> Output {
    limited_to(args, None)
}

/// The run failed with status 1 and an error naming every needle, and did not panic.
fn named_error(args: &[&str], needles: &[&str]) {
    let o = limited(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: status {:?}: {err}", o.status.code());
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: the error does not say '{n}': {err}");
    }
}

#[test]
fn crafted_recordings_are_named_errors_in_bounded_memory() {
    let out = scratch("recordings").join("out.mcap");
    let out = out.to_str().unwrap();
    let model = model();
    let model = model.as_str();
    for extra in [&[][..], &["--no-crc-check"][..]] {
        let run = |rec: &str, needles: &[&str]| {
            let args: Vec<&str> =
                ["replay", model, rec, "-o", out].iter().copied().chain(extra.iter().copied()).collect();
            named_error(&args, needles);
        };
        // A chunk declaring 2^40 and 16 GiB once decompressed (224 B files).
        run(&hostile("mcap-chunk-2e40.mcap"), &["mcap-chunk-2e40.mcap", "MCAP read error"]);
        run(&hostile("mcap-chunk-16gib.mcap"), &["mcap-chunk-16gib.mcap", "MCAP read error"]);
        // Records whose strings declare gigabytes (libFuzzer): checked before mcap's parser
        // reserves them.
        for found in ["regression-schema-name-length-4gib.mcap", "regression-header-string-length.mcap"] {
            let p = root().join("fuzz/corpus/mcap").join(found);
            run(p.to_str().unwrap(), &[found, "MCAP"]);
        }
        // A JPEG whose header claims 65500x65500: refused from its header, before decoding.
        run(&hostile("mcap-jpeg-65500.mcap"), &["sequence 0", "65500x65500"]);
    }
    assert!(!Path::new(out).exists(), "a failed replay left an output");
    let skipping = ["replay", model, &hostile("mcap-jpeg-65500.mcap"), "-o", out, "--skip-bad"];
    named_error(&skipping, &["no frame replayed: all 1 were skipped", "65500x65500"]);
    // A truth message `{}` is not the pose (0, 0, 0).
    let truth = ["replay", model, &hostile("mcap-truth-empty.mcap"), "-o", out, "--truth", "/truth"];
    named_error(&truth, &["truth topic /truth sequence 0", "no number at pose"]);
}

/// The byte ranges of the compressed records of every chunk of an MCAP file (its records walked
/// as the specification lays them out).
fn chunk_records(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let (mut at, mut chunks) = (8, Vec::new());
    let u64_at = |k: usize| u64::from_le_bytes(bytes[k..k + 8].try_into().unwrap()) as usize;
    while at + 9 <= bytes.len() {
        let (op, len) = (bytes[at], u64_at(at + 1));
        let body = at + 9;
        if op == 0x06 {
            let compression_len = u32::from_le_bytes(bytes[body + 28..body + 32].try_into().unwrap()) as usize;
            let records_len_at = body + 32 + compression_len;
            let start = records_len_at + 8;
            chunks.push(start..start + u64_at(records_len_at));
        }
        if op == 0x02 {
            break;
        }
        at = body + len;
    }
    chunks
}

#[test]
fn a_flipped_bit_in_any_chunk_of_a_foxglove_sdk_recording_is_an_error() {
    let dir = scratch("crc");
    let original = std::fs::read(fixture("replay/foxglove_raw_protobuf.mcap")).unwrap();
    let chunks = chunk_records(&original);
    assert!(!chunks.is_empty(), "the Foxglove SDK recording has no chunks");
    let out = dir.join("out.mcap");
    for (k, range) in chunks.iter().enumerate() {
        for at in [range.start, range.start + range.len() / 2, range.end - 1] {
            let mut damaged = original.clone();
            damaged[at] ^= 0x10;
            let path = dir.join(format!("chunk{k}-{at}.mcap"));
            std::fs::write(&path, &damaged).unwrap();
            let args =
                ["replay", &model(), path.to_str().unwrap(), "-o", out.to_str().unwrap(), "--topic", "/camera/image"];
            named_error(&args, &["MCAP read error"]);
        }
    }
    assert!(!out.exists());
}

#[test]
fn special_files_are_refused_by_name_not_read() {
    let dir = scratch("special");
    named_error(&["/dev/zero"], &["/dev/zero", "character device"]);
    named_error(&["run", &model(), "--input", "/dev/zero"], &["/dev/zero", "character device"]);
    named_error(&["uart-decode", "/dev/zero"], &["character device"]);
    // A FIFO named like a frame in a replay folder: a frame that does not decode, never a hang.
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::copy(root().join("examples/frontnet-160x32/sample-87.pgm"), frames.join("a.pgm")).unwrap();
    let fifo = frames.join("b.pgm");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo (coreutils) runs");
    assert!(made.success(), "mkfifo failed");
    let out = dir.join("out.mcap");
    let args = ["replay", &model(), frames.to_str().unwrap(), "-o", out.to_str().unwrap()];
    named_error(&args, &["b.pgm", "FIFO"]);
    let skip: Vec<&str> = args.iter().copied().chain(["--skip-bad", "--format", "json"]).collect();
    let o = limited(&skip);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((summary["frames"].as_u64(), summary["skipped"].as_u64()), (Some(1), Some(1)));
}

#[test]
fn outputs_never_replace_an_input_or_a_device() {
    let dir = scratch("outputs");
    let m = dir.join("model.json");
    std::fs::copy(model(), &m).unwrap();
    let rec = dir.join("rec.mcap");
    std::fs::copy(fixture("replay/foxglove_raw_protobuf.mcap"), &rec).unwrap();
    let (m, rec) = (m.to_str().unwrap(), rec.to_str().unwrap());
    let before = (std::fs::read(m).unwrap(), std::fs::read(rec).unwrap());
    named_error(&["plan", m, "-o", m], &["is the input"]);
    named_error(&["import", m, "-o", m], &["is the input"]);
    named_error(&["replay", m, rec, "-o", rec, "--topic", "/camera/image"], &["is the input"]);
    let alias = dir.join("alias.mcap");
    std::os::unix::fs::symlink(rec, &alias).unwrap();
    named_error(&["replay", m, rec, "-o", alias.to_str().unwrap(), "--topic", "/camera/image"], &["is the input"]);
    named_error(&["plan", m, "-o", "/dev/null"], &["character device", "not replaced"]);
    assert_eq!((std::fs::read(m).unwrap(), std::fs::read(rec).unwrap()), before, "an input changed");
    // `run --dump-dir` beside its own input: the DORY dump's input.txt would replace it.
    let first = dir.join("first");
    let sample = root().join("examples/frontnet-160x32/sample-87.pgm");
    let o = limited(&["run", m, "--input", sample.to_str().unwrap(), "--dump-dir", first.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let frame = dir.join("input.txt");
    std::fs::rename(first.join("input.txt"), &frame).unwrap();
    let text = std::fs::read(&frame).unwrap();
    named_error(
        &["run", m, "--input", frame.to_str().unwrap(), "--dump-dir", dir.to_str().unwrap()],
        &["is the input"],
    );
    assert_eq!(std::fs::read(&frame).unwrap(), text);
    // An option checked late used to fail after the whole folder was written.
    let folder = dir.join("out");
    named_error(&[m, "-o", folder.to_str().unwrap(), "--fc-mhz", "0"], &["FC 0 MHz"]);
    assert!(!folder.exists(), "a failed -o DIR wrote the folder");
    // A budget above the chip's memory is refused with the physical figure.
    named_error(&[m, "--l1-budget", "4294967295"], &["--l1-budget", "52736 B"]);
    // Conflicting options: a usage error (clap's status 2), nothing run.
    let o = limited(&["replay", m, rec, "-o", "x.mcap", "--preset", "aideck", "--scale", "2"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && err.contains("--preset") && err.contains("--scale"), "{err}");
}

#[test]
fn a_full_stdout_is_an_error_and_a_closed_one_is_not() {
    for args in [&[model().as_str()][..], &["--help"][..], &["uart-decode", &hostile("uart-bare-headers.bin")][..]] {
        let o = limited_to(args, Some("/dev/full"));
        let err = String::from_utf8_lossy(&o.stderr);
        if args == ["uart-decode", &hostile("uart-bare-headers.bin")] {
            // Bare headers print no pose: nothing to fail on.
            assert!(o.status.success(), "{err}");
            assert!(err.contains("0 messages") && err.contains("999 cut short"), "{err}");
            continue;
        }
        assert_eq!(o.status.code(), Some(1), "{args:?} > /dev/full: {err}");
        assert!(err.contains("No space left") && !err.contains("panicked"), "{args:?}: {err}");
    }
    // `| head -1`: the reader leaves early; the command ends quietly with status 0.
    let script = format!("\"$0\" {} | head -c 10 > /dev/null; exit ${{PIPESTATUS[0]:-0}}", model());
    let o = Command::new("bash").arg("-c").arg(script).arg(env!("CARGO_BIN_EXE_frontnet-compile")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

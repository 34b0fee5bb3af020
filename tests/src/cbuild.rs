//! Builds of emitted C folders, each done once per test run: a folder is built by its own
//! Makefile (`make host`, `make qemu`), but
//! - the fixed runtime sources every folder copies unchanged ([`FIXED_SOURCES`]) are compiled
//!   once per compiler and flag set and linked as objects (the Makefile's `SOURCES` given with
//!   the objects in their place), and
//! - a build is kept under [`scratch_root`] by the hash of the folder's files and the flags, so a
//!   plan two tests build (or a host build a QEMU build needs for its CRC-32s) is built once.
//!
//! The keys hash the sources' bytes, so a folder whose runtime sources differ gets objects of
//! its own: sharing never hides a difference. Processes may build the same key at once (one
//! test per process under cargo-nextest): one builds, the others wait for it.

use std::collections::BTreeMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::scratch_root;

/// The runtime sources that include no file of the plan's: the same in every folder.
pub const FIXED_SOURCES: [&str; 2] = ["fn_kernels.c", "fn_pmsis.c"];

/// What a build leaves in a folder: not part of the folder's identity.
const BUILD_OUTPUTS: [&str; 8] = [
    "qemu.out",
    "network_host",
    "network_qemu.elf",
    "fn_embed",
    "input_data.c",
    "flash_data.c",
    "expected_crc.h",
    "input.bin",
];

/// The compiler a build uses.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Compiler<'a> {
    /// The host's `$(CC)` with these CFLAGS.
    Host(&'a str),
    /// `$(RV_CC)` with `$(RV_FLAGS) $(QEMU_DEFINES)`, as the `qemu` target compiles.
    Rv32,
}

/// A variable of `dir`'s Makefile as make expands it.
fn make_variable(dir: &Path, name: &str) -> Result<String, String> {
    let out = Command::new("make")
        .args(["-s", "--no-print-directory", "--eval", "fn-print-%: ; @printf '%s' '$($*)'"])
        .arg(format!("fn-print-{name}"))
        .current_dir(dir)
        .output()
        .map_err(|e| format!("make: {e}"))?;
    if !out.status.success() {
        return Err(format!("make cannot read {name} in {}: {}", dir.display(), String::from_utf8_lossy(&out.stderr)));
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Every file under `dir` (relative path, bytes) but build outputs, in path order.
fn folder_files(dir: &Path) -> Result<BTreeMap<String, Vec<u8>>, String> {
    let mut files = BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        let entries = std::fs::read_dir(&d).map_err(|e| format!("cannot list {}: {e}", d.display()))?;
        for entry in entries {
            let path = entry.map_err(|e| format!("cannot list {}: {e}", d.display()))?.path();
            let rel = path.strip_prefix(dir).unwrap_or(&path).to_string_lossy().into_owned();
            if path.is_dir() {
                if rel != "target" {
                    todo.push(path);
                }
            } else if !BUILD_OUTPUTS.contains(&rel.as_str()) {
                let bytes = std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
                files.insert(rel, bytes);
            }
        }
    }
    Ok(files)
}

fn hash_of(parts: &[&[u8]], files: &BTreeMap<String, Vec<u8>>, keep: impl Fn(&str) -> bool) -> String {
    let mut h = DefaultHasher::new();
    parts.hash(&mut h);
    for (path, bytes) in files.iter().filter(|(p, _)| keep(p)) {
        path.hash(&mut h);
        bytes.hash(&mut h);
    }
    format!("{:016x}", h.finish())
}

/// Makes `dir` once per run with `fill` (`<dir>.built` says it is done). A lock file beside it (holding the builder's process
/// id) makes other processes wait for the build instead of repeating it; a failed build leaves
/// the folder for a look and lets the next asker try again; the lock of a process that died is
/// taken over.
fn once_per_run(dir: &Path, fill: impl FnOnce(&Path) -> Result<(), String>) -> Result<(), String> {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let done = dir.with_file_name(format!("{name}.built"));
    let lock = dir.with_file_name(format!("{name}.lock"));
    std::fs::create_dir_all(dir.parent().unwrap_or(dir))
        .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    loop {
        if done.exists() {
            return Ok(());
        }
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&lock) {
            Ok(mut file) => {
                let _ = write!(file, "{}", std::process::id());
                let _ = std::fs::remove_dir_all(dir);
                let built = std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()));
                let built = built.and_then(|()| fill(dir));
                if built.is_ok() {
                    std::fs::write(&done, b"").map_err(|e| format!("cannot write {}: {e}", done.display()))?;
                }
                let _ = std::fs::remove_file(&lock);
                return built;
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder = std::fs::read_to_string(&lock).unwrap_or_default();
                let alive = holder.trim().is_empty() || Path::new("/proc").join(holder.trim()).exists();
                if alive {
                    std::thread::sleep(std::time::Duration::from_millis(20));
                } else {
                    let _ = std::fs::remove_file(&lock);
                }
            }
            Err(e) => return Err(format!("cannot create {}: {e}", lock.display())),
        }
    }
}

/// `cp -a src/. dst` (timestamps kept, so make sees built targets as up to date).
fn copy_folder(src: &Path, dst: &Path) -> Result<(), String> {
    let status = Command::new("cp").arg("-a").arg(src.join(".")).arg(dst).status().map_err(|e| format!("cp: {e}"))?;
    status.success().then_some(()).ok_or_else(|| format!("cannot copy {} to {}", src.display(), dst.display()))
}

/// The folder holding the objects of [`FIXED_SOURCES`] for `compiler` and `flags`, compiled
/// from `files` (a folder's) once per run.
fn fixed_objects(files: &BTreeMap<String, Vec<u8>>, compiler: &str, flags: &str) -> Result<PathBuf, String> {
    // The sources and every header they could include (the runtime's and the shim's).
    let inputs =
        |p: &str| FIXED_SOURCES.contains(&p) || p == "fn_runtime.h" || p == "fn_abi.h" || p.starts_with("pmsis_shim/");
    let key = hash_of(&[compiler.as_bytes(), flags.as_bytes()], files, inputs);
    let dir = scratch_root().join("c-objects").join(key);
    once_per_run(&dir, |work| {
        for (path, bytes) in files.iter().filter(|(p, _)| inputs(p)) {
            let path = work.join(path);
            std::fs::create_dir_all(path.parent().unwrap_or(work)).map_err(|e| e.to_string())?;
            std::fs::write(&path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        }
        for src in FIXED_SOURCES {
            let out = Command::new(compiler)
                .args(flags.split_whitespace())
                .args(["-Ipmsis_shim", "-c", src, "-o"])
                .arg(src.replace(".c", ".o"))
                .current_dir(work)
                .output()
                .map_err(|e| format!("{compiler}: {e}"))?;
            if !out.status.success() {
                return Err(format!(
                    "{src} does not build ({compiler} {flags}): {}",
                    String::from_utf8_lossy(&out.stderr)
                ));
            }
        }
        Ok(())
    })?;
    Ok(dir)
}

/// The Makefile's `SOURCES` with the fixed sources replaced by their objects for `compiler`.
fn sources_with_objects(dir: &Path, files: &BTreeMap<String, Vec<u8>>, compiler: Compiler) -> Result<String, String> {
    let (cc, flags) = match compiler {
        Compiler::Host(cflags) => (make_variable(dir, "CC")?, cflags.to_string()),
        Compiler::Rv32 => {
            let flags = format!("{} {}", make_variable(dir, "RV_FLAGS")?, make_variable(dir, "QEMU_DEFINES")?);
            (make_variable(dir, "RV_CC")?, flags)
        }
    };
    let objects = fixed_objects(files, &cc, &flags)?;
    let sources = make_variable(dir, "SOURCES")?;
    let with_objects: Vec<String> = sources
        .split_whitespace()
        .map(|s| {
            if FIXED_SOURCES.contains(&s) {
                objects.join(s.replace(".c", ".o")).display().to_string()
            } else {
                s.to_string()
            }
        })
        .collect();
    Ok(with_objects.join(" "))
}

fn run_make(dir: &Path, args: &[String]) -> Result<String, String> {
    let out = Command::new("make").arg("-s").args(args).current_dir(dir).output().map_err(|e| format!("make: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        return Err(format!(
            "make {} failed in {}: {text}{}",
            args.join(" "),
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(text)
}

/// The folder of `dir`'s host build (`make host`, with `cflags` in place of the Makefile's
/// CFLAGS when given): its `network_host` runs the plan (and reads its flash file from there).
pub fn host(dir: &Path, cflags: Option<&str>) -> Result<PathBuf, String> {
    let files = folder_files(dir)?;
    let flags = match cflags {
        Some(f) => f.to_string(),
        None => make_variable(dir, "CFLAGS")?,
    };
    let key = hash_of(&[b"host", flags.as_bytes()], &files, |_| true);
    let build = scratch_root().join("c-builds").join(key);
    once_per_run(&build, |work| {
        copy_folder(dir, work)?;
        for output in BUILD_OUTPUTS {
            let _ = std::fs::remove_file(work.join(output));
        }
        let sources = sources_with_objects(work, &files, Compiler::Host(&flags))?;
        run_make(work, &["host".into(), format!("CFLAGS={flags}"), format!("SOURCES={sources}")]).map(drop)
    })?;
    Ok(build)
}

/// `make qemu` of `dir` with `input` (a frame file's bytes) embedded: what it printed (the
/// image's size, then the network's JSON and its CRC-32 check). The CRC-32s come from the
/// folder's host build, which is not built again.
pub fn qemu(dir: &Path, input: &[u8]) -> Result<String, String> {
    let host_build = host(dir, None)?;
    let files = folder_files(dir)?;
    let key = hash_of(&[b"qemu", input], &files, |_| true);
    let run = scratch_root().join("c-qemu").join(key);
    once_per_run(&run, |work| {
        copy_folder(&host_build, work)?;
        std::fs::write(work.join("input.bin"), input).map_err(|e| e.to_string())?;
        let sources = sources_with_objects(work, &files, Compiler::Rv32)?;
        // `-o network_host`: the host binary is the one built above, whatever its timestamps.
        let args = ["qemu".into(), "INPUT=input.bin".into(), "-o".into(), "network_host".into()];
        let text = run_make(work, &[&args[..], &[format!("SOURCES={sources}")]].concat())?;
        std::fs::write(work.join("qemu.out"), text).map_err(|e| e.to_string())
    })?;
    std::fs::read_to_string(run.join("qemu.out")).map_err(|e| format!("cannot read {}: {e}", run.display()))
}

//! The emitted C's size on the chip, measured: the network sources compiled for 32-bit RISC-V
//! (rv32imc, -O3 as the chip build, against the folder's PMSIS shim headers) and summed from
//! `size`. Known only where the cross compiler is installed; a guess is never reported as a
//! measurement. Objects are cached by their sources' contents, so a re-plan recompiles only
//! what changed, and the sources compile in parallel.

use std::collections::BTreeMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use frontnet_ir::plan::CodeBytes;

use super::{NETWORK_SOURCES, RV32_FLAGS};

const CC: &str = "riscv64-unknown-elf-gcc";
const SIZE: &str = "riscv64-unknown-elf-size";

fn available(tool: &str) -> bool {
    Command::new(tool).arg("--version").output().is_ok_and(|o| o.status.success())
}

/// Sizes of compiled sources, keyed by a hash of the source and every header it could include.
#[derive(Default)]
pub struct ObjectCache {
    sizes: BTreeMap<u64, CodeBytes>,
}

fn key(name: &str, files: &[(String, Vec<u8>)]) -> u64 {
    let mut h = DefaultHasher::new();
    name.hash(&mut h);
    for (path, bytes) in files {
        if path == name || path.ends_with(".h") {
            path.hash(&mut h);
            bytes.hash(&mut h);
        }
    }
    h.finish()
}

/// Writes `files` into `dir`, compiles the network's sources there and sums their sections;
/// `Ok(None)` when the cross compiler is not installed, `Err` when it is but the sources do
/// not build.
pub fn measure(files: &[(String, Vec<u8>)], dir: &Path, cache: &mut ObjectCache) -> Result<Option<CodeBytes>, String> {
    if !available(CC) || !available(SIZE) {
        return Ok(None);
    }
    let mut todo = Vec::new();
    for src in NETWORK_SOURCES {
        let k = key(src, files);
        if !cache.sizes.contains_key(&k) {
            todo.push((src, k));
        }
    }
    if !todo.is_empty() {
        compile(files, dir, &todo, cache)?;
    }
    let mut total = CodeBytes { text: 0, data: 0, bss: 0 };
    for src in NETWORK_SOURCES {
        let c = cache.sizes[&key(src, files)];
        total.text += c.text;
        total.data += c.data;
        total.bss += c.bss;
    }
    Ok(Some(total))
}

fn compile(
    files: &[(String, Vec<u8>)],
    dir: &Path,
    todo: &[(&str, u64)],
    cache: &mut ObjectCache,
) -> Result<(), String> {
    let fail = |what: &str, e: std::io::Error| format!("{what} {}: {e}", dir.display());
    std::fs::create_dir_all(dir).map_err(|e| fail("cannot create", e))?;
    // The compiler runs in the folder, so every path it is given must not be relative to ours.
    let dir = &dir.canonicalize().map_err(|e| fail("cannot resolve", e))?;
    for (name, bytes) in files {
        let path = dir.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| fail("cannot create", e))?;
        }
        std::fs::write(&path, bytes).map_err(|e| fail("cannot write into", e))?;
    }
    let spawn = |src: &str| -> Result<Child, String> {
        Command::new(CC)
            .args(RV32_FLAGS)
            .args(["-Ipmsis_shim", "-c", src, "-o"])
            .arg(dir.join(src.replace(".c", ".o")))
            .current_dir(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot run {CC}: {e}"))
    };
    let children: Vec<(&str, Result<Child, String>)> = todo.iter().map(|(src, _)| (*src, spawn(src))).collect();
    for (src, child) in children {
        let out = child?.wait_with_output().map_err(|e| format!("{CC} on {src}: {e}"))?;
        if !out.status.success() {
            return Err(format!("{CC} failed on {src}: {}", String::from_utf8_lossy(&out.stderr)));
        }
    }
    let objects: Vec<String> = todo.iter().map(|(src, _)| src.replace(".c", ".o")).collect();
    let out =
        Command::new(SIZE).args(&objects).current_dir(dir).output().map_err(|e| format!("cannot run {SIZE}: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    for ((src, k), obj) in todo.iter().zip(&objects) {
        let c = parse_row(&text, obj).ok_or_else(|| format!("{SIZE} printed no row for {src}: {text}"))?;
        cache.sizes.insert(*k, c);
    }
    Ok(())
}

/// The row of `size` for `file`: text data bss dec hex filename.
fn parse_row(text: &str, file: &str) -> Option<CodeBytes> {
    let row = text.lines().find(|l| l.split_whitespace().last() == Some(file))?;
    let mut f = row.split_whitespace().map(str::parse::<u64>);
    Some(CodeBytes { text: f.next()?.ok()?, data: f.next()?.ok()?, bss: f.next()?.ok()? })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_file_row() {
        let out = "   text\t   data\t    bss\t    dec\t    hex\tfilename\n   10\t 2\t 3\t 15\t f\ta.o\n  1234\t  5678\t  90\t 7002\t 1b5a\tnetwork.o\n";
        assert_eq!(parse_row(out, "network.o"), Some(CodeBytes { text: 1234, data: 5678, bss: 90 }));
        assert_eq!(parse_row(out, "a.o"), Some(CodeBytes { text: 10, data: 2, bss: 3 }));
        assert_eq!(parse_row(out, "b.o"), None);
    }

    #[test]
    fn a_changed_header_changes_the_key() {
        let a = vec![("network.c".to_string(), b"x".to_vec()), ("network.h".to_string(), b"1".to_vec())];
        let mut b = a.clone();
        b[1].1 = b"2".to_vec();
        assert_ne!(key("network.c", &a), key("network.c", &b));
        assert_eq!(key("fn_kernels.c", &a), key("fn_kernels.c", &[(a[0].0.clone(), b"y".to_vec()), a[1].clone()]));
    }
}

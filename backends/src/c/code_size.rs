//! The emitted C's size on the chip, measured: the network sources compiled for 32-bit RISC-V
//! (rv32imc, -O3 as the chip build, against the folder's PMSIS shim headers) and summed from
//! `size`. Known only where the cross compiler is installed; a guess is never reported as a
//! measurement. Sizes are cached by their sources' contents (and the compiler's version) in
//! memory and on disk, so a re-plan recompiles only what changed and a second run of the same
//! plan compiles nothing; the sources compile in parallel.

use std::collections::BTreeMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use frontnet_ir::plan::CodeBytes;

use super::{NETWORK_SOURCES, RV32_FLAGS};

const CC: &str = "riscv64-unknown-elf-gcc";
const SIZE: &str = "riscv64-unknown-elf-size";

/// The first line `tool --version` prints; None when the tool is not installed.
fn version(tool: &str) -> Option<String> {
    let out = Command::new(tool).arg("--version").output().ok().filter(|o| o.status.success())?;
    Some(String::from_utf8_lossy(&out.stdout).lines().next().unwrap_or_default().to_string())
}

/// The cross compiler's version line when it can build the network: the compiler, `size` and
/// picolibc (a separate Debian package, which the compiler does not pull in) all installed;
/// else the package to install. A half-installed toolchain measures nothing; it never fails a
/// command that does not need it.
pub(super) fn toolchain() -> Result<String, String> {
    let compiler = version(CC).ok_or("gcc-riscv64-unknown-elf (riscv64-unknown-elf-gcc is not on the PATH)")?;
    version(SIZE).ok_or("binutils-riscv64-unknown-elf (riscv64-unknown-elf-size is not on the PATH)")?;
    let missing_picolibc = || "picolibc-riscv64-unknown-elf (the cross compiler finds no picolibc.specs)".to_string();
    let out = Command::new(CC).arg("-print-file-name=picolibc.specs").output().map_err(|_| missing_picolibc())?;
    let specs = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if Path::new(&specs).is_absolute() { Ok(compiler) } else { Err(missing_picolibc()) }
}

/// The on-disk cache of measured sizes: `$FRONTNET_CACHE_DIR/code-size`, else
/// `$XDG_CACHE_HOME/frontnet-compile/code-size`, else `~/.cache/frontnet-compile/code-size`.
fn disk_cache() -> Option<PathBuf> {
    let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from);
    let root = var("FRONTNET_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("frontnet-compile")))
        .or_else(|| var("HOME").map(|d| d.join(".cache/frontnet-compile")))?;
    Some(root.join("code-size"))
}

/// A size the disk cache holds for `key` ("text data bss").
fn read_cached(dir: &Path, key: u64) -> Option<CodeBytes> {
    let text = std::fs::read_to_string(dir.join(format!("{key:016x}"))).ok()?;
    let mut f = text.split_whitespace().map(str::parse::<u64>);
    let c = CodeBytes { text: f.next()?.ok()?, data: f.next()?.ok()?, bss: f.next()?.ok()? };
    f.next().is_none().then_some(c)
}

/// Keeps a measured size on disk; a cache that cannot be written is only a slower next run.
fn write_cached(dir: &Path, key: u64, c: &CodeBytes) {
    if std::fs::create_dir_all(dir).is_err() {
        return;
    }
    let path = dir.join(format!("{key:016x}"));
    let tmp = dir.join(format!("{key:016x}.{}.tmp", std::process::id()));
    if std::fs::write(&tmp, format!("{} {} {}\n", c.text, c.data, c.bss)).is_ok()
        && std::fs::rename(&tmp, &path).is_err()
    {
        let _ = std::fs::remove_file(&tmp);
    }
}

/// Sizes of compiled sources, keyed by a hash of the source and every header it could include.
#[derive(Default)]
pub struct ObjectCache {
    sizes: BTreeMap<u64, CodeBytes>,
}

/// The key of `name` compiled by `compiler` (its version line) among `files`.
fn key(compiler: &str, name: &str, files: &[(String, Vec<u8>)]) -> u64 {
    let mut h = DefaultHasher::new();
    (env!("CARGO_PKG_VERSION"), compiler, RV32_FLAGS, name).hash(&mut h);
    for (path, bytes) in files {
        if path == name || path.ends_with(".h") {
            path.hash(&mut h);
            bytes.hash(&mut h);
        }
    }
    h.finish()
}

/// Writes `files` into `dir`, compiles the network's sources there and sums their sections;
/// `Ok(None)` when the cross compiler (with picolibc) is not installed, `Err` when it is but
/// the sources do not build.
pub fn measure(files: &[(String, Vec<u8>)], dir: &Path, cache: &mut ObjectCache) -> Result<Option<CodeBytes>, String> {
    let Ok(compiler) = toolchain() else { return Ok(None) };
    let disk = disk_cache();
    let mut todo = Vec::new();
    for src in NETWORK_SOURCES {
        let k = key(&compiler, src, files);
        if let Some(c) = disk.as_deref().and_then(|d| read_cached(d, k)) {
            cache.sizes.entry(k).or_insert(c);
        }
        if !cache.sizes.contains_key(&k) {
            todo.push((src, k));
        }
    }
    if !todo.is_empty() {
        compile(files, dir, &todo, cache)?;
        if let Some(d) = &disk {
            for (_, k) in &todo {
                write_cached(d, *k, &cache.sizes[k]);
            }
        }
    }
    let mut total = CodeBytes { text: 0, data: 0, bss: 0 };
    for src in NETWORK_SOURCES {
        let c = cache.sizes[&key(&compiler, src, files)];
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
        assert_ne!(key("gcc 1", "network.c", &a), key("gcc 1", "network.c", &b));
        let other_source = [(a[0].0.clone(), b"y".to_vec()), a[1].clone()];
        assert_eq!(key("gcc 1", "fn_kernels.c", &a), key("gcc 1", "fn_kernels.c", &other_source));
        assert_ne!(key("gcc 1", "network.c", &a), key("gcc 2", "network.c", &a), "another compiler");
    }

    #[test]
    fn the_disk_cache_keeps_sizes_and_ignores_damaged_entries() {
        let dir = std::env::temp_dir().join(format!("frontnet-code-size-cache-{}", std::process::id()));
        let c = CodeBytes { text: 1, data: 22, bss: 333 };
        write_cached(&dir, 7, &c);
        assert_eq!(read_cached(&dir, 7), Some(c));
        assert_eq!(read_cached(&dir, 8), None);
        std::fs::write(dir.join(format!("{:016x}", 9u64)), "1 2").unwrap();
        assert_eq!(read_cached(&dir, 9), None, "a short entry");
        std::fs::write(dir.join(format!("{:016x}", 10u64)), "1 2 3 4").unwrap();
        assert_eq!(read_cached(&dir, 10), None, "a long entry");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! The emitted C's size on the chip, measured: the network sources compiled for 32-bit RISC-V
//! (rv32imac, -O3 as the chip build, against the folder's PMSIS shim headers) and summed by `size`.
//! Known only where the cross compiler is installed; a guess is never reported as a measurement.

use std::path::Path;
use std::process::Command;

use serde::Serialize;

/// Sections of the network's objects, bytes (Berkeley `size` totals).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct CodeBytes {
    /// Code and read-only data.
    pub text: u64,
    /// Initialised data: mostly the L2 array's image (the L2-resident weights).
    pub data: u64,
    /// Zeroed data: the L1 array and the runtime's state.
    pub bss: u64,
}

const CC: &str = "riscv64-unknown-elf-gcc";
const SIZE: &str = "riscv64-unknown-elf-size";

fn available(tool: &str) -> bool {
    Command::new(tool).arg("--version").output().is_ok_and(|o| o.status.success())
}

/// Compiles the folder's network sources and sizes them; `Ok(None)` when the cross compiler is
/// not installed, `Err` when it is but the sources do not build.
pub fn measure(dir: &Path) -> Result<Option<CodeBytes>, String> {
    if !available(CC) || !available(SIZE) {
        return Ok(None);
    }
    // The compiler runs in the folder, so every path it is given must not be relative to ours.
    let dir = &dir.canonicalize().map_err(|e| format!("cannot resolve {}: {e}", dir.display()))?;
    let objects = dir.join(".code-size");
    std::fs::create_dir_all(&objects).map_err(|e| format!("cannot create {}: {e}", objects.display()))?;
    let mut paths = Vec::new();
    for src in frontnet_backends::c::NETWORK_SOURCES {
        let obj = objects.join(src.replace(".c", ".o"));
        let out = Command::new(CC)
            .args(frontnet_backends::c::RV32_FLAGS)
            .arg("-Ipmsis_shim")
            .arg("-c")
            .arg(src)
            .arg("-o")
            .arg(&obj)
            .current_dir(dir)
            .output()
            .map_err(|e| format!("cannot run {CC}: {e}"))?;
        if !out.status.success() {
            return Err(format!("{CC} failed on {src}: {}", String::from_utf8_lossy(&out.stderr)));
        }
        paths.push(obj);
    }
    let out = Command::new(SIZE).arg("-t").args(&paths).output().map_err(|e| format!("cannot run {SIZE}: {e}"))?;
    let _ = std::fs::remove_dir_all(&objects);
    let text = String::from_utf8_lossy(&out.stdout);
    parse_totals(&text).map(Some).ok_or_else(|| format!("{SIZE} printed no totals: {text}"))
}

/// The `(TOTALS)` row of `size -t`: text data bss dec hex.
fn parse_totals(text: &str) -> Option<CodeBytes> {
    let row = text.lines().find(|l| l.contains("(TOTALS)"))?;
    let mut f = row.split_whitespace().map(str::parse::<u64>);
    Some(CodeBytes { text: f.next()?.ok()?, data: f.next()?.ok()?, bss: f.next()?.ok()? })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_totals_row() {
        let out = "   text\t   data\t    bss\t    dec\t    hex\tfilename\n   10\t 2\t 3\t 15\t f\ta.o\n  1234\t  5678\t  90\t 7002\t 1b5a\t(TOTALS)\n";
        assert_eq!(parse_totals(out), Some(CodeBytes { text: 1234, data: 5678, bss: 90 }));
        assert_eq!(parse_totals("no totals here"), None);
    }
}

//! Outputs that never destroy anything: an output path is checked against the inputs (the same
//! file under another name or link included) and against what already stands there before a
//! byte is written; a file is staged beside its destination and renamed over it only once whole,
//! and the staging is removed on every error path.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{CompileError, Result};

use frontnet_runtime_host::files::kind_of;

/// The identity of an existing file: (device, inode) on Unix, its canonical path elsewhere.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(x), Ok(y)) if x == y)
}

/// Where a file output really goes: an existing symbolic link is written through (the file it
/// names is replaced, the link stays); a path that does not exist yet is itself.
pub fn destination(out: &Path) -> Result<PathBuf> {
    match std::fs::symlink_metadata(out) {
        Ok(m) if m.file_type().is_symlink() => std::fs::canonicalize(out).map_err(|e| {
            CompileError::file(out.display(), format!("is a symbolic link whose target cannot be written: {e}"))
        }),
        _ => Ok(out.to_path_buf()),
    }
}

/// Refuses a file output that is (or resolves to) one of `inputs`, or where something that is
/// not a regular file stands (a folder, a device, a FIFO): replacing it would destroy it.
pub fn check_file_output(out: &Path, inputs: &[&Path]) -> Result<()> {
    for input in inputs {
        if same_file(out, input) {
            return Err(CompileError::file(
                out.display(),
                format!("is the input {}: writing it would destroy the input; choose another path", input.display()),
            ));
        }
    }
    match std::fs::metadata(out) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(m) if m.is_dir() => Err(CompileError::file(out.display(), "is a folder: the output is a file")),
        Ok(m) => Err(CompileError::file(
            out.display(),
            format!("is {}: it is not replaced (write to a regular file)", kind_of(&m)),
        )),
        Err(_) => Ok(()),
    }
}

/// A file being written beside its destination, renamed over it by [`Staged::commit`]; dropped
/// uncommitted (any error), it is removed.
pub struct Staged {
    tmp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl Staged {
    /// Stages `out` (after [`check_file_output`]), making its folder if missing.
    pub fn create(out: &Path, inputs: &[&Path]) -> Result<(Staged, File)> {
        check_file_output(out, inputs)?;
        let dest = destination(out)?;
        if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| CompileError::file(out.display(), format!("cannot create its folder: {e}")))?;
        }
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let tmp = dest.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        let file = File::create(&tmp).map_err(|e| CompileError::file(tmp.display(), format!("cannot create: {e}")))?;
        Ok((Staged { tmp, dest, committed: false }, file))
    }

    /// Where the bytes are being written.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Renames the staged file over the destination.
    pub fn commit(mut self) -> Result<()> {
        std::fs::rename(&self.tmp, &self.dest)
            .map_err(|e| CompileError::file(self.dest.display(), format!("cannot write: {e}")))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `out` whole or not at all (see [`Staged`]), refusing an input or a
/// non-regular file there.
pub fn write_file(out: &Path, bytes: &[u8], inputs: &[&Path]) -> Result<()> {
    use std::io::Write;
    let (staged, mut file) = Staged::create(out, inputs)?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .map_err(|e| CompileError::file(out.display(), format!("cannot write: {e}")))?;
    drop(file);
    staged.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("frontnet-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_input_under_another_name_is_refused_and_left_alone() {
        let d = scratch("input");
        let model = d.join("model.json");
        std::fs::write(&model, "{}").unwrap();
        std::fs::hard_link(&model, d.join("alias.json")).unwrap();
        for out in [model.clone(), d.join("alias.json"), d.join(".").join("model.json")] {
            let e = write_file(&out, b"plan", &[&model]).unwrap_err().to_string();
            assert!(e.contains("is the input"), "{e}");
        }
        assert_eq!(std::fs::read(&model).unwrap(), b"{}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_link_is_written_through_and_a_device_is_not_replaced() {
        let d = scratch("link");
        let real = d.join("real.json");
        std::fs::write(&real, "old").unwrap();
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&real, d.join("link.json")).unwrap();
            write_file(&d.join("link.json"), b"new", &[]).unwrap();
            assert!(std::fs::symlink_metadata(d.join("link.json")).unwrap().file_type().is_symlink());
            assert_eq!(std::fs::read(&real).unwrap(), b"new");
            let e = write_file(Path::new("/dev/null"), b"x", &[]).unwrap_err().to_string();
            assert!(e.contains("character device"), "{e}");
        }
        let e = write_file(&d, b"x", &[]).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        // Nothing staged is left behind.
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
        assert!(left.iter().all(|n| !n.to_string_lossy().contains("partial")), "{left:?}");
        let _ = std::fs::remove_dir_all(&d);
    }
}

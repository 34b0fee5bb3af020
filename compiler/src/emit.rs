//! `-o DIR`: a plan's deployment written by a backend into a folder.

use std::path::Path;

use frontnet_backends::Backend;
use frontnet_ir::plan::DeployPlan;

use crate::error::{CompileError, Result};

/// Writes the backend's files for `plan` into `dir` (and removes an optional file an earlier
/// emission left that this plan has not); how many were written. Nothing is written unless the
/// whole emission succeeded, and each file is written to a temporary sibling first and renamed,
/// so a failure never leaves a half-written file.
pub fn write_folder(backend: &dyn Backend, plan: &DeployPlan, dir: &Path) -> Result<usize> {
    let files = backend.emit(plan).map_err(|e| CompileError::file(dir.display(), e.to_string()))?;
    std::fs::create_dir_all(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot create: {e}")))?;
    for (name, bytes) in &files {
        let path = dir.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| CompileError::file(parent.display(), format!("cannot create: {e}")))?;
        }
        let mut tmp = path.clone().into_os_string();
        tmp.push(".partial");
        let tmp = std::path::PathBuf::from(tmp);
        std::fs::write(&tmp, bytes).map_err(|e| CompileError::file(tmp.display(), format!("cannot write: {e}")))?;
        std::fs::rename(&tmp, &path).map_err(|e| CompileError::file(path.display(), format!("cannot write: {e}")))?;
    }
    for optional in backend.optional_files() {
        let stale = dir.join(optional);
        if !files.iter().any(|(n, _)| n == optional) && stale.exists() {
            std::fs::remove_file(&stale)
                .map_err(|e| CompileError::file(stale.display(), format!("cannot remove the stale file: {e}")))?;
        }
    }
    Ok(files.len())
}

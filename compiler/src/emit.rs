//! `-o DIR`: a plan's deployment written by a backend into a folder.

use std::path::Path;

use frontnet_backends::Backend;
use frontnet_ir::plan::DeployPlan;

use crate::error::{CompileError, Result};

/// Writes the backend's files for `plan` into `dir` (and removes an optional file an earlier
/// emission left that this plan has not); how many files the folder holds. Nothing is written
/// unless the whole emission succeeded, and each file is written to a temporary sibling first
/// and renamed, so a failure never leaves a half-written file. A file whose bytes are already
/// there is left alone: its timestamp stays, so make and cargo rebuild only what changed.
pub fn write_folder(backend: &dyn Backend, plan: &DeployPlan, dir: &Path) -> Result<usize> {
    let valid = frontnet_ir::plan_valid::validate(plan)
        .map_err(|source| CompileError::InvalidPlan { path: "plan".into(), source })?;
    let files = backend
        .emit(valid)
        .map_err(|e| CompileError::file(dir.display(), format!("the {} backend: {e}", backend.name())))?;
    std::fs::create_dir_all(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot create: {e}")))?;
    for (name, bytes) in &files {
        let path = dir.join(name);
        if std::fs::read(&path).is_ok_and(|old| old == *bytes) {
            continue;
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::front::{ImportOptions, load_model};
    use crate::target::Target;
    use crate::tiler::{PlanOptions, Policy, build_plan};

    #[test]
    fn emitting_again_rewrites_only_what_changed() {
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/frontnet-80x32/model.json");
        let graph = load_model(&model, &ImportOptions::default()).unwrap();
        let target = Target::builtin("gap8").unwrap();
        let plan = |policy| build_plan(&graph, &target, &PlanOptions { policy, ..Default::default() }).unwrap();
        let backend = frontnet_backends::c::CBackend::default();
        let dir = std::env::temp_dir().join(format!("frontnet-emit-again-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let modified = |name: &str| std::fs::metadata(dir.join(name)).unwrap().modified().unwrap();
        write_folder(&backend, &plan(Policy::Default), &dir).unwrap();
        let (kernels, network) = (modified("fn_kernels.c"), modified("network.c"));
        std::thread::sleep(std::time::Duration::from_millis(20));
        write_folder(&backend, &plan(Policy::Default), &dir).unwrap();
        assert_eq!((modified("fn_kernels.c"), modified("network.c")), (kernels, network), "the same plan again");
        write_folder(&backend, &plan(Policy::Dory), &dir).unwrap();
        assert_eq!(modified("fn_kernels.c"), kernels, "a runtime source is the same for every plan");
        assert_ne!(modified("network.c"), network, "another plan's network.c");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

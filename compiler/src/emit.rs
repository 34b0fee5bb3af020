//! `-o DIR`: a plan's deployment written by a backend into a folder, all or nothing.
//!
//! Every file is made in memory and checked against what stands in the folder before a byte is
//! written; the changed ones are staged in a hidden folder inside it, then renamed into place
//! one by one with the old files kept aside, and on any failure the renames are undone: the
//! folder is left exactly as it was. A manifest (`.frontnet-files`) lists what the folder's
//! emission holds, so the next emission removes the files it no longer writes (another
//! backend's, an optional file) and nothing else.

use std::path::{Path, PathBuf};

use frontnet_backends::Backend;
use frontnet_ir::plan::DeployPlan;

use crate::error::{CompileError, Result};

/// The folder's list of the files its last emission wrote, one relative path a line.
pub const MANIFEST: &str = ".frontnet-files";

/// Writes the backend's files for `plan` into `dir`; how many files the folder holds. A file
/// whose bytes are already there is left alone: its timestamp stays, so make and cargo rebuild
/// only what changed.
pub fn write_folder(backend: &dyn Backend, plan: &DeployPlan, dir: &Path) -> Result<usize> {
    write_folder_from(backend, plan, dir, &[])
}

/// [`write_folder`], refusing to write over any of `inputs` (the model or plan it came from).
pub fn write_folder_from(backend: &dyn Backend, plan: &DeployPlan, dir: &Path, inputs: &[&Path]) -> Result<usize> {
    let valid = frontnet_ir::plan_valid::validate(plan)
        .map_err(|source| CompileError::InvalidPlan { path: "plan".into(), source })?;
    let mut files = backend
        .emit(valid)
        .map_err(|e| CompileError::file(dir.display(), format!("the {} backend: {e}", backend.name())))?;
    let count = files.len();
    let mut names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
    names.sort_unstable();
    let manifest = format!(
        "# The files frontnet-compile's {} backend wrote here (the next emission removes those it no longer writes).\n{}\n",
        backend.name(),
        names.join("\n")
    );
    files.push((MANIFEST.to_string(), manifest.into_bytes()));
    check_folder(dir, &files, inputs)?;
    let owned: Vec<String> = files.iter().map(|(n, _)| n.clone()).collect();
    let stale: Vec<PathBuf> = earlier_files(dir, backend)
        .into_iter()
        .filter(|n| !owned.contains(n))
        .map(|n| dir.join(n))
        .filter(|p| std::fs::symlink_metadata(p).is_ok_and(|m| m.is_file()))
        .collect();
    let changed: Vec<(PathBuf, &[u8])> = files
        .iter()
        .map(|(n, b)| (dir.join(n), b.as_slice()))
        .filter(|(p, b)| std::fs::read(p).map_or(true, |old| old != *b))
        .collect();
    if changed.is_empty() && stale.is_empty() {
        return Ok(count);
    }
    let created = missing_ancestors(dir);
    let result = std::fs::create_dir_all(dir)
        .map_err(|e| CompileError::file(dir.display(), format!("cannot create: {e}")))
        .and_then(|()| Swap::stage(dir, &changed)?.commit(&stale));
    if result.is_err() {
        // A folder this call made is removed again (it holds nothing else).
        for d in &created {
            let _ = std::fs::remove_dir(d);
        }
    }
    result.map(|()| count)
}

/// The folders from `dir` up that do not exist yet, deepest first.
fn missing_ancestors(dir: &Path) -> Vec<PathBuf> {
    dir.ancestors().take_while(|a| !a.as_os_str().is_empty() && !a.exists()).map(Path::to_path_buf).collect()
}

/// Refuses, before anything is written, a folder where a file stands, a file path where a folder
/// or a device stands (or a file on the way to it), and a path that is one of the inputs.
fn check_folder(dir: &Path, files: &[(String, Vec<u8>)], inputs: &[&Path]) -> Result<()> {
    if std::fs::metadata(dir).is_ok_and(|m| !m.is_dir()) {
        return Err(CompileError::file(
            dir.display(),
            "-o names the folder the deployment is emitted into, and this is a file",
        ));
    }
    for (name, _) in files {
        let path = dir.join(name);
        for up in path.ancestors().skip(1).take_while(|a| *a != dir) {
            if std::fs::metadata(up).is_ok_and(|m| !m.is_dir()) {
                return Err(CompileError::file(up.display(), format!("is a file where the folder of {name} goes")));
            }
        }
        crate::output::check_file_output(&path, inputs)?;
    }
    Ok(())
}

/// What earlier emissions left that this one may replace or remove: the manifest's entries (plain
/// relative paths only: it is a file anyone can edit) and the backend's optional files.
fn earlier_files(dir: &Path, backend: &dyn Backend) -> Vec<String> {
    let listed = std::fs::read_to_string(dir.join(MANIFEST)).unwrap_or_default();
    let plain = |n: &&str| {
        !n.is_empty()
            && !n.starts_with('#')
            && Path::new(n).components().all(|c| matches!(c, std::path::Component::Normal(_)))
    };
    let mut names: Vec<String> = listed.lines().map(str::trim).filter(plain).map(String::from).collect();
    names.extend(backend.optional_files().iter().map(|n| n.to_string()));
    names.sort_unstable();
    names.dedup();
    names
}

/// A staged emission: the new files in a hidden folder of `dir`, and a journal of what the
/// commit did, undone on failure.
struct Swap<'a> {
    staging: PathBuf,
    staged: Vec<(PathBuf, &'a Path)>,
    done: Vec<Done>,
}

/// One step of the commit, as it is undone.
enum Done {
    /// A new file where none was: removed.
    Added(PathBuf),
    /// A file renamed over one whose bytes were kept at `old`: put back.
    Replaced { path: PathBuf, old: PathBuf },
    /// A folder made for a file: removed.
    Folder(PathBuf),
}

impl<'a> Swap<'a> {
    /// Writes every changed file into the staging folder (a full disk fails here, before the
    /// folder's own files are touched).
    fn stage(dir: &Path, changed: &'a [(PathBuf, &[u8])]) -> Result<Swap<'a>> {
        let staging = dir.join(format!(".frontnet-staging-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&staging);
        let mut swap = Swap { staging, staged: Vec::new(), done: Vec::new() };
        std::fs::create_dir_all(swap.staging.join("old"))
            .map_err(|e| CompileError::file(swap.staging.display(), format!("cannot create: {e}")))?;
        for (k, (path, bytes)) in changed.iter().enumerate() {
            let tmp = swap.staging.join(format!("new-{k}"));
            std::fs::write(&tmp, bytes)
                .map_err(|e| CompileError::file(path.display(), format!("cannot write: {e}")))?;
            swap.staged.push((tmp, path.as_path()));
        }
        Ok(swap)
    }

    /// Moves the staged files into place and the stale ones out; on failure, undoes it all.
    fn commit(mut self, stale: &[PathBuf]) -> Result<()> {
        let staged = std::mem::take(&mut self.staged);
        for (k, (tmp, path)) in staged.iter().enumerate() {
            if let Err(e) = self.put(k, tmp, path) {
                self.undo();
                return Err(e);
            }
        }
        for (k, path) in stale.iter().enumerate() {
            let old = self.staging.join("old").join(format!("stale-{k}"));
            if let Err(e) = std::fs::rename(path, &old) {
                self.undo();
                return Err(CompileError::file(path.display(), format!("cannot remove the stale file: {e}")));
            }
            self.done.push(Done::Replaced { path: path.clone(), old });
        }
        self.done.clear();
        Ok(())
    }

    fn put(&mut self, k: usize, tmp: &Path, path: &Path) -> Result<()> {
        let fail = |e: std::io::Error| CompileError::file(path.display(), format!("cannot write: {e}"));
        if let Some(parent) = path.parent() {
            for d in missing_ancestors(parent).into_iter().rev() {
                std::fs::create_dir(&d).map_err(fail)?;
                self.done.push(Done::Folder(d));
            }
        }
        if path.exists() {
            // The old bytes stay reachable (a second name; a copy by rename where links fail).
            let old = self.staging.join("old").join(k.to_string());
            if std::fs::hard_link(path, &old).is_err() {
                std::fs::rename(path, &old).map_err(fail)?;
            }
            self.done.push(Done::Replaced { path: path.to_path_buf(), old });
        } else {
            self.done.push(Done::Added(path.to_path_buf()));
        }
        std::fs::rename(tmp, path).map_err(fail)
    }

    fn undo(&mut self) {
        for step in self.done.drain(..).rev() {
            let _ = match step {
                Done::Added(p) => std::fs::remove_file(p),
                Done::Replaced { path, old } => std::fs::rename(old, path),
                Done::Folder(d) => std::fs::remove_dir(d),
            };
        }
    }
}

impl Drop for Swap<'_> {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.staging);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::front::{ImportOptions, load_model};
    use crate::tiler::{PlanOptions, Policy, build_plan};

    #[test]
    fn emitting_again_rewrites_only_what_changed() {
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/frontnet-80x32/model.json");
        let graph = load_model(&model, &ImportOptions::default()).unwrap();
        let target = crate::target::builtin("gap8").unwrap();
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

    /// Every file of a folder below `dir`, with its bytes.
    fn snapshot(dir: &Path) -> Vec<(PathBuf, Option<Vec<u8>>)> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.push((p.clone(), None));
                out.extend(snapshot(&p));
            } else {
                out.push((p.clone(), Some(std::fs::read(&p).unwrap())));
            }
        }
        out.sort();
        out
    }

    #[test]
    fn a_failed_emission_leaves_the_folder_as_it_was_and_another_backend_cleans_up() {
        let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/frontnet-80x32/model.json");
        let graph = load_model(&model, &ImportOptions::default()).unwrap();
        let target = crate::target::builtin("gap8").unwrap();
        let plan = |policy| build_plan(&graph, &target, &PlanOptions { policy, ..Default::default() }).unwrap();
        let c = frontnet_backends::c::CBackend::default();
        let dir = std::env::temp_dir().join(format!("frontnet-emit-all-or-nothing-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        write_folder(&c, &plan(Policy::Default), &dir).unwrap();
        std::fs::write(dir.join("main_user.c"), "the user's own file").unwrap();
        // A folder where network.h goes: the new plan is refused before anything changes.
        std::fs::remove_file(dir.join("network.h")).unwrap();
        std::fs::create_dir(dir.join("network.h")).unwrap();
        let before = snapshot(&dir);
        let e = write_folder(&c, &plan(Policy::Dory), &dir).unwrap_err().to_string();
        assert!(e.contains("network.h") && e.contains("folder"), "{e}");
        assert_eq!(snapshot(&dir), before, "a refused emission changed the folder");
        std::fs::remove_dir(dir.join("network.h")).unwrap();
        // The Rust backend's package replaces the C folder's files (the manifest says which),
        // and leaves the user's file and anything a manifest names outside the folder.
        let mut listed = std::fs::read_to_string(dir.join(MANIFEST)).unwrap();
        listed.push_str("../outside.txt\n");
        std::fs::write(dir.join(MANIFEST), listed).unwrap();
        std::fs::write(dir.with_file_name("outside.txt"), "not ours").unwrap();
        write_folder(&frontnet_backends::rust::RustBackend, &plan(Policy::Default), &dir).unwrap();
        assert!(!dir.join("fn_kernels.c").exists() && !dir.join("network.c").exists(), "the C files stayed");
        assert!(dir.join("Cargo.toml").exists() && dir.join("main_user.c").exists());
        assert!(dir.with_file_name("outside.txt").exists());
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert!(left.iter().all(|n| !n.to_string_lossy().contains("staging")), "{left:?}");
        let _ = std::fs::remove_file(dir.with_file_name("outside.txt"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

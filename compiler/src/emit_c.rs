//! `-o DIR`: the C folder for a plan, its code size measured on RV32 and — when the user gave
//! no reservation — the plan remade with that measured size reserved for code in L2 instead of
//! the target file's guess.

use std::path::Path;

use frontnet_ir::Graph;
use frontnet_ir::plan::DeployPlan;

use crate::code_size::{self, CodeBytes};
use crate::error::{CompileError, Result};
use crate::target::Target;
use crate::tiler::{PlanOptions, Policy, build_plan};

/// The emitted deployment: the plan written out, the options that made it.
pub struct Emitted {
    pub plan: DeployPlan,
    pub options: PlanOptions,
    pub code: Option<CodeBytes>,
    /// Whether the plan's code reservation is the measured one (`options.code_reserve`).
    pub measured_reserve: bool,
    /// The reservation the measured code needs, when it was measured.
    pub needed_reserve: Option<u32>,
    pub files: usize,
}

/// A re-plan can change the code a little (other constants); a few rounds settle it.
const MAX_ROUNDS: usize = 3;

/// Plans, writes the folder and measures it; re-plans with the measured reservation when the
/// user gave none and the policy is ours (`--policy dory` keeps DORY's configured figure).
pub fn emit_measured(graph: &Graph, target: &Target, opts: &PlanOptions, dir: &Path) -> Result<Emitted> {
    let mut options = opts.clone();
    let mut plan = build_plan(graph, target, &options)?;
    let mut files = write_folder(&plan, dir)?;
    let mut code = code_size::measure(dir).map_err(|e| CompileError::file(dir.display(), e))?;
    let mut measured_reserve = false;
    let replan = opts.code_reserve.is_none() && opts.policy != Policy::Dory;
    let rounds = if replan { MAX_ROUNDS } else { 0 };
    for _ in 0..rounds {
        let Some(c) = code else { break };
        let needed = reserve_for(&c, &plan, target)?;
        if measured_reserve && needed <= plan.budgets.code_reserve {
            break;
        }
        options.code_reserve = Some(needed);
        plan = build_plan(graph, target, &options).map_err(|e| match e {
            CompileError::Plan { layer, message } => CompileError::Plan {
                layer,
                message: format!("{message} (with the measured {needed} B reserved for code in L2)"),
            },
            other => other,
        })?;
        files = write_folder(&plan, dir)?;
        code = code_size::measure(dir).map_err(|e| CompileError::file(dir.display(), e))?;
        measured_reserve = true;
    }
    let needed_reserve = code.map(|c| reserve_for(&c, &plan, target)).transpose()?;
    Ok(Emitted { plan, options, code, measured_reserve, needed_reserve, files })
}

/// L2 the application needs besides the plan's L2 array: the network objects' code and data as
/// measured, less that array (it is the plan's), plus the rest of a PMSIS application. (L1 is
/// allocated at run time, so it takes no L2.)
fn reserve_for(c: &CodeBytes, plan: &DeployPlan, target: &Target) -> Result<u32> {
    let arrays = u64::from(frontnet_backends::c::array_bytes(plan)[1]);
    let own = (c.text + c.data + c.bss).saturating_sub(arrays);
    let total = own + u64::from(target.int("app_runtime_bytes")?);
    u32::try_from(total).map_err(|_| CompileError::file("code size", format!("{total} B does not fit 32 bits")))
}

/// Writes the emitted files (and removes a flash file an earlier emission left that this plan
/// has not); how many were written.
pub fn write_folder(plan: &DeployPlan, dir: &Path) -> Result<usize> {
    let files = frontnet_backends::c::emit(plan).map_err(|e| CompileError::file(dir.display(), e.to_string()))?;
    std::fs::create_dir_all(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot create: {e}")))?;
    for (name, bytes) in &files {
        let path = dir.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| CompileError::file(parent.display(), format!("cannot create: {e}")))?;
        }
        std::fs::write(&path, bytes).map_err(|e| CompileError::file(path.display(), format!("cannot write: {e}")))?;
    }
    let stale = dir.join(frontnet_backends::c::L3_FILE);
    if !files.iter().any(|(n, _)| n == frontnet_backends::c::L3_FILE) && stale.exists() {
        std::fs::remove_file(&stale)
            .map_err(|e| CompileError::file(stale.display(), format!("cannot remove the stale file: {e}")))?;
    }
    Ok(files.len())
}

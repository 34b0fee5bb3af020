//! The compile driver, the one caller of the tiler: from an integer graph, a target and the
//! options to the final DeployPlan. With a backend it measures the emitted code and, when the
//! user gave no reservation and the policy is ours (`--policy dory` keeps DORY's configured
//! figure), plans again with that measured size reserved for code in L2 instead of the target
//! file's guess. Report, sweep, `run --plan`, `plan` and `-o` all take the plan from here, so
//! they describe one deployment.

use frontnet_backends::Backend;
use frontnet_ir::Graph;
use frontnet_ir::plan::{CodeBytes, DeployPlan, ReserveSource};

use crate::error::{CompileError, Result};
use crate::target::Target;
use crate::tiler::{PlanOptions, Policy, build_plan};

/// A re-plan can change the code a little (other constants); a few rounds settle it.
const MAX_ROUNDS: usize = 3;

/// The plan of `graph`; `backend` measures its code (None: the target's figure stands).
pub fn compile(
    graph: &Graph,
    target: &Target,
    opts: &PlanOptions,
    backend: Option<&dyn Backend>,
) -> Result<DeployPlan> {
    let mut plan = build_plan(graph, target, opts)?;
    let Some(backend) = backend else { return Ok(plan) };
    // The tiler's plan is validated before a backend reads it (a failure is the tiler's bug).
    let measure = |plan: &DeployPlan| {
        let valid = frontnet_ir::plan_valid::validate(plan)
            .map_err(|e| CompileError::file("plan", format!("the tiler's plan fails validation: {e}")))?;
        backend.measure_code(valid).map_err(|e| CompileError::file("code size", e.to_string()))
    };
    let app = u64::from(target.int("app_runtime_bytes")?);
    let needed = |code: &CodeBytes, plan: &DeployPlan| -> Result<u32> {
        let n = backend.code_reserve(code, plan, app);
        u32::try_from(n).map_err(|_| CompileError::file("code size", format!("{n} B does not fit 32 bits")))
    };
    let mut code = measure(&plan)?;
    let replan = opts.code_reserve.is_none() && opts.policy != Policy::Dory;
    let mut measured_reserve = false;
    for _ in 0..if replan { MAX_ROUNDS } else { 0 } {
        let Some(c) = code else { break };
        let reserve = needed(&c, &plan)?;
        if measured_reserve && reserve <= plan.budgets.code_reserve {
            break;
        }
        let options = PlanOptions { code_reserve: Some(reserve), ..opts.clone() };
        let why = |message: String| format!("{message} (with the measured {reserve} B reserved for code in L2)");
        plan = build_plan(graph, target, &options).map_err(|e| match e {
            CompileError::Plan { layer, message } => CompileError::Plan { layer, message: why(message) },
            CompileError::PlanModel { model, message } => CompileError::PlanModel { model, message: why(message) },
            other => other,
        })?;
        code = measure(&plan)?;
        measured_reserve = true;
    }
    plan.code.measured = code;
    plan.code.needed_reserve = code.as_ref().map(|c| needed(c, &plan)).transpose()?;
    if measured_reserve {
        plan.code.reserve_from = ReserveSource::Measured;
    }
    Ok(plan)
}

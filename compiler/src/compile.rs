//! The compile driver, the one caller of the tiler: from an integer graph, a target and the
//! options to the final DeployPlan. It runs the graph passes that bring the graph into the
//! kernels' form (`passes::kernel_form`), then the tiler on it. With a backend it sizes the emitted code — estimated from
//! the plan by the backend's model (no compiler runs), or measured with the chip's toolchain
//! when asked — and, when the user gave no reservation and the policy is ours (`--policy
//! dory` keeps DORY's configured figure), plans again with that size reserved for code in L2
//! instead of the target file's guess. Report, sweep, `run --plan`, `plan` and `-o` all take
//! the plan from here, so they describe one deployment.

use frontnet_backends::Backend;
use frontnet_ir::Graph;
use frontnet_ir::plan::{CodeBytes, CodeEstimate, DeployPlan, ReserveSource};

use crate::error::{CompileError, Result};
use crate::target::Target;
use crate::tiler::{PlanOptions, Policy, Tiling};

/// A re-plan can change the code a little (other constants); a few rounds settle it.
const MAX_ROUNDS: usize = 3;

/// How the driver sizes the emitted code.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CodeSizing {
    /// The backend's model of its code: milliseconds, no toolchain needed.
    #[default]
    Estimated,
    /// Compile the emitted code with the chip's toolchain (which must be installed) and
    /// measure it; sizes are cached on disk by content.
    Measured,
}

/// The code's size for one plan: measured sections, or the backend's estimate.
enum Sized {
    Measured(CodeBytes),
    Estimated(CodeEstimate),
}

/// The plan of `graph`; `backend` sizes its code (None: the target's figure stands).
pub fn compile(
    graph: &Graph,
    target: &Target,
    opts: &PlanOptions,
    backend: Option<&dyn Backend>,
    sizing: CodeSizing,
) -> Result<DeployPlan> {
    // The graph passes, then the tiler on the kernels' form.
    let form = crate::passes::kernel_form(graph)?;
    let tiling = Tiling::new(&form, target, opts)?;
    let mut plan = tiling.plan(opts)?;
    let Some(backend) = backend else { return Ok(plan) };
    if sizing == CodeSizing::Measured
        && let Some(package) = backend.missing_toolchain()
    {
        return Err(CompileError::file(
            "--measure-code",
            format!("needs the chip's cross compiler: install {package}"),
        ));
    }
    let size = |plan: &DeployPlan| -> Result<Option<Sized>> {
        if sizing == CodeSizing::Estimated {
            return Ok(backend.estimate_code(plan).map(Sized::Estimated));
        }
        // The tiler's plan is validated before a backend reads it (a failure is the tiler's bug).
        let valid = frontnet_ir::plan_valid::validate(plan)
            .map_err(|e| CompileError::file("plan", format!("the tiler's plan fails validation: {e}")))?;
        let code = backend.measure_code(valid).map_err(|e| CompileError::file("code size", e.to_string()))?;
        Ok(code.map(Sized::Measured))
    };
    let app = u64::from(target.figures.app_runtime_bytes);
    let needed = |code: &Sized, plan: &DeployPlan| -> Result<u32> {
        let bytes = match code {
            Sized::Measured(c) => backend.code_besides_arrays(c, plan),
            Sized::Estimated(e) => e.bound(),
        };
        let n = backend.code_reserve(bytes, plan, app);
        u32::try_from(n).map_err(|_| CompileError::file("code size", format!("{n} B does not fit 32 bits")))
    };
    let mut code = size(&plan)?;
    let replan = opts.code_reserve.is_none() && opts.policy != Policy::Dory;
    let mut sized_reserve = false;
    for _ in 0..if replan { MAX_ROUNDS } else { 0 } {
        let Some(c) = &code else { break };
        let reserve = needed(c, &plan)?;
        if sized_reserve && reserve <= plan.budgets.code_reserve {
            break;
        }
        let options = PlanOptions { code_reserve: Some(reserve), ..opts.clone() };
        let how = if matches!(c, Sized::Measured(_)) { "measured" } else { "estimated" };
        let why = |message: String| format!("{message} (with the {how} {reserve} B reserved for code in L2)");
        plan = tiling.plan(&options).map_err(|e| match e {
            CompileError::Plan { layer, message } => CompileError::Plan { layer, message: why(message) },
            CompileError::PlanModel { model, message } => CompileError::PlanModel { model, message: why(message) },
            other => other,
        })?;
        code = size(&plan)?;
        sized_reserve = true;
    }
    plan.code.needed_reserve = code.as_ref().map(|c| needed(c, &plan)).transpose()?;
    match code {
        Some(Sized::Measured(c)) => {
            plan.code.measured = Some(c);
            if sized_reserve {
                plan.code.reserve_from = ReserveSource::Measured;
            }
        }
        Some(Sized::Estimated(e)) => {
            plan.code.estimate = Some(e);
            if sized_reserve {
                plan.code.reserve_from = ReserveSource::Estimated;
            }
        }
        None => {}
    }
    Ok(plan)
}

//! What the commands share: the import and deployment options, the output formats, the plan
//! of a model or plan file, and writing files.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use frontnet_compiler::CompileError;
use frontnet_compiler::front::{ImportOptions, Loaded};
use frontnet_ir::plan::DeployPlan;

#[derive(Args, Clone)]
pub struct ImportArgs {
    /// QExport's output_dequant.txt: scale and float bias of each output (NEMO ONNX only).
    #[arg(long, value_name = "FILE")]
    dequant: Option<PathBuf>,
    /// Model NEMO's intent for the final Gemm bias: drop the rounded integer bias from the
    /// accumulator (output_int = NEMO's pure accumulator) and add the float bias after
    /// dequantization. Default: run the ONNX as written. Needs --dequant.
    #[arg(long)]
    nemo_fc_bias: bool,
}

impl ImportArgs {
    pub fn options(&self) -> ImportOptions {
        ImportOptions { dequant_file: self.dequant.clone(), nemo_fc_bias: self.nemo_fc_bias }
    }
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub enum Format {
    Text,
    Json,
}

/// The formats of commands whose output is a table.
#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub enum TableFormat {
    Text,
    Json,
    Csv,
}

/// Deployment options: the target and how to plan for it.
#[derive(Args, Clone)]
pub struct DeployArgs {
    /// Target description file (JSON, as compiler/targets/gap8.json) instead of the built-in one.
    #[arg(long, value_name = "FILE")]
    target_file: Option<PathBuf>,
    /// default: conv+pool fusion, weights in L2 when they fit, double-buffered DMA.
    /// dory: DORY's GAP8 deployment (weights from L3 per layer, blocking single-buffered DMA).
    #[arg(long, value_enum, default_value_t = PolicyArg::Default)]
    policy: PolicyArg,
    /// Usable L1 bytes (default: 64,000 minus the cluster stacks of the policy).
    #[arg(long, value_name = "BYTES")]
    l1_budget: Option<u32>,
    /// L2 bytes for the plan's arrays (default: the L2 the plan may fill — the target's L2 less
    /// the top the boot ROM keeps, l2_bytes - l2_boot_rom_bytes; --policy dory: DORY's
    /// configured base, dory_l2_base_bytes — less the code reservation). The report's L2 lines
    /// show this arithmetic.
    #[arg(long, value_name = "BYTES")]
    l2_budget: Option<u32>,
    /// L2 bytes reserved for code (default: the emitted C's estimated size plus its model's
    /// largest error plus the target's app_runtime_bytes for the rest of a firmware, made
    /// without a compiler; with --measure-code its measured size instead; --policy dory:
    /// DORY's configured figure, dory_code_reserve_bytes).
    #[arg(long, value_name = "BYTES")]
    code_reserve: Option<u32>,
    /// Size the emitted C for the code reservation by compiling it (riscv64-unknown-elf-gcc
    /// with picolibc, rv32imc -O3; sizes cached on disk by content) instead of estimating it;
    /// the report then shows its sections. An error names the package when the toolchain is
    /// missing.
    #[arg(long)]
    measure_code: bool,
    /// FC (SoC) clock for the estimate, MHz (default: the target's, 250).
    #[arg(long, value_name = "MHZ", allow_negative_numbers = true)]
    fc_mhz: Option<f64>,
    /// Cluster clock for the estimate, MHz (default: the target's, 175).
    #[arg(long, value_name = "MHZ", allow_negative_numbers = true)]
    cl_mhz: Option<f64>,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub enum PolicyArg {
    Default,
    Dory,
}

impl DeployArgs {
    pub fn target(&self, name: &str) -> Result<frontnet_compiler::target::Target, CompileError> {
        match &self.target_file {
            Some(f) => {
                let text = read_text(f)?;
                frontnet_compiler::target::parse(&text, &f.display().to_string())
            }
            None => frontnet_compiler::target::builtin(name),
        }
    }

    /// The operating point: the given clocks (or the target's) at the lowest VDD allowing them.
    pub fn operating_point(
        &self,
        t: &frontnet_compiler::target::Target,
    ) -> Result<frontnet_compiler::cost::operating_point::OperatingPoint, CompileError> {
        let fc = match self.fc_mhz {
            Some(f) => f,
            None => t.figures.fc_mhz,
        };
        let cl = match self.cl_mhz {
            Some(f) => f,
            None => t.figures.cluster_mhz,
        };
        frontnet_compiler::cost::operating_point::operating_point(t, fc, cl)
    }

    /// How the compile driver sizes the emitted code.
    pub fn sizing(&self) -> frontnet_compiler::compile::CodeSizing {
        use frontnet_compiler::compile::CodeSizing;
        if self.measure_code { CodeSizing::Measured } else { CodeSizing::Estimated }
    }

    pub fn options(&self) -> frontnet_compiler::tiler::PlanOptions {
        use frontnet_compiler::tiler::{PlanOptions, Policy};
        PlanOptions {
            policy: match self.policy {
                PolicyArg::Default => Policy::Default,
                PolicyArg::Dory => Policy::Dory,
            },
            l1_budget: self.l1_budget,
            l2_budget: self.l2_budget,
            code_reserve: self.code_reserve,
        }
    }
}

/// The plan of a model through the compile driver, `backend` measuring the code it emits (so that
/// the L2 reservation is that folder's), or a plan file as it is; with the target it was made for.
pub fn planned(loaded: Loaded, deploy: &DeployArgs, target_name: &str) -> Result<DeployPlan, CompileError> {
    planned_for(loaded, deploy, target_name, |_| Ok(frontnet_backends::c::CBackend::default())).map(|(p, _)| p)
}

pub fn planned_for(
    loaded: Loaded,
    deploy: &DeployArgs,
    target_name: &str,
    backend: impl Fn(&frontnet_compiler::target::Target) -> Result<frontnet_backends::c::CBackend, CompileError>,
) -> Result<(DeployPlan, frontnet_backends::c::CBackend), CompileError> {
    match loaded {
        Loaded::Model(graph) => {
            let target = deploy.target(target_name)?;
            let backend = backend(&target)?;
            let plan = frontnet_compiler::compile::compile(
                &graph,
                &target,
                &deploy.options(),
                Some(&backend),
                deploy.sizing(),
            )?;
            Ok((plan, backend))
        }
        Loaded::Plan(plan) => {
            let planning = deploy.target_file.is_some()
                || deploy.policy != PolicyArg::Default
                || deploy.l1_budget.is_some()
                || deploy.l2_budget.is_some()
                || deploy.code_reserve.is_some()
                || deploy.measure_code;
            if planning {
                return Err(CompileError::file(
                    "plan file",
                    "is already planned: --target-file, --policy, --l1-budget, --l2-budget, --code-reserve and --measure-code apply to models",
                ));
            }
            // The plan carries its target (read with the target file's checks).
            let backend = backend(&plan.target_file)?;
            Ok((*plan, backend))
        }
    }
}

/// The code (estimated or measured) needs more L2 than the user reserved: say so.
pub fn warn_reserve(plan: &DeployPlan) {
    if let Some(needed) = plan.code.needed_reserve.filter(|&n| n > plan.budgets.code_reserve) {
        let how = if plan.code.measured.is_some() { "measured rv32imc objects" } else { "estimated code" };
        eprintln!(
            "warning: the emitted network needs {needed} B of L2 besides the plan's arrays (its {how} \
             plus the target's app_runtime_bytes), more than the {} B reserved for code; \
             pass --code-reserve {needed} (or more) to plan with it",
            plan.budgets.code_reserve
        );
    }
}

pub fn to_json<T: serde::Serialize>(v: &T) -> Result<String, CompileError> {
    serde_json::to_string_pretty(v).map_err(|e| CompileError::Onnx(format!("cannot serialise output: {e}")))
}

/// Writes to a temporary sibling first and renames it: a failure never leaves a half-written
/// file, and an output that is one of `inputs` (or not a regular file) is refused.
pub fn write_atomically(path: &std::path::Path, text: &str, inputs: &[&std::path::Path]) -> Result<(), CompileError> {
    frontnet_compiler::output::write_file(path, text.as_bytes(), inputs)
}

/// The text of `file`, or the built-in `default` when none is given.
pub fn file_or(file: &Option<PathBuf>, default: &str) -> Result<String, CompileError> {
    match file {
        Some(f) => read_text(f),
        None => Ok(default.to_string()),
    }
}

/// A text file the user names (a target file, measurements): a regular file, of at most a
/// model file's size, in UTF-8.
pub fn read_text(path: &std::path::Path) -> Result<String, CompileError> {
    use frontnet_runtime_host::files::{MODEL_FILE_LIMIT, read_regular};
    let bytes = read_regular(path, MODEL_FILE_LIMIT).map_err(|e| CompileError::file(path.display(), e))?;
    String::from_utf8(bytes).map_err(|_| CompileError::file(path.display(), "is not UTF-8 text"))
}

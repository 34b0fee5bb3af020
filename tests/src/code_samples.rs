//! Plans whose emitted C is compiled to fit and to check the code-size model
//! (backends/src/c/code_model.rs): the deployed models under the deployment configurations,
//! the integer fixtures, and random networks (`Spec::random`) under random policies and L1
//! budgets. The fit takes seeds from 0, the check from `CHECK_SEEDS` on: the check's plans are
//! never the fit's.

use frontnet_backends::Backend;
use frontnet_backends::c::CBackend;
use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::tiler::{PlanOptions, Policy, build_plan};
use frontnet_ir::plan::DeployPlan;

use crate::random_graphs::Spec;
use crate::random_layers::Lcg;

/// The first seed of the check's random networks.
pub const CHECK_SEEDS: u64 = 1_000_000;

/// A plan and what it is, for messages.
pub struct Sample {
    pub name: String,
    pub plan: DeployPlan,
}

/// The deployed models under every deployment configuration and the integer fixtures.
pub fn model_samples() -> Vec<Sample> {
    let target = frontnet_compiler::target::builtin("gap8").unwrap_or_else(|e| panic!("{e}"));
    let mut graphs: Vec<(String, frontnet_ir::Graph)> =
        crate::deployed::deployed_models().into_iter().map(|(n, g, _)| (n, g)).collect();
    for f in [
        "synthetic/integer_gap.onnx",
        "synthetic/integer_heads_slice_split.onnx",
        "qdq/residual_per_channel_u8.onnx",
        "qdq/residual_per_tensor_s8.onnx",
        "qdq/mlp_per_channel_s8.onnx",
        "qdq/mlp_per_tensor_u8.onnx",
    ] {
        graphs.push((f.to_string(), crate::load(&crate::fixture(f), &ImportOptions::default())));
    }
    let mut out = Vec::new();
    for (name, graph) in &graphs {
        for (config, opts) in crate::deployed::deployment_configs() {
            if let Ok(plan) = build_plan(graph, &target, &opts) {
                out.push(Sample { name: format!("{name} ({config})"), plan });
            }
        }
    }
    out
}

/// Random networks of seeds `seeds`, each under a policy and L1 budget of its seed; seeds
/// whose network does not plan are skipped.
pub fn random_samples(seeds: std::ops::Range<u64>) -> Vec<Sample> {
    let target = frontnet_compiler::target::builtin("gap8").unwrap_or_else(|e| panic!("{e}"));
    seeds
        .filter_map(|seed| {
            let graph = Spec::random(seed, 6, 20).graph()?;
            let mut r = Lcg(seed ^ 0xC0DE);
            let policy = if r.int(0, 1) == 0 { Policy::Default } else { Policy::Dory };
            let l1_budget = (r.int(0, 1) > 0).then(|| r.int(8_000, 40_000) as u32);
            let plan = build_plan(&graph, &target, &PlanOptions { policy, l1_budget, ..Default::default() }).ok()?;
            Some(Sample { name: format!("random network {seed}"), plan })
        })
        .collect()
}

/// The network objects' bytes besides the L2 array, as compiled (None without the cross
/// compiler and picolibc).
pub fn measured_bytes(plan: &DeployPlan) -> Result<Option<u64>, String> {
    let valid = frontnet_ir::plan_valid::validate(plan).map_err(|e| e.to_string())?;
    let backend = CBackend::default();
    let code = backend.measure_code(valid).map_err(|e| e.to_string())?;
    Ok(code.map(|c| backend.code_besides_arrays(&c, plan)))
}

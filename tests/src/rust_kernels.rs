//! A plan on the Rust backend's tables and the runtime-gap8 kernels, in this process (the cores
//! in turn), and the per-layer checksums to compare it with the plan executor's trace.

use frontnet_ir::plan::DeployPlan;
use frontnet_runtime_host::executor::PlanTrace;
use frontnet_runtime_host::{Activation, Values};

/// What the Rust kernels gave on a frame: the integer output and every layer's byte sum.
pub struct RustRun {
    pub output: Vec<i64>,
    pub byte_sums: Vec<u32>,
    /// The layers' names, as the lowering has them (the graph nodes producing them).
    pub names: Vec<&'static str>,
}

/// Runs `plan` (validated first) on `frame` through the lowering and `Network`.
pub fn run(plan: &DeployPlan, frame: &[u8]) -> Result<RustRun, String> {
    use frontnet_runtime_gap8::network::Network;
    use frontnet_runtime_gap8::platform::{InTurn, no_counter};
    let valid = frontnet_ir::plan_valid::validate(plan).map_err(|e| format!("the validator: {e}"))?;
    let lowered = frontnet_backends::lower::lower(valid).map_err(|e| format!("lowering: {e}"))?;
    let (mut l1, mut l2, mut l3) =
        (vec![0u8; lowered.l1_bytes as usize], lowered.l2_image.clone(), lowered.l3_image.clone());
    l3.resize(lowered.l3_bytes as usize, 0);
    let desc = lowered.into_desc();
    let memories = InTurn { l1: &mut l1, l2: &mut l2, l3: &mut l3, counter: no_counter };
    let mut net =
        Network::<_, 64>::new(desc, memories).map_err(|e| format!("the Rust kernels refused the plan: {e}"))?;
    let mut out = vec![0u8; desc.output.bytes as usize];
    net.run(frame, &mut out).map_err(|e| format!("Rust kernels: {e}"))?;
    let output = (0..desc.output_desc.count as usize)
        .map(|i| i64::from(frontnet_runtime_gap8::output::output_int(&desc.output_desc, &out, i)))
        .collect();
    let byte_sums = (0..desc.layers.len()).map(|i| net.layer_byte_sum(i)).collect();
    Ok(RustRun { output, byte_sums, names: desc.layers.iter().map(|l| l.name).collect() })
}

/// DORY's byte sum of an integer value as it sits in memory (int32 little endian).
pub fn byte_sum(a: &Activation) -> Option<u32> {
    let Values::Int(vals) = &a.values else { return None };
    let wide = a.dtype.size_bytes() == 4;
    Some(vals.iter().fold(0u32, |acc, &x| {
        let b = if wide { (x as i32).to_le_bytes().iter().map(|&b| u32::from(b)).sum() } else { x as u8 as u32 };
        acc.wrapping_add(b)
    }))
}

/// The first layer whose Rust byte sum differs from the plan executor's trace.
pub fn check_layers(run: &RustRun, trace: &PlanTrace) -> Result<(), String> {
    for (i, name) in run.names.iter().enumerate() {
        let Some((_, v)) = trace.layers.iter().find(|(n, _)| n == name) else { continue };
        let Some(sum) = byte_sum(v) else { continue };
        if sum != run.byte_sums[i] {
            return Err(format!("layer {name}: Rust byte sum {} != the plan executor's {sum}", run.byte_sums[i]));
        }
    }
    Ok(())
}

//! The estimate of a whole plan at an operating point: per-layer cycles (the cost simulation),
//! latency, energy split FC / cluster, and the frame totals.

use frontnet_ir::plan::DeployPlan;

use crate::cost::energy::{Energy, PowerModel};
use crate::cost::operating_point::OperatingPoint;
use crate::cost::{CostParams, Simulator, Timeline, kernel_cycles, kernel_shape};
use crate::error::Result;
use crate::target::Target;

#[derive(Clone, Debug)]
pub struct LayerEstimate {
    pub timeline: Timeline,
    pub energy: Energy,
}

#[derive(Clone, Debug)]
pub struct PlanEstimate {
    pub op: OperatingPoint,
    pub layers: Vec<LayerEstimate>,
    /// Cluster cycles of the frame (prologue and network_run's own work included).
    pub cycles: f64,
    pub latency_ms: f64,
    pub fps: f64,
    pub energy: Energy,
    pub power_mw: f64,
    /// Cluster cycles spent waiting for the µDMA.
    pub udma_wait_cycles: f64,
}

/// Bytes `network_run` moves besides its layers: the frame in and the result out.
pub fn frame_io_bytes(plan: &DeployPlan) -> u64 {
    u64::from(plan.io.input_bytes) + u64::from(plan.output_bytes)
}

/// The plan's cycles and energy at `op`, by the cost model of the target the plan embeds.
pub fn estimate(plan: &DeployPlan, op: &OperatingPoint) -> Result<PlanEstimate> {
    estimate_under(plan, &plan.target_file, op)
}

/// The plan's steps costed by another target's model: what fitting the model asks of plans
/// made earlier. Everything else reads a plan's own target ([`estimate`]).
pub fn estimate_under(plan: &DeployPlan, target: &Target, op: &OperatingPoint) -> Result<PlanEstimate> {
    let cost = CostParams::from_target(target)?.at(op);
    let power = PowerModel::from_target(target)?;
    let mut sim = Simulator::default();
    let prologue = sim.run(&cost, &plan.prologue, |_| 0.0);
    let mut energy = power.energy(op, &prologue);
    let (mut cycles, mut udma_wait) = (prologue.cycles, prologue.udma_wait_cycles);
    let mut layers = Vec::new();
    for lp in &plan.layers {
        let shape = kernel_shape(lp);
        let t = sim.run(&cost, &lp.steps, |call| kernel_cycles(&cost, &shape, call));
        let e = power.energy(op, &t);
        cycles += t.cycles;
        udma_wait += t.udma_wait_cycles;
        energy.fc_uj += e.fc_uj;
        energy.cl_uj += e.cl_uj;
        layers.push(LayerEstimate { timeline: t, energy: e });
    }
    // network_run itself: the frame in and the result out (through L1 by DMA), the calls.
    cycles += cost.frame_overhead(frame_io_bytes(plan));
    let latency_ms = cycles / op.cl_mhz / 1000.0;
    Ok(PlanEstimate {
        op: *op,
        layers,
        cycles,
        latency_ms,
        fps: if latency_ms > 0.0 { 1000.0 / latency_ms } else { 0.0 },
        power_mw: if latency_ms > 0.0 { energy.total_uj() / latency_ms } else { 0.0 },
        energy,
        udma_wait_cycles: udma_wait,
    })
}

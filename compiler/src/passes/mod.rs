//! Graph-to-graph passes, one per file, each keeping the graph's semantics exactly; drivers run
//! them in named pipelines (as Cranelift runs its passes) rather than inside the importers and
//! the tiler.

pub mod channel_requant;
pub mod fold_pad;
pub mod requant_shift;

use frontnet_ir::Graph;

use crate::error::Result;

/// A named graph rewrite.
pub struct Pass {
    pub name: &'static str,
    pub run: fn(&mut Graph) -> Result<()>,
}

/// After an ONNX import: explicit `Pad` nodes folded into the convolutions and pools reading them.
pub const AFTER_IMPORT: &[Pass] = &[Pass { name: "fold_pad", run: fold_pad::run }];

/// Before tiling: per-channel requantizations in the conv form the kernels run, then
/// requantization shifts reduced where that is exact (narrower kernel arithmetic).
pub const BEFORE_TILING: &[Pass] = &[
    Pass { name: "channel_requant", run: channel_requant::run },
    Pass { name: "requant_shift", run: requant_shift::run },
];

/// A graph in the kernels' form (after [`BEFORE_TILING`]) beside the graph as given, whose
/// counts and labels the plan reports. Only [`kernel_form`] makes one, so the tiler, which
/// takes it, never plans a graph the passes have not run on.
pub struct KernelForm<'g> {
    given: &'g Graph,
    graph: Graph,
}

impl<'g> KernelForm<'g> {
    /// The graph as the user gave it.
    pub fn given(&self) -> &'g Graph {
        self.given
    }

    /// The graph the kernels run.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }
}

/// `graph` in the kernels' form: the compile driver's step before the tiler.
pub fn kernel_form(graph: &Graph) -> Result<KernelForm<'_>> {
    let mut reduced = graph.clone();
    run(&mut reduced, BEFORE_TILING)?;
    Ok(KernelForm { given: graph, graph: reduced })
}

/// Runs `passes` in order, then drops the tensors nothing uses and validates the result.
pub fn run(graph: &mut Graph, passes: &[Pass]) -> Result<()> {
    for p in passes {
        (p.run)(graph)?;
    }
    graph.remove_unused_tensors();
    frontnet_ir::validate::validate(graph)?;
    Ok(())
}

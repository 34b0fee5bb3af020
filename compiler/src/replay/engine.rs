//! What runs the network during a replay. By default the fast host runtime on the deployed
//! plan, checked on the first frame against the reference — the golden interpreter for a
//! model, the plan executor for a plan file — down to every layer's checksum. With `--engine
//! reference`, or for a float model (which the tiler does not deploy), the reference itself.

use frontnet_ir::Graph;
use frontnet_ir::plan::DeployPlan;
use frontnet_runtime_host::Activation;
use frontnet_runtime_host::fast::{FastNet, State};

use crate::error::{CompileError, Result};
use crate::run::{HostSide, LayerSummary, RunSummary, summarize, summarize_planned};

/// `--engine`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum EngineChoice {
    /// The fast host runtime (SIMD), checked against the reference on the first frame.
    #[default]
    Fast,
    /// The golden interpreter (a model) or the plan executor (a plan file) on every frame.
    Reference,
}

/// The reference a replay is measured against.
pub enum Reference {
    Golden(Graph),
    Executor(Box<DeployPlan>),
}

struct Fast {
    net: FastNet,
    host: HostSide,
    /// For each layer of the summary, its index in `net.checked`.
    layers: Vec<usize>,
}

pub struct Engine {
    reference: Reference,
    fast: Option<Fast>,
    /// Set once the first frame was checked.
    verified: bool,
}

impl Engine {
    /// `plan` is the deployed plan when there is one (a float model has none).
    pub fn new(reference: Reference, plan: Option<&DeployPlan>, choice: EngineChoice) -> Result<Engine> {
        let fast = match (choice, plan) {
            (EngineChoice::Fast, Some(plan)) => {
                let net = FastNet::new(plan)?;
                let layers = net.layer_output.clone();
                Some(Fast { host: HostSide::new(plan), net, layers })
            }
            _ => None,
        };
        Ok(Engine { reference, fast, verified: false })
    }

    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// What runs the frames, for the summary line.
    pub fn describe(&self) -> String {
        match (&self.fast, &self.reference) {
            (Some(f), _) => format!("fast host runtime ({})", f.net.dot().name()),
            (None, Reference::Golden(_)) => "golden interpreter".to_string(),
            (None, Reference::Executor(_)) => "plan executor".to_string(),
        }
    }

    pub fn state(&self) -> State {
        self.fast.as_ref().map(|f| f.net.state()).unwrap_or_default()
    }

    fn reference_run(&self, value: &Activation) -> Result<RunSummary> {
        Ok(match &self.reference {
            Reference::Golden(g) => summarize(g, &frontnet_runtime_host::run(g, std::slice::from_ref(value))?),
            Reference::Executor(p) => summarize_planned(&crate::run::run_plan_on((**p).clone(), value)?),
        })
    }

    /// Runs the first frame on both and requires the same summary. A model whose numbered
    /// layers (the golden interpreter's) are not all tensors of the plan replays on the
    /// interpreter; a difference in values is an error.
    pub fn verify(&mut self, value: &Activation) -> Result<()> {
        self.verified = true;
        if self.fast.is_none() {
            return Ok(());
        }
        let expect = self.reference_run(value)?;
        let Some(fast) = &mut self.fast else { return Ok(()) };
        if let Reference::Golden(_) = &self.reference {
            let found: Option<Vec<usize>> = expect
                .layers
                .iter()
                .map(|l| fast.net.checked.iter().position(|c| c.node == l.name && c.shape == l.shape))
                .collect();
            match found {
                Some(layers) => fast.layers = layers,
                None => {
                    self.fast = None;
                    return Ok(());
                }
            }
        }
        let mut state = fast.net.state();
        let got = run_fast(fast, &mut state, value)?;
        if got != expect {
            let at = got.layers.iter().zip(&expect.layers).find(|(a, b)| a != b).map_or_else(
                || "the output".to_string(),
                |(a, b)| format!("layer {} (byte sum {} against {})", b.name, a.byte_sum, b.byte_sum),
            );
            return Err(CompileError::file(
                "replay",
                format!(
                    "the fast runtime differs from the reference on the first frame at {at}: a bug; --engine reference replays on the reference"
                ),
            ));
        }
        Ok(())
    }

    /// One frame's `run` summary.
    pub fn run(&self, state: &mut State, value: &Activation) -> Result<RunSummary> {
        match &self.fast {
            Some(fast) if self.verified => run_fast(fast, state, value),
            Some(_) => Err(CompileError::file("replay", "the fast runtime runs after its first-frame check")),
            None => self.reference_run(value),
        }
    }
}

fn run_fast(fast: &Fast, state: &mut State, value: &Activation) -> Result<RunSummary> {
    let bytes: Vec<u8> = value
        .as_int()
        .ok_or_else(|| CompileError::file("replay", "the deployed network takes integer pixels"))?
        .iter()
        .map(|&v| v as u8)
        .collect();
    let output = fast.net.run(state, &bytes)?;
    let layers = fast
        .layers
        .iter()
        .map(|&k| {
            let c = &fast.net.checked[k];
            LayerSummary { name: c.node.clone(), shape: c.shape.clone(), byte_sum: state.sums[k] }
        })
        .collect();
    fast.host.summary(&output, layers)
}

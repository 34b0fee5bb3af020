//! The graph: named tensors, nodes, graph inputs and outputs.

use std::collections::{BTreeMap, BTreeSet};

use crate::error::{IrError, Result};
use crate::op::Op;
use crate::tensor::Tensor;

#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub name: String,
    pub op: Op,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Default)]
pub struct Graph {
    pub name: String,
    /// Activation inputs, in order.
    pub inputs: Vec<String>,
    /// Graph outputs, in order.
    pub outputs: Vec<String>,
    /// Every tensor of the graph, constants and activations, by name (ordered: deterministic).
    pub tensors: BTreeMap<String, Tensor>,
    /// Nodes in a topological order (checked by validation).
    pub nodes: Vec<Node>,
    /// Free-form provenance (importer, source file, options), kept through model.json.
    pub metadata: BTreeMap<String, String>,
}

impl Graph {
    pub fn tensor(&self, name: &str) -> Result<&Tensor> {
        self.tensors.get(name).ok_or_else(|| IrError::tensor(name, "is used but not declared in the graph's tensors"))
    }

    pub fn tensor_mut(&mut self, name: &str) -> Result<&mut Tensor> {
        self.tensors
            .get_mut(name)
            .ok_or_else(|| IrError::tensor(name, "is used but not declared in the graph's tensors"))
    }

    pub fn add_tensor(&mut self, tensor: Tensor) {
        self.tensors.insert(tensor.name.clone(), tensor);
    }

    /// A tensor name not yet used, derived from `base`.
    pub fn fresh_name(&self, base: &str) -> String {
        if !self.tensors.contains_key(base) {
            return base.to_string();
        }
        (1..).map(|i| format!("{base}_{i}")).find(|n| !self.tensors.contains_key(n)).unwrap_or_default()
    }

    /// Which node produces each tensor.
    pub fn producers(&self) -> BTreeMap<&str, usize> {
        let mut map = BTreeMap::new();
        for (i, node) in self.nodes.iter().enumerate() {
            for out in &node.outputs {
                map.insert(out.as_str(), i);
            }
        }
        map
    }

    /// Which nodes read each tensor.
    pub fn consumers(&self) -> BTreeMap<&str, Vec<usize>> {
        let mut map: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        for (i, node) in self.nodes.iter().enumerate() {
            for inp in &node.inputs {
                map.entry(inp.as_str()).or_default().push(i);
            }
        }
        map
    }

    /// The activation inputs of a node (inputs that are not constants).
    pub fn activation_inputs<'a>(&'a self, node: &'a Node) -> impl Iterator<Item = &'a String> + 'a {
        node.inputs.iter().filter(|n| self.tensors.get(n.as_str()).is_some_and(|t| !t.is_constant()))
    }

    /// Node indices in a topological order; an error naming the nodes on a cycle otherwise.
    pub fn topological_order(&self) -> Result<Vec<usize>> {
        let producers = self.producers();
        let mut indegree = vec![0usize; self.nodes.len()];
        let mut dependents: Vec<Vec<usize>> = vec![Vec::new(); self.nodes.len()];
        for (i, node) in self.nodes.iter().enumerate() {
            let deps: BTreeSet<usize> = node.inputs.iter().filter_map(|t| producers.get(t.as_str()).copied()).collect();
            indegree[i] = deps.len();
            for d in deps {
                dependents[d].push(i);
            }
        }
        // Kahn's algorithm, always taking the lowest ready index: keeps the stored order when it is valid.
        let mut ready: BTreeSet<usize> = (0..self.nodes.len()).filter(|&i| indegree[i] == 0).collect();
        let mut order = Vec::with_capacity(self.nodes.len());
        while let Some(i) = ready.pop_first() {
            order.push(i);
            for &d in &dependents[i] {
                indegree[d] -= 1;
                if indegree[d] == 0 {
                    ready.insert(d);
                }
            }
        }
        if order.len() != self.nodes.len() {
            // Nodes left are on a cycle or downstream of one; peel off the downstream ones
            // (those no other left-over node depends on) so the message names the cycle.
            let mut left: BTreeSet<usize> = (0..self.nodes.len()).filter(|&i| indegree[i] > 0).collect();
            loop {
                let downstream: Vec<usize> =
                    left.iter().copied().filter(|&i| !dependents[i].iter().any(|d| left.contains(d))).collect();
                if downstream.is_empty() {
                    break;
                }
                for i in downstream {
                    left.remove(&i);
                }
            }
            let cycle: Vec<&str> = left.iter().map(|&i| self.nodes[i].name.as_str()).collect();
            return Err(IrError::Graph(format!("the graph has a cycle through nodes {cycle:?}")));
        }
        Ok(order)
    }

    /// Reorders `nodes` topologically.
    pub fn sort_topologically(&mut self) -> Result<()> {
        let order = self.topological_order()?;
        let mut old: Vec<Option<Node>> = std::mem::take(&mut self.nodes).into_iter().map(Some).collect();
        self.nodes = order.into_iter().filter_map(|i| old[i].take()).collect();
        Ok(())
    }

    /// Drops tensors that no node, input or output mentions.
    pub fn remove_unused_tensors(&mut self) {
        let mut used: BTreeSet<String> = self.inputs.iter().chain(self.outputs.iter()).cloned().collect();
        for node in &self.nodes {
            used.extend(node.inputs.iter().cloned());
            used.extend(node.outputs.iter().cloned());
        }
        self.tensors.retain(|name, _| used.contains(name));
    }

    /// True when the graph computes on integers (NEMO/DORY integer-deployable form).
    pub fn is_integer(&self) -> bool {
        self.nodes.iter().any(|n| n.op.is_integer())
    }

    /// The last integer tensor before float post-processing: the input of the first
    /// `Dequantize` node, or the graph output when it is an integer tensor.
    pub fn integer_output(&self) -> Option<&str> {
        if let Some(node) = self.nodes.iter().find(|n| matches!(n.op, Op::Dequantize { .. })) {
            return node.inputs.first().map(String::as_str);
        }
        let out = self.outputs.first()?;
        let t = self.tensors.get(out)?;
        (!t.dtype.is_float()).then_some(out.as_str())
    }
}

//! Activation dumps in DORY's golden text format.

use crate::activation::{Activation, Values};

/// `# name (shape [H, W, C]),` then one value per line with a trailing comma. Integers are
/// written as `9.000,` (as NEMO's QExport does), floats with 6 decimals.
pub fn dory_txt(name: &str, a: &Activation) -> String {
    let dims: Vec<String> = a.shape.iter().map(usize::to_string).collect();
    let mut out = format!("# {name} (shape [{}]),\n", dims.join(", "));
    match &a.values {
        Values::Int(v) => v.iter().for_each(|x| out.push_str(&format!("{x}.000,\n"))),
        Values::Float(v) => v.iter().for_each(|x| out.push_str(&format!("{x:.6},\n"))),
    }
    out
}

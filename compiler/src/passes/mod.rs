//! Graph-to-graph passes, one per file.

pub mod fold_pad;
pub mod requant_shift;

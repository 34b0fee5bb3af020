//! Code emitters of frontnet-compile.
//!
//! Each backend will be a plain module that walks a `DeployPlan` (defined in `frontnet-ir`) and
//! writes sources: `c` for GAP8 with PMSIS / gap_sdk, `rust` for a `no_std` GAP8 crate. Adding a
//! backend never touches another. No backend exists yet: the DeployPlan arrives with the tiler
//! (issue 4) and the C backend with issue 6. This crate is part of the workspace now so that the
//! dependency graph (backends → ir, never → compiler) is fixed from the start.

//! Text filetests (Cranelift's are the model): each `tests/filetests/NAME.test` names a model and
//! planning options; `NAME.expected` next to it holds the plan summary and the text report. A
//! change in tiling, placement or cost shows up as a diff to review; after reviewing it, rerun
//! with `FRONTNET_BLESS=1` to write the new expectations.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is a failed test

use std::path::Path;

use frontnet_compiler::compile::compile;
use frontnet_compiler::cost::operating_point::default_point;
use frontnet_compiler::front::ImportOptions;
use frontnet_compiler::report::{self, plan_summary::render_plan_summary};
use frontnet_compiler::tiler::{PlanOptions, Policy};
use frontnet_tests::*;

/// `key: value` lines (`;` starts a comment): `model` (relative to the project root; a path
/// starting with `reference/` is under ../shared/reference), `policy`, `l1_budget`, `l2_budget`.
fn parse(text: &str, file: &Path) -> (std::path::PathBuf, PlanOptions) {
    let mut model = None;
    let mut opts = PlanOptions::default();
    for line in text.lines().map(|l| l.split(';').next().unwrap_or("").trim()).filter(|l| !l.is_empty()) {
        let (k, v) = line.split_once(':').unwrap_or_else(|| panic!("{}: '{line}' is not 'key: value'", file.display()));
        let v = v.trim();
        match k.trim() {
            "model" => {
                model = Some(match v.strip_prefix("reference/") {
                    Some(rel) => reference(rel),
                    None => project_root().join(v),
                })
            }
            "policy" => opts.policy = if v == "dory" { Policy::Dory } else { Policy::Default },
            "l1_budget" => opts.l1_budget = Some(v.parse().unwrap()),
            "l2_budget" => opts.l2_budget = Some(v.parse().unwrap()),
            other => panic!("{}: unknown key '{other}'", file.display()),
        }
    }
    (model.unwrap_or_else(|| panic!("{}: no 'model:' line", file.display())), opts)
}

/// The first differing line of two texts, for the failure message.
fn first_difference(expected: &str, actual: &str) -> String {
    let (e, a): (Vec<&str>, Vec<&str>) = (expected.lines().collect(), actual.lines().collect());
    let i = e.iter().zip(&a).position(|(x, y)| x != y).unwrap_or(e.len().min(a.len()));
    format!(
        "line {}:\n  expected: {}\n  actual:   {}",
        i + 1,
        e.get(i).copied().unwrap_or("<end>"),
        a.get(i).copied().unwrap_or("<end>")
    )
}

#[test]
fn filetests() {
    let dir = project_root().join("tests/filetests");
    let bless = std::env::var_os("FRONTNET_BLESS").is_some();
    let target = frontnet_compiler::target::builtin("gap8").unwrap();
    let op = default_point(&target).unwrap();
    let mut tests: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("missing {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "test"))
        .collect();
    tests.sort();
    assert!(tests.len() >= 8, "only {} filetests in {}", tests.len(), dir.display());
    let mut failures = Vec::new();
    for test in &tests {
        let (model, opts) = parse(&std::fs::read_to_string(test).unwrap(), test);
        let graph = load(&model, &ImportOptions::default());
        let plan =
            compile(&graph, &target, &opts, Some(&frontnet_backends::c::CBackend::default()), Default::default())
                .unwrap_or_else(|e| panic!("{}: {e}", test.display()));
        let actual =
            format!("{}\n{}", render_plan_summary(&plan), report::render_text(&report::from_plan(&plan, &op).unwrap()));
        let expected_path = test.with_extension("expected");
        if bless {
            std::fs::write(&expected_path, &actual).unwrap();
            continue;
        }
        let expected = std::fs::read_to_string(&expected_path)
            .unwrap_or_else(|e| panic!("{}: {e} (run with FRONTNET_BLESS=1 to write it)", expected_path.display()));
        if expected != actual {
            failures.push(format!("{}: {}", test.display(), first_difference(&expected, &actual)));
        }
    }
    assert!(
        failures.is_empty(),
        "{} filetests differ (review, then FRONTNET_BLESS=1):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

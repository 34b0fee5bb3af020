//! One table per model of what every part of the project says about each layer, joined by
//! the layer's name alone: the report's estimated cycles, `run --plan`'s byte sums (the plan
//! executor), the emitted C's cycles and byte sums under QEMU, the Rust crate's on the host
//! (optional: a cargo build), and the replay's MCAP profile and output topics. A name or a
//! count that differs anywhere is an error naming the source — the acceptance of "one name per
//! layer" (`cargo run --release -p frontnet-tests --bin join-layers`).

use std::path::{Path, PathBuf};
use std::process::Command;

use frontnet_backends::c::CBackend;
use frontnet_backends::rust::RustBackend;
use frontnet_compiler::front::{ImportOptions, Loaded, load_model};
use frontnet_compiler::tiler::PlanOptions;

/// One source's layers: (name, a figure: cycles or a byte sum, when the source has one).
pub struct Source {
    pub what: &'static str,
    pub figure: &'static str,
    pub layers: Vec<(String, Option<u64>)>,
}

/// The model's layers as every source names them; `Err` names the first source whose names
/// differ from the report's.
pub fn join(model: &Path, frame: &Path, work: &Path, with_rust: bool) -> Result<Vec<Source>, String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let graph = load_model(model, &ImportOptions::default()).map_err(|x| e(&x))?;
    let target = frontnet_compiler::target::builtin("gap8").map_err(|x| e(&x))?;
    let c = CBackend::default();
    let plan =
        frontnet_compiler::compile::compile(&graph, &target, &PlanOptions::default(), Some(&c), Default::default())
            .map_err(|x| e(&x))?;
    let op = frontnet_compiler::cost::operating_point::default_point(&target).map_err(|x| e(&x))?;
    let report = frontnet_compiler::report::from_plan(&plan, &op).map_err(|x| e(&x))?;
    let mut sources = vec![Source {
        what: "report (estimate)",
        figure: "cycles",
        layers: report.layers.iter().map(|l| (l.name.clone(), l.deploy.as_ref().map(|d| d.cycles))).collect(),
    }];
    let ran = frontnet_compiler::run::run_plan(plan.clone(), frame).map_err(|x| e(&x))?;
    sources.push(Source {
        what: "run --plan",
        figure: "byte sum",
        layers: ran.trace.layers.iter().map(|(n, v)| (n.clone(), Some(u64::from(v.byte_sum())))).collect(),
    });
    let bytes = frame_bytes(&graph, frame)?;
    let c_dir = work.join("c");
    frontnet_compiler::emit::write_folder(&c, &plan, &c_dir).map_err(|x| e(&x))?;
    let qemu = crate::cbuild::qemu(&c_dir, &bytes)?;
    sources.push(json_layers("emitted C (QEMU)", &qemu)?);
    if with_rust {
        let rust_dir = work.join("rust");
        frontnet_compiler::emit::write_folder(&RustBackend, &plan, &rust_dir).map_err(|x| e(&x))?;
        let input = work.join("input.bin");
        std::fs::write(&input, &bytes).map_err(|x| e(&x))?;
        let out = Command::new("cargo")
            .env_remove("RUSTC_WORKSPACE_WRAPPER")
            .args(["run", "-q", "--release", "--example", "host", "--"])
            .arg(&input)
            .current_dir(&rust_dir)
            .output()
            .map_err(|x| e(&x))?;
        if !out.status.success() {
            return Err(format!("the Rust crate's host example: {}", String::from_utf8_lossy(&out.stderr)));
        }
        sources.push(json_layers("Rust crate (host)", &String::from_utf8_lossy(&out.stdout))?);
    }
    let folder = work.join("frames");
    std::fs::create_dir_all(&folder).map_err(|x| e(&x))?;
    std::fs::copy(frame, folder.join("frame000.pgm")).map_err(|x| e(&x))?;
    let mcap = work.join("replay.mcap");
    let opts = frontnet_compiler::replay::ReplayOptions { frame_id: "drone".into(), ..Default::default() };
    frontnet_compiler::replay::replay(Loaded::Model(graph), &folder, &mcap, &opts, &target).map_err(|x| e(&x))?;
    for (topic, what, figure, key) in [
        ("/frontnet/profile", "MCAP /frontnet/profile", "cycles", "cycles"),
        ("/frontnet/output", "MCAP /frontnet/output", "byte sum", "byte_sum"),
    ] {
        let message = first_message(&mcap, topic)?;
        sources.push(Source { what, figure, layers: layers_of(&message, key).ok_or(format!("{topic}: no layers"))? });
    }
    let names = |s: &Source| s.layers.iter().map(|l| l.0.clone()).collect::<Vec<_>>();
    let expected = names(&sources[0]);
    for s in &sources[1..] {
        if names(s) != expected {
            return Err(format!("{} names the layers {:?}, the report {expected:?}", s.what, names(s)));
        }
    }
    Ok(sources)
}

/// The frame as the network's input bytes.
fn frame_bytes(graph: &frontnet_ir::Graph, frame: &Path) -> Result<Vec<u8>, String> {
    let tensor = graph.tensor(&graph.inputs[0]).map_err(|e| e.to_string())?;
    let input = frontnet_runtime_host::input::load_input(frame, tensor).map_err(|e| e.to_string())?;
    Ok(input.as_int().ok_or("an integer input")?.iter().map(|&v| v as u8).collect())
}

/// The layers of a run's JSON as the emitted code prints it.
fn json_layers(what: &'static str, text: &str) -> Result<Source, String> {
    let start = text.find('{').ok_or(format!("{what}: no JSON in {text}"))?;
    let end = text.rfind('}').ok_or(format!("{what}: no JSON in {text}"))? + 1;
    let v: serde_json::Value = serde_json::from_str(&text[start..end]).map_err(|e| format!("{what}: {e}"))?;
    Ok(Source { what, figure: "cycles", layers: layers_of(&v, "cycles").ok_or(format!("{what}: no layers"))? })
}

fn layers_of(v: &serde_json::Value, key: &str) -> Option<Vec<(String, Option<u64>)>> {
    v["layers"]
        .as_array()
        .map(|ls| ls.iter().map(|l| (l["name"].as_str().unwrap_or("").to_string(), l[key].as_u64())).collect())
}

fn first_message(mcap: &Path, topic: &str) -> Result<serde_json::Value, String> {
    let bytes = std::fs::read(mcap).map_err(|e| e.to_string())?;
    for m in mcap::MessageStream::new(&bytes).map_err(|e| e.to_string())? {
        let m = m.map_err(|e| e.to_string())?;
        if m.channel.topic == topic {
            return serde_json::from_slice(&m.data).map_err(|e| e.to_string());
        }
    }
    Err(format!("{}: no {topic} message", mcap.display()))
}

/// The joined table as text: a row per layer, a column per source.
pub fn table(sources: &[Source]) -> String {
    let mut out = format!("{:<16}", "layer");
    for s in sources {
        out.push_str(&format!("  {:>24}", format!("{} {}", s.what, s.figure)));
    }
    out.push('\n');
    for (i, (name, _)) in sources[0].layers.iter().enumerate() {
        out.push_str(&format!("{name:<16}"));
        for s in sources {
            let v = s.layers[i].1.map_or("-".to_string(), |v| v.to_string());
            out.push_str(&format!("  {v:>24}"));
        }
        out.push('\n');
    }
    out
}

/// The shipped models and the sample frame of each.
pub fn shipped() -> Vec<(PathBuf, PathBuf)> {
    crate::VARIANTS
        .iter()
        .map(|v| {
            (crate::project_root().join(format!("examples/frontnet-{v}/model.json")), crate::image(v, "sample-87"))
        })
        .collect()
}

//! Joins, by layer name alone, what the report, `run --plan`, the emitted C (QEMU), the Rust
//! crate and the replay's MCAP topics say about each layer of the shipped models, and prints
//! one table per model; exits 1 naming the source whose layer names differ:
//!
//!     cargo run --release -p frontnet-tests --bin join-layers [-- --no-rust]
//!
//! Needs the RV32 cross compiler, picolibc and QEMU (scripts/test.sh installs them).

fn main() {
    let with_rust = !std::env::args().any(|a| a == "--no-rust");
    let work = std::env::temp_dir().join(format!("frontnet-join-layers-{}", std::process::id()));
    let mut failed = false;
    for (model, frame) in frontnet_tests::layer_join::shipped() {
        let name =
            model.parent().and_then(|p| p.file_name()).map_or(String::new(), |n| n.to_string_lossy().into_owned());
        match frontnet_tests::layer_join::join(&model, &frame, &work.join(&name), with_rust) {
            Ok(sources) => println!("{name}\n{}", frontnet_tests::layer_join::table(&sources)),
            Err(e) => {
                eprintln!("error: {name}: {e}");
                failed = true;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    std::process::exit(i32::from(failed));
}

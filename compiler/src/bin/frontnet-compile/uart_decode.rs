//! `uart-decode`: the AI-deck application's UART capture as poses.

use std::path::PathBuf;

use clap::Args;
use frontnet_compiler::CompileError;

use crate::common::Format;

#[derive(Args)]
pub struct UartDecode {
    /// The captured bytes.
    file: PathBuf,
    /// text: a table; json: one JSON object per message.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    format: Format,
}

impl UartDecode {
    /// Prints the poses of a UART capture.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { file, format } = self;
        use frontnet_runtime_host::files::{IMAGE_FILE_LIMIT, read_regular};
        let bytes = read_regular(&file, IMAGE_FILE_LIMIT).map_err(|e| CompileError::file(file.display(), e))?;
        let d = frontnet_compiler::uart::decode(&bytes);
        for p in &d.poses {
            match format {
                Format::Json => {
                    println!("{}", serde_json::to_string(p).map_err(|e| CompileError::Onnx(e.to_string()))?)
                }
                Format::Text => println!(
                    "{:>8}  v{}  {:>12}  x {:>10.4}  y {:>10.4}  z {:>10.4}  phi {:>8.4}",
                    p.offset,
                    p.version,
                    p.timestamp_us.map_or("-".to_string(), |t| format!("{t} us")),
                    p.x,
                    p.y,
                    p.z,
                    p.phi
                ),
            }
        }
        eprintln!(
            "{}: {} messages, {} bytes skipped, {} cut short by the next header, {} truncated",
            file.display(),
            d.poses.len(),
            d.skipped_bytes,
            d.cut,
            d.truncated
        );
        Ok(())
    }
}

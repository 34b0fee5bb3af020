#!/usr/bin/env bash
# The project's test command: builds everything and runs every test against the external
# references in ../shared/reference (relative to the project root).
# Installs nothing yet: the workspace needs only the Rust toolchain. (The RISC-V cross compiler
# and QEMU join here with the C backend.)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -d ../shared/reference ]; then
  echo "error: the external reference data is missing: expected $(cd .. && pwd)/shared/reference" >&2
  exit 1
fi
cargo test --workspace --all-targets --locked "$@"
cargo test --workspace --doc --locked

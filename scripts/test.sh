#!/usr/bin/env bash
# The project's test command: builds everything and runs every test against the external
# references in ../shared/reference (relative to the project root).
# The emitted C is built with the host's cc and make: installed from Debian when missing.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v cc >/dev/null || ! command -v make >/dev/null; then
  echo "installing the host C compiler and make (needed by the C backend tests)" >&2
  if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq gcc make; else sudo apt-get update -qq && sudo apt-get install -y -qq gcc make; fi
fi
if [ ! -d ../shared/reference ]; then
  echo "error: the external reference data is missing: expected $(cd .. && pwd)/shared/reference" >&2
  exit 1
fi
cargo test --workspace --all-targets --locked "$@"
cargo test --workspace --doc --locked

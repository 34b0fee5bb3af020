#!/usr/bin/env bash
# The project's test command: builds everything and runs every test against the external
# references in ../shared/reference (relative to the project root).
# The emitted C is built with the host's cc and make: installed from Debian when missing.
set -euo pipefail
cd "$(dirname "$0")/.."
# The emitted C is built with the host's cc and make, and cross-compiled for 32-bit RISC-V and
# run under QEMU: the Debian packages are installed when missing.
need=()
command -v cc >/dev/null || need+=(gcc)
command -v make >/dev/null || need+=(make)
command -v riscv64-unknown-elf-gcc >/dev/null || need+=(gcc-riscv64-unknown-elf)
[ -e /usr/lib/picolibc/riscv64-unknown-elf/picolibc.specs ] || dpkg -s picolibc-riscv64-unknown-elf >/dev/null 2>&1 || need+=(picolibc-riscv64-unknown-elf)
command -v qemu-system-riscv32 >/dev/null || need+=(qemu-system-misc)
# The HTML report is checked in a real headless browser.
[ -n "${FRONTNET_CHROMIUM:-}" ] || command -v chromium >/dev/null || command -v chromium-browser >/dev/null || need+=(chromium)
if [ ${#need[@]} -gt 0 ]; then
  echo "installing ${need[*]} (the C backend tests build and run the emitted code; the HTML report opens in chromium)" >&2
  sudo_cmd=""
  [ "$(id -u)" = 0 ] || sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${need[@]}" >/dev/null
fi
# The Rust backend's emitted crates are also built for bare-metal rv32imc (GAP8's cores).
if ! rustup target list --installed 2>/dev/null | grep -qx riscv32imc-unknown-none-elf; then
  echo "installing the Rust target riscv32imc-unknown-none-elf (the Rust backend's bare-metal build)" >&2
  rustup target add riscv32imc-unknown-none-elf
fi
if [ ! -d ../shared/reference ]; then
  echo "error: the external reference data is missing: expected $(cd .. && pwd)/shared/reference" >&2
  exit 1
fi
command -v cargo-nextest >/dev/null || {
  echo "installing cargo-nextest (the test runner: it spreads every test of every binary over the cores)" >&2
  cargo install --locked cargo-nextest
}
# Every scratch folder and build of this run lives under one folder, removed when every test
# passed and kept (and named) when one failed.
scratch=$(pwd)/target/test-scratch/run-$$
rm -rf "$scratch"
mkdir -p "$scratch"
export FRONTNET_TEST_SCRATCH="$scratch" FRONTNET_CACHE_DIR="$scratch/cache"
status=0
cargo nextest run --workspace --locked "$@" || status=$?
# The benchmarks' one-call smoke runs (harness-less binaries, which nextest does not list) and the doc tests.
[ $status -ne 0 ] || cargo test --workspace --bench '*' --locked || status=$?
[ $status -ne 0 ] || cargo test --workspace --doc --locked || status=$?
if [ $status -eq 0 ]; then
  rm -rf "$scratch"
else
  echo "tests failed: their folders are kept in $scratch" >&2
fi
exit $status

#!/usr/bin/env bash
# Regenerates the shipped example models in examples/ from the external references.
# The integer model.json files are NEMO's integer-deployable ONNX imported by frontnet-compile
# (bit-exact with NEMO by test), with QExport's dequantization and NEMO's float FC bias.
set -euo pipefail
cd "$(dirname "$0")/.."
REF=../shared/reference/pulp-frontnet
[ -d "$REF" ] || { echo "missing $REF (the external reference data)" >&2; exit 1; }
cargo build --release -q -p frontnet-compiler
BIN=target/release/frontnet-compile
for v in 160x32 160x16 80x32; do
  dir=examples/frontnet-$v
  mkdir -p "$dir"
  size=160x96; [ "$v" = 80x32 ] && size=80x48
  "$BIN" import "$REF/frontnet-$v.nemo-id.onnx" -o "$dir/model.json" \
    --dequant "$REF/nemo-id/$v/output_dequant.txt" --nemo-fc-bias
  cp "$REF/images/sample-87.$size.pgm" "$dir/sample-87.pgm"
  "$BIN" run "$dir/model.json" --input "$dir/sample-87.pgm" --format json > "$dir/expected-output.json"
done

#!/usr/bin/env bash
# Regenerates the shipped example models in examples/ from the external references:
#   model.json        the quantizer's integer network, from the authors' QAT float model and
#                     QAT parameters (bit-exact with NEMO's integer-deployable network, by test)
#   model.float.json  the original full-precision network, imported from its ONNX export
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
  cp "$REF/images/sample-87.$size.pgm" "$dir/sample-87.pgm"
  chmod 644 "$dir/sample-87.pgm"
  "$BIN" quantize "$REF/frontnet-$v.qat-float.onnx" --qat "$REF/frontnet-$v.qat.json" -o "$dir/model.json" > /dev/null
  "$BIN" import "$REF/frontnet-$v.float.onnx" -o "$dir/model.float.json"
  "$BIN" run "$dir/model.json" --input "$dir/sample-87.pgm" --format json > "$dir/expected-output.json"
  "$BIN" run "$dir/model.float.json" --input "$dir/sample-87.pgm" --format json > "$dir/expected-output.float.json"
done

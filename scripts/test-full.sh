#!/usr/bin/env bash
# The full tier: what scripts/test.sh samples, run in full, in the release profile (an hour or
# more on 2 cores). Everything scripts/test.sh runs, and besides:
# - 10,000 random networks on every path (the emitted C on every 5th, QEMU on every 500th), where
#   the test tier runs 500 (C on every 8th, QEMU on every 100th);
# - the Rust backend's QEMU example under every option set of every deployed model, where the
#   test tier runs it under the default options;
# - 100,000 structure-aware mutants per input format (FRONTNET_MUTANTS), where it runs 5,000;
# - every number of the shipped models' plans mutated (FRONTNET_PLAN_MUTANTS=all, about 2,500
#   per plan), where it takes 24 per plan.
# The corpus writer (write_the_seed_corpus) is a tool, not a check: it is not run.
set -euo pipefail
cd "$(dirname "$0")/.."
export FRONTNET_MUTANTS="${FRONTNET_MUTANTS:-100000}"
export FRONTNET_PLAN_MUTANTS="${FRONTNET_PLAN_MUTANTS:-all}"
export FRONTNET_CODE_MODEL_PLANS="${FRONTNET_CODE_MODEL_PLANS:-200}"
exec scripts/test.sh --profile full --cargo-profile release --run-ignored all -E 'not test(write_the_seed_corpus)' "$@"

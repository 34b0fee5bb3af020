#!/usr/bin/env python3
"""Collects GVSoC cycle measurements into compiler/targets/gap8-gvsoc-cycles.json.

Each argument is RUN=FOLDER: RUN names the model, policy and L1 budget as
`MODEL:POLICY[:L1_BUDGET]` (MODEL relative to the project root), FOLDER is what
../shared/tools/gvsoc/10-run-emitted.sh MODEL POLICY FOLDER nock wrote (its result.json: the
emitted GAP8 main's JSON, built without checksums). --planned-with TARGET names the target file
the folders were emitted with: its fitted parameters are recorded with each run, so that
`frontnet-compile fit-cycles` re-plans exactly what was measured.

    scripts/gvsoc_cycles.py --planned-with compiler/targets/gap8.json \\
        examples/frontnet-80x32/model.json:default=OUT/80x32-default ... > compiler/targets/gap8-gvsoc-cycles.json
"""
import argparse
import json
import re
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--planned-with", required=True, help="the target file the folders were emitted with")
    ap.add_argument("--source", default="", help="where and how the cycles were measured")
    ap.add_argument("runs", nargs="+", help="MODEL:POLICY[:L1_BUDGET]=FOLDER")
    a = ap.parse_args()
    params = json.load(open(a.planned_with))["parameters"]
    # The parameters fit-cycles sets (their source names it): what planning read of the cost model.
    planned_with = {k: p["value"] for k, p in params.items() if "fit-cycles" in p["source"]}
    runs = []
    for spec in a.runs:
        what, folder = spec.split("=", 1)
        parts = what.split(":")
        model, policy = parts[0], parts[1]
        l1 = int(parts[2]) if len(parts) > 2 else None
        result = json.load(open(f"{folder}/result.json"))
        # The L2 budget the emitted plan had: `-o` re-plans with the measured code reserve.
        budget = re.search(r"NETWORK_L2_BYTES \d+u /\* used of the (\d+) B budget", open(f"{folder}/network.h").read())
        if not budget:
            sys.exit(f"{folder}/network.h does not state the L2 budget")
        if "network_cycles" not in result:
            sys.exit(f"{folder}/result.json has no network_cycles (an older emitted main?)")
        if any(layer.get("crc32", 0) for layer in result["layers"]):
            sys.exit(f"{folder}: built with checksums; measure with 10-run-emitted.sh ... nock")
        runs.append({
            "model": model, "policy": policy, "l1_budget": l1, "l2_budget": int(budget.group(1)),
            "planned_with": planned_with,
            "network_cycles": result["network_cycles"],
            "layers": [{"name": layer["name"], "cycles": layer["cycles"]} for layer in result["layers"]],
        })
    out = {
        "description": "Cluster cycles of the emitted GAP8 code per layer and per frame (network only), measured on "
                       "GVSoC; the data the cycle model is fitted to (frontnet-compile fit-cycles).",
        "source": a.source,
        "fc_mhz": 250, "cl_mhz": 175,
        "runs": runs,
    }
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()

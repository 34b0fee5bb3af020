#!/usr/bin/env python3
"""Rewrites the measured tables of docs/cost-model.md from the binary's own output.

After a refit (`fit-cycles --write`, `fit-power --write`, then a release build so the built-in
target file is the new one), this regenerates: the fitted cycle coefficients, the shipped models'
layers and every frame against GVSoC (`fit-cycles`), the power coefficients and residuals
(`fit-power`), the validation rows and the default-policy estimates (the report's JSON). Each
table sits between `<!-- NAME -->` and `<!-- /NAME -->` markers.

    cargo build --release -p frontnet-compiler && python3 scripts/cost_model_tables.py
"""
import json
import os
import re
import subprocess

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
BIN = os.path.join(ROOT, "target", "release", "frontnet-compile")
DOC = os.path.join(ROOT, "docs", "cost-model.md")
MEASURED = os.path.join(ROOT, "compiler", "targets", "gap8-gvsoc-cycles.json")


def run(*args):
    return subprocess.run([BIN, *args], cwd=ROOT, check=True, capture_output=True, text=True).stdout


def number(v):
    """Thousands separators for big values, four significant digits for small ones."""
    if abs(v) >= 100:
        return f"{round(v):,}"
    return f"{v:.4g}"


def signed_percent(text):
    return text if text.startswith("-") else text


def cycle_tables():
    out = run("fit-cycles", "--measurements", MEASURED, "--root", ".")
    target = json.load(open(os.path.join(ROOT, "compiler", "targets", "gap8.json")))["parameters"]
    fitted = [(k, p["value"]) for k, p in target.items() if "fit-cycles" in p["source"]]
    coefficients = ["| fitted coefficient | value |", "|---|---|"] + [f"| `{k}` | {number(v)} |" for k, v in fitted]
    layers = ["| model | layer | GVSoC | estimate | error |", "|---|---|---|---|---|"]
    frames = ["| frame | GVSoC | estimate | error |", "|---|---|---|---|"]
    in_frames = False
    shipped = re.compile(r"^examples/frontnet-(\d+x\d+)/model\.json default (\S+)\s+(\d+)\s+(\d+)\s+(-?[\d.]+%)$")
    frame = re.compile(r"^(.*?)\s+(\d+)\s+(\d+)\s+(-?[\d.]+%)$")
    seen = set()
    summaries = []
    for line in out.splitlines():
        line = line.rstrip()
        if line.startswith("layers:") or line.startswith("frames:"):
            summaries.append(line)
        if line.startswith("frame "):
            in_frames = True
            continue
        if not in_frames:
            m = shipped.match(line)
            if m and (m.group(1), m.group(2)) not in seen:
                seen.add((m.group(1), m.group(2)))
                layers.append(f"| {m.group(1)} | {m.group(2)} | {int(m.group(3)):,} | {int(m.group(4)):,} | {m.group(5)} |")
        else:
            m = frame.match(line)
            if m:
                frames.append(f"| {m.group(1)} | {int(m.group(2)):,} | {int(m.group(3)):,} | {m.group(4)} |")
    return {"coefficients": coefficients, "layers": layers, "frames": frames + [""] + summaries}


def power_tables():
    out = run("fit-power").splitlines()
    k = re.compile(r"^\s+(FC|cluster)\s+k = ([\d.]+) .*L = ([\d.]+) mW")
    coef = ["| coefficient | fitted value |", "|---|---|"]
    for line in out:
        m = k.match(line)
        if m:
            coef.append(f"| {m.group(1)} switching | {m.group(2)} mW/(MHz·V²) |")
            leak = float(m.group(3))
            coef.append(f"| {m.group(1)} leakage | {m.group(3)} mW at 1 V |" if leak > 0 else
                        f"| {m.group(1)} leakage | 0 (pinned: the least-squares value is negative; the data cannot separate it from switching) |")
    rows = ["| measurement | measured | model | error |", "|---|---|---|---|"]
    row = re.compile(r"^(frontnet-\S+ at .*?): (.*?) (mW|ms)(.*?)\s+([\d.]+)\s+([\d.]+)\s+(-?[\d.]+%)$")
    for line in out:
        m = row.match(line.rstrip())
        if m and m.group(3) == "mW":
            rows.append(f"| {m.group(1)}: {m.group(2)}{m.group(4)} | {m.group(5)} mW | {m.group(6)} mW | {m.group(7)} |")
    return {"power-coefficients": coef, "power-residuals": rows}


def estimates():
    rows = ["| model | default policy | `--policy dory` |", "|---|---|---|"]
    for v in ["160x32", "160x16", "80x32"]:
        cells = []
        for policy in ["default", "dory"]:
            r = json.loads(run(f"examples/frontnet-{v}/model.json", "--policy", policy, "--format", "json"))["totals"]
            cells.append(f"{r['latency_ms']:.2f} ms, {r['fps']:.0f} frame/s, {r['energy_mj']:.3f} mJ/frame")
        rows.append(f"| {v.replace('x', '×')} | {cells[0]} | {cells[1]} |")
    return {"estimates": rows}


def main():
    doc = open(DOC).read()
    tables = {**cycle_tables(), **power_tables(), **estimates()}
    for name, lines in tables.items():
        pattern = re.compile(rf"(<!-- {name} -->\n).*?(\n<!-- /{name} -->)", re.S)
        if not pattern.search(doc):
            raise SystemExit(f"docs/cost-model.md has no <!-- {name} --> ... <!-- /{name} --> block")
        doc = pattern.sub(lambda m: m.group(1) + "\n".join(lines) + m.group(2), doc)
    open(DOC, "w").write(doc)
    print(f"rewrote {len(tables)} tables of docs/cost-model.md")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""The accuracy of the simulated rig's RK4 sub-steps (docs/model.md): `heli sim --json` of
the `steps` and `report` scenarios on configs/sim.toml and configs/report.toml with
`[sim] substeps` = 1, 2, 4 and 16, every step's rise time, overshoot and final error against
16 sub-steps, and the touchdown time of the same flight with `--land` (the last tick the true
elevation is above the table, from `heli log csv`). Prints a Markdown table and, per sub-step
count, the largest deviation in units of the tolerance (1 % or 1e-4 absolute, whichever is
larger; at most 1 passes).

    scripts/substeps-table.py [HELI [REFERENCE]]   (default $CARGO_TARGET_DIR/release/heli)

With REFERENCE (another build of heli), the 16-sub-step column is that build's, the others
HELI's: the same table against the code before a change. SUBSTEPS="32 1" compares other
counts with 16; CONFIGS="sim.toml sim-e-lambda.toml" other files of configs/; SEED=n
another seed of the encoder noise.
"""
import csv, io, json, os, re, subprocess, sys, tempfile

heli = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.environ.get("CARGO_TARGET_DIR", "target"), "release", "heli")
reference = sys.argv[2] if len(sys.argv) > 2 else heli
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
tmp = tempfile.mkdtemp()
# The sub-step counts compared with 16 (the first); SUBSTEPS="16 4" for fewer.
COUNTS = [16] + [int(n) for n in os.environ.get("SUBSTEPS", "4 2 1").split() if n != "16"]
REST = -0.5  # [sim] rest_elevation_rad of both configs


def config(name, substeps):
    text = open(os.path.join(root, "configs", name)).read()
    text, n = re.subn(r"(?m)^substeps = \d+", f"substeps = {substeps}", text)
    assert n == 1, name
    # SEED=n flies another sample of the noise (the configs' `[sim] seed`, 1, otherwise).
    if "SEED" in os.environ:
        text, n = re.subn(r"(?m)^seed = \d+", f"seed = {int(os.environ['SEED'])}", text)
        assert n == 1, name
    path = os.path.join(tmp, f"{substeps}-{name}")
    open(path, "w").write(text)
    return path


def fly(name, scenario, substeps):
    binary = reference if substeps == 16 else heli
    c = config(name, substeps)
    out = subprocess.run([binary, "sim", "--config", c, "--scenario", scenario, "--json"],
                         check=True, capture_output=True, text=True).stdout
    j = json.loads(out)
    figures = []
    for axis in ("pitch", "elevation_rate"):
        for k, s in enumerate(j["tracking"][axis]["steps"]):
            tag = f"{axis} {k + 1}"
            figures.append((tag + " rise s", s["rise_s"]))
            figures.append((tag + " overshoot", s["overshoot"]))
            figures.append((tag + " final error", s["final_error"]))
    log = os.path.join(tmp, "land.cbor")
    subprocess.run([binary, "sim", "--config", c, "--scenario", scenario, "--land", "--log", log],
                   check=True, capture_output=True)
    rows = csv.DictReader(io.StringIO(subprocess.run(
        [binary, "log", "csv", log], check=True, capture_output=True, text=True).stdout))
    up = [float(r["time_s"]) for r in rows if float(r["true_e"]) > REST + 1e-9]
    figures.append(("touchdown s", up[-1] if up else float("nan")))
    return figures


def tolerance(ref):
    return max(0.01 * abs(ref), 1e-4)


worst = {}
print("| config | scenario | figure | 16 sub-steps | " + " | ".join(map(str, COUNTS[1:])) + " |")
print("|---" * (len(COUNTS) + 3) + "|")
# CONFIGS="sim.toml sim-e-lambda.toml" for others (files of configs/).
for name in os.environ.get("CONFIGS", "sim.toml report.toml").split():
    for scenario in ("steps", "report"):
        runs = {n: fly(name, scenario, n) for n in COUNTS}
        for i, (label, ref) in enumerate(runs[16]):
            cells = []
            for n in COUNTS[1:]:
                v = runs[n][i][1]
                if ref is None or v is None:
                    cells.append("n/a" if v is None else f"{v:.4g}")
                    if (ref is None) != (v is None):
                        worst[n] = float("inf")
                    continue
                dev = abs(v - ref) / tolerance(ref)
                worst[n] = max(worst.get(n, 0.0), dev)
                cells.append(f"{v:.6g} ({dev:.2f})")
            r = "n/a" if ref is None else f"{ref:.6g}"
            print(f"| {name} | {scenario} | {label} | {r} | " + " | ".join(cells) + " |")
print()
for n in COUNTS[1:]:
    print(f"substeps {n}: largest deviation {worst[n]:.3f} of the tolerance")

#!/usr/bin/env bash
# The daemon's wake-up latency against cyclictest's, measured one after the other on this
# machine: `heli run` flying the simulated rig (the real loop, real-time setup and all) and
# `cyclictest -m -p 80 -i 1000` (Debian's rt-tests, installed if missing), same duration.
# Prints both p99s and their ratio; exits 1 if heli's p99 is more than 1.5 times cyclictest's.
#
#   scripts/latency-compare.sh [SECONDS]      (default 30; needs root for SCHED_FIFO)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-30}"

if ! command -v cyclictest >/dev/null 2>&1; then
  echo "installing rt-tests (cyclictest)..." >&2
  apt-get update -qq >/dev/null && apt-get install -y -qq rt-tests >/dev/null
fi
cargo build --release -q

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
./target/release/heli run --config configs/sim.toml --scenario hover --duration "$seconds" --json > "$tmp/heli.json" 2>/dev/null
loops=$(( seconds * 1000 ))
cyclictest -m -p 80 -i 1000 -l "$loops" -q -h 100000 > "$tmp/cyclictest.txt" 2>/dev/null

python3 - "$tmp/heli.json" "$tmp/cyclictest.txt" <<'PY'
import json, sys
heli = json.load(open(sys.argv[1]))
counts, total, over = [], 0, 0
for line in open(sys.argv[2]):
    if line.startswith("#"):
        if "Histogram Overflows" in line:
            over = int(line.split(":")[1].split()[0])
        continue
    parts = line.split()
    if len(parts) >= 2 and parts[0].isdigit():
        us, n = int(parts[0]), int(parts[1])
        counts.append((us, n)); total += n
def pct(q):
    need = q * (total + over); seen = 0
    for us, n in counts:
        seen += n
        if seen >= need:
            return us
    return float("inf")
c50, c99, c999 = pct(0.5), pct(0.99), pct(0.999)
cmax = max((us for us, n in counts if n), default=0)
h = heli["latency_us"]
print(f"heli run:   p50 {h['p50']:.1f} us  p99 {h['p99']:.1f} us  p99.9 {h['p999']:.1f} us  max {h['max']:.1f} us  ({h['samples']} ticks, {heli['missed_periods']} missed, {heli['realtime']})")
print(f"cyclictest: p50 {c50} us  p99 {c99} us  p99.9 {c999} us  max {cmax} us  ({total} loops, {over} over 100 ms)")
ratio = h["p99"] / max(c99, 1)
print(f"p99 ratio heli / cyclictest: {ratio:.2f} (must be <= 1.5)")
sys.exit(0 if ratio <= 1.5 else 1)
PY

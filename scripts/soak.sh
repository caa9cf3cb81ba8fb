#!/usr/bin/env bash
# Soak: the daemon flying for a long time, as the service does, and what it costs over the run.
#   1. `heli run` on the simulated rig (configs/sim.toml, the report scenario, then hover) for
#      SIM_SECONDS (default 3600) at 1 kHz, logging every tick;
#   2. `heli run` over the emulated serial board (`heli emulate-rig`, configs/hil-emulated.toml,
#      on a pseudo-terminal) for SERIAL_SECONDS (default 600).
# For each it reports the exit status, dropped records, missed periods, the longest stall, the
# resident memory a minute in and at the end (sampled from /proc/PID/status every 10 s), and the
# log's size. Not part of the default tests (an hour and ten minutes).
#
# Usage: scripts/soak.sh [SIM_SECONDS] [SERIAL_SECONDS]   (outputs kept in $SOAK_DIR, default
# a new directory under /tmp)
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
sim_s="${1:-3600}"
serial_s="${2:-600}"
dir="${SOAK_DIR:-$(mktemp -d /tmp/heli-soak.XXXXXX)}"
mkdir -p "$dir"
bin="$root/target/release/heli"
cargo build --release --manifest-path "$root/Cargo.toml" --bin heli >&2

rss_kb() { awk '/^VmRSS/ {print $2}' "/proc/$1/status" 2>/dev/null || echo 0; }

# watch PID NAME: samples the resident memory every 10 s into $dir/NAME.rss until PID exits.
watch() {
    local pid=$1 name=$2 t=0
    : >"$dir/$name.rss"
    while kill -0 "$pid" 2>/dev/null; do
        echo "$t $(rss_kb "$pid")" >>"$dir/$name.rss"
        sleep 10
        t=$((t + 10))
    done
}

# report NAME: one line from the run's JSON summary and its memory samples.
report() {
    local name=$1 code=$2
    python3 - "$dir/$name.json" "$dir/$name.rss" "$code" "$name" <<'EOF'
import json, os, sys
summary, rss, code, name = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
s = json.load(open(summary))
samples = [tuple(map(int, l.split())) for l in open(rss) if l.split() and int(l.split()[1]) > 0]
start = next((kb for t, kb in samples if t >= 60), samples[0][1] if samples else 0)
end = samples[-1][1] if samples else 0
log = s.get("log")
size = os.path.getsize(log) / 1e6 if log and os.path.exists(log) else float("nan")
print(
    f"soak {name}: exit {code} ({s['exit_reason']}), {s['duration_s']:.0f} s, {s['ticks']} ticks, "
    f"{s['dropped_records']} records dropped, {s['missed_periods']} missed periods, "
    f"longest stall {1000 * s['longest_stall_s']:.1f} ms, wake-up latency p99 {s['latency_us']['p99']:.0f} us, "
    f"max {s['latency_us']['max']:.0f} us; resident {start / 1024:.1f} MB at 1 min, {end / 1024:.1f} MB at the end "
    f"(growth {(end - start) / 1024:+.2f} MB); log {size:.0f} MB"
)
EOF
}

echo "soak: outputs in $dir" >&2

# 1. The simulated rig.
"$bin" run --config "$root/configs/sim.toml" --scenario report --duration "$sim_s" \
    --log "$dir/sim.cbor" --json >"$dir/sim.json" 2>"$dir/sim.err" &
pid=$!
watch "$pid" sim &
wait "$pid" && code=0 || code=$?
wait
report sim "$code"

# 2. The emulated serial board.
link="$dir/heli-io"
"$bin" emulate-rig --config "$root/configs/hil-emulated.toml" --pty --link "$link" \
    --duration "$((serial_s + 30))" >"$dir/emulator.out" 2>&1 &
emulator=$!
for _ in $(seq 50); do [[ -e $link ]] && break; sleep 0.1; done
"$bin" run --config "$root/configs/hil-emulated.toml" --port "$link" --scenario report \
    --duration "$serial_s" --log "$dir/serial.cbor" --json >"$dir/serial.json" 2>"$dir/serial.err" &
pid=$!
watch "$pid" serial &
wait "$pid" && code=0 || code=$?
wait "$!" 2>/dev/null || true
kill "$emulator" 2>/dev/null || true
wait "$emulator" 2>/dev/null || true
report serial "$code"
python3 -c "import json; l=json.load(open('$dir/serial.json'))['link']; print(f\"soak serial line: {l['samples']} samples, {l['crc_errors']} CRC errors, {l['frame_errors']} frame errors, {l['lost_samples']} lost, error rate {l['error_rate']:.4f}\")"
rm -f "$dir/sim.cbor" "$dir/serial.cbor"

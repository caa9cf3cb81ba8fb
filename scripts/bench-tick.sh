#!/usr/bin/env bash
# Instructions per control tick, counted by callgrind, against the targets of issue 15:
#   - the lockstep sim, `heli sim --config configs/sim.toml --scenario steps`, with `--log`
#     (the entries encoded and written on the log's thread: both threads are counted) and
#     without;
#   - the daemon's tick on the simulated rig: crates/runtime/examples/tick_count.rs, the real
#     control loop (`ControlThread::run`: wake, the rig's physics step, read, estimate,
#     supervise, control, write, record, stage timings, ring push, status) of the same
#     flight on a manual clock that never sleeps.
# Per tick is (instructions of a LONG-second run - those of a SHORT-second one) / (ticks
# between them): start-up, the gain design and the log's header cancel out. Every count is
# taken twice and the two per-tick figures must agree to 0.5 %.
# Then the whole-run wall time of 60 s with the log (`heli sim ... --duration 60 --log F`,
# process start to exit: design, loop, log written and closed), median of 5 runs, as a
# real-time factor.
#
#   scripts/bench-tick.sh [--no-wall]
#
# HELI and TICK_COUNT name other binaries to measure (an older build, for a before/after;
# then nothing is built).
#
# Prints one line per figure with its ratio to the target; exits 1 if any is over its
# target, 2 if a measurement failed. Honours CARGO_TARGET_DIR. Installs valgrind with
# apt-get if it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
# EPOCHREALTIME (bash 5) prints the locale's decimal point: the C locale's, for awk.
export LC_ALL=C
config=configs/sim.toml
scenario=steps
long=15
short=5
sim_log_target=4000
sim_target=2500
daemon_target=3500
speed_target=2000

wall=1
if [ "${1:-}" = "--no-wall" ]; then wall=0; fi
# Checked before the counts, so that a run that cannot time the wall fails at once.
if [ "$wall" -eq 1 ] && [ -z "${EPOCHREALTIME:-}" ]; then
  echo "bench-tick.sh needs bash 5 or later to time the whole run (EPOCHREALTIME); --no-wall counts without it" >&2
  exit 2
fi

if ! command -v valgrind >/dev/null 2>&1; then
  echo "installing valgrind..." >&2
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo apt-get update -qq >/dev/null && $sudo apt-get install -y -qq valgrind >/dev/null
fi

target_dir="${CARGO_TARGET_DIR:-target}/release"
if [ -z "${HELI:-}" ]; then
  cargo build --release -q --bin heli
fi
if [ -z "${TICK_COUNT:-}" ]; then
  cargo build --release -q -p heli-runtime --example tick_count
fi
heli="${HELI:-$target_dir/heli}"
tick_count="${TICK_COUNT:-$target_dir/examples/tick_count}"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# Instructions of the whole program run "$@" (every thread). The log of a --log run is
# removed first: `heli sim` reads an existing file's header before replacing it (to refuse a
# file that is not a heli log), half a million instructions that only some runs would count.
count() {
  rm -f "$tmp/log.cbor"
  valgrind --tool=callgrind --callgrind-out-file="$tmp/out" "$@" > "$tmp/stdout" 2> "$tmp/log" || {
    cat "$tmp/log" >&2
    return 1
  }
  sed -n 's/^==[0-9]*== Collected : \([0-9]*\)$/\1/p' "$tmp/log"
}

# Ticks a `heli sim --json` run flew.
sim_ticks() {
  "$@" --json | sed -n 's/.*"ticks": *\([0-9]*\).*/\1/p' | head -n 1
}

# Per-tick instructions of a command whose last argument is the simulated seconds: prints
# "instructions ticks".
per_tick_sim() { # ARGS... (without --duration)
  local a b ta tb
  a="$(count "$heli" sim "$@" --duration "$long")" || return 1
  b="$(count "$heli" sim "$@" --duration "$short")" || return 1
  ta="$(sim_ticks "$heli" sim "$@" --duration "$long")"
  tb="$(sim_ticks "$heli" sim "$@" --duration "$short")"
  [ -n "$a" ] && [ -n "$b" ] && [ -n "$ta" ] && [ -n "$tb" ] && [ "$ta" -gt "$tb" ] || return 1
  echo "$((a - b)) $((ta - tb))"
}

per_tick_daemon() {
  local a b ta tb
  a="$(count "$tick_count" "$config" "$scenario" "$long")" || return 1
  ta="$(cat "$tmp/stdout")"
  b="$(count "$tick_count" "$config" "$scenario" "$short")" || return 1
  tb="$(cat "$tmp/stdout")"
  [ -n "$a" ] && [ -n "$b" ] && [ -n "$ta" ] && [ -n "$tb" ] && [ "$ta" -gt "$tb" ] || return 1
  echo "$((a - b)) $((ta - tb))"
}

status=0
# figure NAME TARGET MEASURE-FUNCTION ARGS...
figure() {
  local name="$1" target="$2"
  shift 2
  local first second
  if ! first="$("$@")" || ! second="$("$@")"; then
    echo "$name: measurement failed" >&2
    status=2
    return
  fi
  set -- $first $second
  # Instructions and ticks of both measurements.
  if ! awk -v a="$1" -v ta="$2" -v b="$3" -v tb="$4" \
    'BEGIN { x = a / ta; y = b / tb; d = x > y ? x - y : y - x; exit (d * 200 > x + y) }'; then
    echo "$name: unstable ($1/$2 then $3/$4 instructions per tick)" >&2
    status=2
    return
  fi
  awk -v n="$name" -v i="$1" -v t="$2" -v target="$target" \
    'BEGIN { x = i / t; printf "%s: %.0f instructions per tick (%.2f of the %d target; %d ticks)\n", n, x, x / target, target, t; exit (x > target) }' \
    || status=$((status == 0 ? 1 : status))
}

figure "sim $config $scenario --log" "$sim_log_target" \
  per_tick_sim --config "$config" --scenario "$scenario" --log "$tmp/log.cbor"
figure "sim $config $scenario (no log)" "$sim_target" \
  per_tick_sim --config "$config" --scenario "$scenario"
figure "daemon tick $config $scenario (simulated rig, manual clock)" "$daemon_target" \
  per_tick_daemon

if [ "$wall" -eq 1 ]; then
  speeds=()
  for _ in 1 2 3 4 5; do
    # The last run's log removed first, untimed: replacing it is the file system freeing
    # 16 MB (about 10 ms on this ext4 with discard), not the run's work.
    rm -f "$tmp/wall.cbor"
    sync
    # Bash's own clock (EPOCHREALTIME, no process): two `date` processes around the run
    # added their start-up, about 1.5 ms of the 30 ms a minute at 2000x may take.
    start="$EPOCHREALTIME"
    "$heli" sim --config "$config" --scenario "$scenario" --duration 60 --log "$tmp/wall.cbor" > /dev/null
    end="$EPOCHREALTIME"
    speeds+=("$(awk -v s="$start" -v e="$end" 'BEGIN { printf "%.1f", 60 / (e - s) }')")
  done
  median="$(printf '%s\n' "${speeds[@]}" | sort -g | sed -n 3p)"
  awk -v m="$median" -v all="${speeds[*]}" -v target="$speed_target" \
    'BEGIN { printf "sim 60 s with the log, whole run: %.0fx real time, median of 5 (%s) (%.2f of the %dx target)\n", m, all, target / m, target; exit (m < target) }' \
    || status=$((status == 0 ? 1 : status))
fi
exit "$status"

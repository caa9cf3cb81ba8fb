#!/usr/bin/env bash
# Fuzz the heli decoders and loaders (cargo-fuzz / libFuzzer). Not part of the default tests.
#
# Usage: scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#   e.g. scripts/fuzz.sh 60 log_reader; FUZZ_RUNS=10000000 scripts/fuzz.sh; FUZZ_RUNS=1000 scripts/fuzz.sh imu_parser
#   SECONDS_PER_TARGET  a time limit per target (or $FUZZ_SECONDS); default 60, or none when
#                       FUZZ_RUNS is set
#   TARGET              default: every target of fuzz/Cargo.toml (frame_decoder, imu_parser,
#                       log_reader, config_loader)
# Environment:
#   FUZZ_RUNS=N         stop each target after N executions (libFuzzer's -runs=N); with a time
#                       limit too, whichever comes first
#   FUZZ_TIMEOUT=S      an input running longer than S seconds is a failure (a hang); default 10
#   FUZZ_TOOLCHAIN, FUZZ_SANITIZER: see below
# Each target's libFuzzer output goes to stderr and to fuzz/logs/TARGET.log; at the end one
# line per target gives its executions, executions per second, time and result. Exits non-zero
# if any target finds a crash, a hang or a leak (artifacts land in fuzz/artifacts/TARGET/), or
# was interrupted by a signal.
#
# Seed corpora (fuzz/corpus/TARGET/, kept between runs): frame_decoder the wire frames of
# docs/protocol.md's test vectors; imu_parser a line of 'A's; log_reader the logs in
# fuzz/seeds/log_reader/ (a 10-tick `heli sim --scenario steps --duration 0.01` log and a
# 3-block log of 5 ticks, both format version 2) and the version-1 test fixture cut to its
# first 2 KiB; config_loader the shipped configs/*.toml.
#
# cargo-fuzz needs nightly rustc flags (-Zsanitizer=address). A nightly toolchain is used when
# rustup has one; otherwise stable rustc is run with RUSTC_BOOTSTRAP=1, which unlocks those
# flags. FUZZ_TOOLCHAIN=nightly|stable forces one. If AddressSanitizer cannot be used, set
# FUZZ_SANITIZER=none (still finds panics).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
runs="${FUZZ_RUNS:-}"
if [[ "${1:-}" =~ ^[0-9]+$ ]]; then
    seconds="$1"
    shift
elif [ -n "${FUZZ_SECONDS:-}" ]; then
    seconds="$FUZZ_SECONDS"
elif [ -n "$runs" ]; then
    seconds=0 # no time limit: the executions count
else
    seconds=60
fi
targets=("$@")
sanitizer="${FUZZ_SANITIZER:-address}"
timeout="${FUZZ_TIMEOUT:-10}"
case "$seconds" in '' | *[!0-9]*) echo "fuzz.sh: FUZZ_SECONDS must be a whole number, not '$seconds'" >&2; exit 2 ;; esac
case "$runs" in *[!0-9]*) echo "fuzz.sh: FUZZ_RUNS must be a whole number, not '$runs'" >&2; exit 2 ;; esac

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "fuzz.sh: installing cargo-fuzz" >&2
    cargo install cargo-fuzz --locked
fi

fuzz=(cargo fuzz)
toolchain="${FUZZ_TOOLCHAIN:-auto}"
if [ "$toolchain" = auto ]; then
    if rustup toolchain list 2>/dev/null | grep -q '^nightly' && cargo +nightly --version >/dev/null 2>&1; then
        toolchain=nightly
    else
        toolchain=stable
    fi
fi
if [ "$toolchain" = nightly ]; then
    fuzz=(cargo +nightly fuzz)
    echo "fuzz.sh: using the nightly toolchain" >&2
else
    export RUSTC_BOOTSTRAP=1
    echo "fuzz.sh: using stable rustc with RUSTC_BOOTSTRAP=1 (no nightly, or FUZZ_TOOLCHAIN=stable)" >&2
fi

cd "$root/fuzz"
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < <(sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | grep -v '^heli-fuzz$')

# Seed the frame decoder's corpus with the wire frames of docs/protocol.md's test vectors.
mkdir -p corpus/frame_decoder corpus/imu_parser corpus/log_reader corpus/config_loader logs
n=0
while IFS= read -r hex; do
    n=$((n + 1))
    esc=""
    for b in $hex; do esc+="\\x$b"; done
    printf '%b' "$esc" >"corpus/frame_decoder/doc-vector-$n"
done < <(sed -n '/^## Test vectors/,/^## /p' "$root/docs/protocol.md" |
    grep '^| ' | grep '`' | awk -F'|' '{print $4}' | tr -d '`')
printf 'A%.0s' $(seq 40) >corpus/imu_parser/all-A
cp seeds/log_reader/* corpus/log_reader/
head -c 2048 "$root/crates/telemetry/tests/fixtures/v1-300.cbor" >corpus/log_reader/v1-fixture-2k
for f in "$root"/configs/*.toml; do cp "$f" "corpus/config_loader/$(basename "$f")"; done

limits=(-max_total_time="$seconds" -timeout="$timeout")
[ -z "$runs" ] || limits+=(-runs="$runs")
status=0
results=()
for t in "${targets[@]}"; do
    log="logs/$t.log"
    echo "fuzz.sh: fuzzing $t (${runs:-unlimited} executions, ${seconds}s limit, 0 = none); output also in fuzz/$log" >&2
    start=$(date +%s)
    set +e
    "${fuzz[@]}" run --sanitizer "$sanitizer" "$t" "corpus/$t" -- \
        "${limits[@]}" -print_final_stats=1 2>&1 | tee "$log" >&2
    rc=${PIPESTATUS[0]}
    set -e
    elapsed=$(($(date +%s) - start))
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
    fuzzed=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
    [ "${rate:-0}" != 0 ] || rate="? (under 1 s)"
    if [ "$rc" -eq 0 ]; then
        result=ok
    elif grep -q 'libFuzzer: run interrupted' "$log"; then
        result="INTERRUPTED by a signal before the end (not a crash)"
        status=1
    else
        result="FAILED (exit $rc; crash artifacts in fuzz/artifacts/$t/)"
        status=1
    fi
    line="$t: ${execs:-?} executions, ${rate} exec/s, ${fuzzed:-?} s fuzzing (${elapsed} s with the build): $result"
    results+=("$line")
    echo "fuzz.sh: $line" >&2
done
echo "fuzz.sh: summary"
for line in "${results[@]}"; do echo "  $line"; done
exit "$status"

#!/usr/bin/env bash
# Fuzz the heli-protocol decoders (cargo-fuzz / libFuzzer). Not part of the default tests.
#
# Usage: scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#   SECONDS_PER_TARGET  default 60 (or $FUZZ_SECONDS)
#   TARGET              default: frame_decoder imu_parser
# Exits non-zero if any target finds a crash (artifacts land in fuzz/artifacts/TARGET/).
#
# cargo-fuzz needs nightly rustc flags (-Zsanitizer=address). A nightly toolchain is used when
# rustup has one; otherwise stable rustc is run with RUSTC_BOOTSTRAP=1, which unlocks those
# flags. FUZZ_TOOLCHAIN=nightly|stable forces one. If AddressSanitizer cannot be used, set
# FUZZ_SANITIZER=none (still finds panics).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
seconds="${1:-${FUZZ_SECONDS:-60}}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(frame_decoder imu_parser)
sanitizer="${FUZZ_SANITIZER:-address}"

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

# Seed the frame decoder's corpus with the wire frames of docs/protocol.md's test vectors.
mkdir -p corpus/frame_decoder corpus/imu_parser
n=0
while IFS= read -r hex; do
    n=$((n + 1))
    esc=""
    for b in $hex; do esc+="\\x$b"; done
    printf '%b' "$esc" >"corpus/frame_decoder/doc-vector-$n"
done < <(sed -n '/^## Test vectors/,/^## /p' "$root/docs/protocol.md" |
    grep '^| ' | grep '`' | awk -F'|' '{print $4}' | tr -d '`')
printf 'A%.0s' $(seq 40) >corpus/imu_parser/all-A

status=0
for t in "${targets[@]}"; do
    echo "fuzz.sh: fuzzing $t for ${seconds}s" >&2
    if ! "${fuzz[@]}" run --sanitizer "$sanitizer" "$t" "corpus/$t" -- \
        -max_total_time="$seconds" -print_final_stats=1; then
        echo "fuzz.sh: $t FAILED (crash artifacts in fuzz/artifacts/$t/)" >&2
        status=1
    else
        echo "fuzz.sh: $t ok" >&2
    fi
done
exit "$status"

#!/usr/bin/env bash
# Instructions of the gain design at start, for each shipped configuration: callgrind counts
# `design_gains` of crates/gains/examples/design_bench.rs (every gain of `heli_gains::design`
# and the discrete estimator `[estimator] kind` names, what the daemon designs before the loop
# starts; loading the file is not counted). Each configuration is measured twice and the two
# counts must agree to 0.1%. Prints one line per configuration; exits 1 if any is over the
# target (10 M instructions), 2 if a measurement failed.
#
#   scripts/bench-design.sh [CONFIG.toml ...]      (default configs/*.toml)
#
# Honours CARGO_TARGET_DIR. Installs valgrind with apt-get if it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
target=10000000

if ! command -v valgrind >/dev/null 2>&1; then
  echo "installing valgrind..." >&2
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo apt-get update -qq >/dev/null && $sudo apt-get install -y -qq valgrind >/dev/null
fi

cargo build --release -q -p heli-gains --example design_bench
bin="${CARGO_TARGET_DIR:-target}/release/examples/design_bench"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# Instructions collected inside design_gains for one run on $1.
count() {
  valgrind --tool=callgrind --callgrind-out-file="$tmp/out" \
    --toggle-collect='design_bench::design_gains' "$bin" "$1" 2> "$tmp/log" || {
    cat "$tmp/log" >&2
    return 1
  }
  sed -n 's/^==[0-9]*== Collected : \([0-9]*\)$/\1/p' "$tmp/log"
}

if [ "$#" -eq 0 ]; then set -- configs/*.toml; fi
status=0
for config in "$@"; do
  if ! first="$(count "$config")" || ! second="$(count "$config")" \
    || [ -z "$first" ] || [ -z "$second" ] || [ "$first" -eq 0 ]; then
    echo "design $config: measurement failed" >&2
    status=2
    continue
  fi
  if [ $(( (first > second ? first - second : second - first) * 1000 )) -gt "$first" ]; then
    echo "design $config: unstable ($first then $second instructions)" >&2
    status=2
    continue
  fi
  awk -v c="$config" -v n="$first" -v t="$target" \
    'BEGIN { printf "design %s: %d instructions (%.2f of the %d M target)\n", c, n, n / t, t / 1e6 }'
  if [ "$first" -gt "$target" ] && [ "$status" -eq 0 ]; then status=1; fi
done
exit "$status"

#!/usr/bin/env bash
# CI check of the deployment files (deploy/): the unit verifies and keeps its hardening score,
# the real-time settings are still there, the sysusers file applies, and install.sh installs,
# stages, dry-runs and is idempotent. Needs no root, no running systemd and no hardware; about
# a second. Skips (and says so) what the machine has no tool for.
#
# systemd-analyze verify fails when ExecStart='s binary does not exist, and /usr/local/bin/heli
# is not installed on a CI machine: the unit is verified as a temporary copy whose ExecStart=
# names target/release/heli when it is built, /bin/true otherwise. Every other line is the
# unit as shipped. `security --offline=true` does not look at the binary: it rates the file
# in deploy/ itself.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

MAX_EXPOSURE=2.5
UNIT=deploy/heli.service
failures=0
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

ok() { echo "ok:   $*"; }
skip() { echo "skip: $*"; }
fail() {
    echo "FAIL: $*"
    failures=$((failures + 1))
}
# indent: the output of a failed step, for the log.
indent() { sed 's/^/        /'; }

echo "== deploy/check.sh"

# --- Shell scripts.
for f in deploy/install.sh deploy/check.sh; do
    if bash -n "$f"; then ok "bash -n $f"; else fail "bash -n $f"; fi
done
if command -v shellcheck >/dev/null; then
    if out=$(shellcheck deploy/install.sh deploy/check.sh 2>&1); then
        ok "shellcheck deploy/install.sh deploy/check.sh"
    else
        fail "shellcheck"
        echo "$out" | indent
    fi
else
    skip "shellcheck not installed (apt-get install shellcheck)"
fi

# --- The unit keeps what the daemon needs: a better score must not come from taking away
# real time, the capabilities, the rlimits, the notify protocol or the device ACL.
required=(
    "Type=notify"
    "NotifyAccess=main"
    "WatchdogSec=2s"
    "ExecStart=/usr/local/bin/heli run --config /etc/heli/heli.toml"
    "Restart=on-failure"
    "RestartPreventExitStatus=2 3"
    "KillSignal=SIGTERM"
    "TimeoutStopSec=30s"
    "User=heli"
    "Group=heli"
    "SupplementaryGroups=dialout input"
    "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK"
    "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK"
    "LimitRTPRIO=99"
    "LimitMEMLOCK=infinity"
    "RestrictRealtime=no"
    "LogsDirectory=heli"
    "DevicePolicy=closed"
    "DeviceAllow=/dev/heli-io rw"
    "DeviceAllow=char-input rw"
    "DeviceAllow=/dev/cpu_dma_latency rw"
    "RestrictAddressFamilies=AF_UNIX"
    "SystemCallFilter=@system-service"
)
missing=0
for line in "${required[@]}"; do
    if ! grep -qxF "$line" "$UNIT"; then
        fail "$UNIT lacks the line: $line"
        missing=1
    fi
done
[[ $missing -eq 1 ]] || ok "$UNIT has the ${#required[@]} settings the real-time daemon needs"
# Settings that would silently take real time or the devices away.
forbidden='^(RestrictRealtime=yes|PrivateUsers=(yes|true|1)|PrivateDevices=(yes|true|1)|DynamicUser=(yes|true|1)|LimitRTPRIO=0|NoExecPaths=/)'
if bad=$(grep -nE "$forbidden" "$UNIT"); then
    fail "$UNIT has settings that break the daemon's real time or devices:"
    echo "$bad" | indent
else
    ok "$UNIT sets none of RestrictRealtime=yes, PrivateUsers=, PrivateDevices=, DynamicUser="
fi
if grep -E '^SystemCallFilter=~' "$UNIT" | grep -qE '@resources|@memlock|sched_setscheduler|mlockall'; then
    fail "$UNIT denies @resources/@memlock: no SCHED_FIFO or mlockall"
else
    ok "$UNIT's system call filter keeps @resources (sched_setscheduler) and @memlock (mlockall)"
fi

# --- systemd-analyze.
if command -v systemd-analyze >/dev/null; then
    echo "   ($(systemd-analyze --version | head -n 1))"
    exe=$PWD/target/release/heli
    [[ -x $exe ]] || exe=/bin/true
    mkdir -p "$TMP/unit"
    sed "s|^ExecStart=/usr/local/bin/heli |ExecStart=$exe |" "$UNIT" >"$TMP/unit/heli.service"
    if grep -q "^ExecStart=$exe " "$TMP/unit/heli.service"; then
        if out=$(systemd-analyze verify "$TMP/unit/heli.service" 2>&1); then
            if [[ -z $out ]]; then
                ok "systemd-analyze verify $UNIT: clean (ExecStart= pointed at $exe)"
            elif echo "$out" | grep -q 'heli\.service'; then
                fail "systemd-analyze verify $UNIT printed:"
                echo "$out" | indent
            else
                ok "systemd-analyze verify $UNIT (ExecStart= pointed at $exe); about other units:"
                echo "$out" | indent
            fi
        else
            fail "systemd-analyze verify $UNIT (ExecStart= pointed at $exe):"
            echo "$out" | indent
        fi
    else
        fail "could not point ExecStart= of the copy at $exe"
    fi

    # The Q8-USB drop-in (deploy/heli-q8-usb.conf), read beside the unit as systemd reads
    # /etc/systemd/system/heli.service.d/.
    mkdir -p "$TMP/unit/heli.service.d"
    cp deploy/heli-q8-usb.conf "$TMP/unit/heli.service.d/q8-usb.conf"
    if out=$(systemd-analyze verify "$TMP/unit/heli.service" 2>&1) && ! echo "$out" | grep -q 'q8-usb\.conf'; then
        ok "systemd-analyze verify $UNIT with deploy/heli-q8-usb.conf: clean"
    else
        fail "systemd-analyze verify $UNIT with deploy/heli-q8-usb.conf:"
        echo "$out" | indent
    fi
    if grep -qxF "DeviceAllow=char-usb_device rw" deploy/heli-q8-usb.conf; then
        ok "deploy/heli-q8-usb.conf admits the USB device nodes (char-usb_device)"
    else
        fail "deploy/heli-q8-usb.conf lacks DeviceAllow=char-usb_device rw"
    fi

    if out=$(systemd-analyze security --offline=true "$UNIT" 2>&1); then
        level=$(echo "$out" | sed -n 's/.*Overall exposure level for [^:]*: \([0-9][0-9.]*\).*/\1/p' | head -n 1)
        if [[ -z $level ]]; then
            fail "systemd-analyze security: no overall exposure level in its output"
            echo "$out" | tail -n 5 | indent
        elif awk -v l="$level" -v m="$MAX_EXPOSURE" 'BEGIN { exit !(l <= m) }'; then
            ok "systemd-analyze security --offline=true $UNIT: exposure $level (limit $MAX_EXPOSURE)"
        else
            fail "systemd-analyze security: exposure $level > $MAX_EXPOSURE; what costs:"
            echo "$out" | grep '✗' | indent
        fi
    else
        fail "systemd-analyze security --offline=true $UNIT:"
        echo "$out" | tail -n 20 | indent
    fi
else
    skip "systemd-analyze not installed: unit verify and security score not checked"
fi

if command -v systemd-sysusers >/dev/null; then
    mkdir -p "$TMP/sysroot/etc"
    if out=$(systemd-sysusers --root="$TMP/sysroot" - <deploy/heli.sysusers.conf 2>&1) &&
        grep -q '^heli:x:[0-9]*:[0-9]*:.*:/usr/sbin/nologin$' "$TMP/sysroot/etc/passwd" &&
        grep -q '^heli:' "$TMP/sysroot/etc/group"; then
        ok "systemd-sysusers applies deploy/heli.sysusers.conf (user and group heli)"
    else
        fail "systemd-sysusers deploy/heli.sysusers.conf:"
        echo "$out" | indent
    fi
else
    skip "systemd-sysusers not installed: sysusers file not applied"
fi

if command -v udevadm >/dev/null && udevadm verify --help >/dev/null 2>&1; then
    if out=$(udevadm verify deploy/90-heli.rules 2>&1); then
        ok "udevadm verify deploy/90-heli.rules"
    else
        fail "udevadm verify deploy/90-heli.rules:"
        echo "$out" | indent
    fi
else
    skip "udevadm verify not available (systemd >= 254): udev rules not linted"
fi

# --- install.sh. It installs a private copy of the binary (--binary), so a build running
# meanwhile cannot make the second run see a changed file; a stand-in when none is built.
if [[ -x target/release/heli ]]; then
    cp target/release/heli "$TMP/heli"
else
    printf '#!/bin/sh\necho "stand-in heli for deploy/check.sh"\n' >"$TMP/heli"
    chmod 755 "$TMP/heli"
    echo "   (target/release/heli not built: installing a stand-in binary)"
fi
bin_opt=(--binary "$TMP/heli")

# A dry run changes nothing.
mkdir "$TMP/dry"
if out=$(deploy/install.sh --dry-run --no-build --destdir "$TMP/dry" 2>&1) &&
    [[ -z $(ls -A "$TMP/dry") ]] && echo "$out" | grep -q 'nothing was changed'; then
    ok "install.sh --dry-run --no-build --destdir: $(echo "$out" | grep -c 'would ') actions printed, nothing written"
else
    fail "install.sh --dry-run:"
    echo "$out" | indent
    find "$TMP/dry" -mindepth 1 | indent
fi

root=$TMP/root
expected=(
    usr/local/bin/heli
    etc/systemd/system/heli.service
    etc/sysusers.d/heli.conf
    etc/heli/heli.toml
    etc/udev/rules.d/90-heli.rules
    usr/local/share/doc/heli/deploy.md
)
if out=$(deploy/install.sh --no-build "${bin_opt[@]}" --destdir "$root" 2>&1); then
    lost=()
    for f in "${expected[@]}"; do [[ -f $root/$f ]] || lost+=("$f"); done
    if [[ ${#lost[@]} -eq 0 ]]; then
        ok "install.sh --no-build --destdir: ${#expected[@]} files installed"
    else
        fail "install.sh --destdir did not install: ${lost[*]}"
        echo "$out" | indent
    fi
else
    fail "install.sh --no-build --destdir:"
    echo "$out" | indent
fi
if [[ -x $root/usr/local/bin/heli ]] && cmp -s "$root/etc/sysusers.d/heli.conf" deploy/heli.sysusers.conf &&
    cmp -s "$root/etc/udev/rules.d/90-heli.rules" deploy/90-heli.rules &&
    grep -qxF 'ExecStart=/usr/local/bin/heli run --config /etc/heli/heli.toml' "$root/etc/systemd/system/heli.service" &&
    grep -qxF 'log_dir = "/var/log/heli"  # timestamped CBOR telemetry logs (the unit'"'"'s LogsDirectory=heli)' "$root/etc/heli/heli.toml"; then
    ok "installed files: binary executable, unit, sysusers, udev rules as shipped, config with log_dir"
else
    fail "installed files differ from what was expected"
fi
if [[ -x target/release/heli ]]; then
    if out=$("$TMP/heli" design --config "$root/etc/heli/heli.toml" 2>&1); then
        ok "heli design accepts the installed /etc/heli/heli.toml"
    else
        fail "heli design rejects the installed /etc/heli/heli.toml:"
        echo "$out" | indent
    fi
fi

# Idempotent: the second run changes nothing and says so.
if out=$(deploy/install.sh --no-build "${bin_opt[@]}" --destdir "$root" 2>&1) &&
    echo "$out" | grep -qx 'install.sh: no changes (everything was already installed)' &&
    ! echo "$out" | grep -qE '^  (installed|updated|created|run):'; then
    ok "install.sh second run: no changes"
else
    fail "install.sh second run changed something:"
    echo "$out" | indent
fi

# The user's configuration is kept, and says so.
echo '# edited by the lab' >>"$root/etc/heli/heli.toml"
cp "$root/etc/heli/heli.toml" "$TMP/edited.toml"
if out=$(deploy/install.sh --no-build "${bin_opt[@]}" --destdir "$root" 2>&1) &&
    echo "$out" | grep -q "kept: $root/etc/heli/heli.toml" &&
    cmp -s "$root/etc/heli/heli.toml" "$TMP/edited.toml"; then
    ok "install.sh keeps an edited /etc/heli/heli.toml and reports it"
else
    fail "install.sh did not keep the edited configuration:"
    echo "$out" | indent
fi

# --prefix is written into ExecStart=.
if out=$(deploy/install.sh --no-build "${bin_opt[@]}" --prefix /opt/heli --destdir "$TMP/opt" 2>&1) &&
    [[ -x $TMP/opt/opt/heli/bin/heli ]] &&
    grep -qxF 'ExecStart=/opt/heli/bin/heli run --config /etc/heli/heli.toml' "$TMP/opt/etc/systemd/system/heli.service"; then
    ok "install.sh --prefix /opt/heli: binary in /opt/heli/bin, ExecStart= rewritten"
else
    fail "install.sh --prefix /opt/heli:"
    echo "$out" | indent
fi

if deploy/install.sh --bogus >/dev/null 2>&1; then
    fail "install.sh accepted an unknown option"
else
    ok "install.sh rejects an unknown option"
fi

echo
if [[ $failures -eq 0 ]]; then
    echo "deploy/check.sh: all checks passed"
else
    echo "deploy/check.sh: $failures check(s) FAILED"
    exit 1
fi

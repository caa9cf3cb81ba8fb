#!/usr/bin/env bash
# The service under a real systemd: boots systemd as PID 1 in a container (systemd-nspawn of a
# minimal Debian made with debootstrap), installs heli with deploy/install.sh, and checks with
# systemctl what the unit promises (deploy/heli.service, docs/deploy.md):
#   - it starts (Type=notify: `systemctl start` returns once heli said READY=1);
#   - its watchdog is fed (WatchdogSec=2s: still running, never restarted, after 8 s);
#   - the hardening leaves the daemon what it needs: the control thread runs SCHED_FIFO, memory
#     is locked; the process's real limits are read from /proc/PID/limits (a container may not
#     apply LimitRTPRIO=/LimitMEMLOCK=: the capabilities carry it then), and where something
#     is refused the log header's `realtime: degraded (...)` says why;
#   - `systemctl stop` lands: inactive, exit 0, no restart;
#   - an injected rig fault (an encoder jump) ends with exit 3 and no restart;
#   - a log that cannot be written (a 200 kB /var/log/heli) ends with exit 4 and is restarted;
#   - a configuration error ends with exit 2 and no restart, and the journal has why (the file
#     and the key) at priority err.
#
# Usage: scripts/systemd-test.sh [HELI_BINARY]   (default: target/debug/heli, built if missing)
# Needs root. Installs debootstrap and systemd-container from Debian's packages when missing.
# The root file system is cached in $HELI_ROOTFS_CACHE (default /var/cache/heli/rootfs-bookworm):
# the first run takes a debootstrap (about a minute and a half), later ones a copy of it.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${1:-$root/target/debug/heli}"
cache="${HELI_ROOTFS_CACHE:-/var/cache/heli/rootfs-bookworm}"
suite="${HELI_SUITE:-bookworm}"
mirror="${HELI_MIRROR:-http://deb.debian.org/debian}"

fail() {
    echo "systemd-test: FAIL: $*" >&2
    exit 1
}
ok() { echo "systemd-test: ok: $*"; }

[[ $EUID -eq 0 ]] || fail "needs root (systemd-nspawn, mount)"

if ! command -v debootstrap >/dev/null || ! command -v systemd-nspawn >/dev/null; then
    echo "systemd-test: installing debootstrap and systemd-container"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap systemd-container >/dev/null
fi
if [[ ! -x $bin ]]; then
    echo "systemd-test: building $bin"
    cargo build --manifest-path "$root/Cargo.toml" --bin heli
fi

if [[ ! -d $cache ]]; then
    echo "systemd-test: debootstrap $suite into $cache (once; cached)"
    mkdir -p "$(dirname "$cache")"
    rm -rf "$cache.tmp"
    debootstrap --variant=minbase --include=systemd,systemd-sysv,dbus "$suite" "$cache.tmp" \
        "$mirror" >/tmp/heli-debootstrap.log 2>&1 || {
        tail -20 /tmp/heli-debootstrap.log >&2
        fail "debootstrap failed (log: /tmp/heli-debootstrap.log)"
    }
    mv "$cache.tmp" "$cache"
fi

work=$(mktemp -d /tmp/heli-systemd-test.XXXXXX)
ct="$work/root"
nspawn_pid=
cleanup() {
    if [[ -n $nspawn_pid ]] && kill -0 "$nspawn_pid" 2>/dev/null; then
        kill "$nspawn_pid" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$nspawn_pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$nspawn_pid" 2>/dev/null || true
    fi
    umount "$ct/var/log/heli" 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT

cp -a "$cache" "$ct"
mkdir -p "$ct/opt/heli-bin"
cp "$bin" "$ct/opt/heli-bin/heli"
systemd-nspawn --boot --directory="$ct" --register=no --keep-unit --capability=CAP_IPC_LOCK \
    --machine="heli-test-$$" --bind-ro="$root:/opt/heli-src" >"$work/console.log" 2>&1 &
nspawn_pid=$!

# The container's PID 1: systemd-nspawn's child.
pid1=
for _ in $(seq 100); do
    pid1=$(pgrep -P "$nspawn_pid" | head -1 || true)
    [[ -n $pid1 && $(cat "/proc/$pid1/comm" 2>/dev/null) == systemd ]] && break
    pid1=
    sleep 0.1
done
[[ -n $pid1 ]] || { tail -20 "$work/console.log" >&2; fail "the container's systemd did not start"; }
in_ct() { nsenter -t "$pid1" -a "$@"; }
# Until its bus is up, systemctl cannot ask; then it waits for the boot to finish.
state=
for _ in $(seq 120); do
    state=$(timeout 60 nsenter -t "$pid1" -a systemctl is-system-running --wait 2>/dev/null || true)
    [[ $state == running || $state == degraded ]] && break
    sleep 0.5
done
[[ $state == running || $state == degraded ]] || fail "the container's systemd is '$state'"
ok "systemd is PID 1 in the container ($state)"

in_ct /opt/heli-src/deploy/install.sh --binary /opt/heli-bin/heli >"$work/install.log" 2>&1 ||
    { cat "$work/install.log" >&2; fail "deploy/install.sh failed"; }
ok "deploy/install.sh installed heli"
conf="$ct/etc/heli/heli.toml"
cp "$conf" "$work/heli.toml"

show() { in_ct systemctl show heli -p "$1" --value; }
wait_for() { # wait_for PROPERTY VALUE SECONDS
    for _ in $(seq $(($3 * 10))); do
        [[ $(show "$1") == "$2" ]] && return 0
        sleep 0.1
    done
    return 1
}

# 1. Start, READY, watchdog, real time.
timeout 30 nsenter -t "$pid1" -a systemctl start heli || fail "systemctl start heli"
[[ $(show ActiveState) == active ]] || fail "not active after start (READY=1 never came?)"
ok "started: Type=notify READY=1"
sleep 8
[[ $(show ActiveState) == active && $(show NRestarts) == 0 ]] ||
    fail "not running after 8 s with WatchdogSec=2s: $(show ActiveState), $(show NRestarts) restarts"
ok "the watchdog is fed: active after 8 s, no restart"
main=$(show MainPID)
limits=$(in_ct cat "/proc/$main/limits")
echo "$limits" | grep -E "Max realtime priority|Max locked memory" | sed 's/^/    /'
control_tid=$(in_ct sh -c "for t in /proc/$main/task/*; do [ \"\$(cat \$t/comm)\" = heli-control ] && echo \${t##*/}; done; true")
[[ -n $control_tid ]] || fail "no heli-control thread in PID $main"
policy=$(in_ct chrt -p "$control_tid")
echo "$policy" | sed 's/^/    /'
locked_kb=$(in_ct awk '/^VmLck/ {print $2}' "/proc/$main/status")
log=$(ls -t "$ct"/var/log/heli/*.cbor | head -1)
realtime=$("$bin" log summary "$log" | grep '^realtime:' || true)
echo "    log header: $realtime"
if grep -q SCHED_FIFO <<<"$policy" && [[ ${locked_kb:-0} -gt 0 ]]; then
    ok "hardening leaves SCHED_FIFO and mlockall (${locked_kb} kB locked)"
elif [[ $realtime == "realtime: degraded ("* ]]; then
    ok "real time refused here, and the log header says why ($realtime)"
else
    fail "no SCHED_FIFO or no locked memory, and the log header does not say why ($realtime)"
fi

# 2. systemctl stop lands: inactive, exit 0, no restart.
timeout 40 nsenter -t "$pid1" -a systemctl stop heli || fail "systemctl stop heli"
[[ $(show ActiveState) == inactive ]] || fail "after stop: $(show ActiveState)"
[[ $(show ExecMainStatus) == 0 && $(show Result) == success ]] ||
    fail "after stop: exit $(show ExecMainStatus), result $(show Result)"
# (Read whole, then searched: grep -q closing a pipe early fails the pipeline under pipefail.)
journal=$(in_ct journalctl -u heli --no-pager -o cat)
grep -q "landing -> disarmed" <<<"$journal" || fail "stop did not land"
ok "systemctl stop lands: inactive, exit 0, result success"
# The daemon's log lines read as text in the journal. With a colour's escape sequences,
# journald keeps a line as bytes (`journalctl -o json` gives its MESSAGE as an array of
# numbers) and `journalctl` prints the escapes raw (some versions "[N blob data]").
# The journal stamps each line: the daemon's own lines carry no second time stamp.
grep -q 'state="flying"' <<<"$journal" && ! grep -q $'\e' <<<"$journal" ||
    fail "the daemon's log lines are not text in the journal; it begins: $(head -n 5 <<<"$journal")"
grep -Eq '^ *INFO state time_s=' <<<"$journal" ||
    fail "the daemon's log lines in the journal carry their own time stamp: $(grep -m 2 'state time_s=' <<<"$journal")"
ok "the journal has the daemon's log lines as text, stamped once"

# 3. A rig fault: exit 3, no restart.
cp "$work/heli.toml" "$conf"
printf '\n[[sim.faults]]\nkind = "encoder-jump"\nat_s = 2.0\naxis = "pitch"\ncounts = 500\n' >>"$conf"
in_ct systemctl start heli
wait_for ActiveState failed 20 || fail "an encoder jump did not end the service: $(show ActiveState)"
[[ $(show ExecMainStatus) == 3 ]] || fail "a rig fault exited $(show ExecMainStatus), not 3"
sleep 7 # RestartSec=5s: a restart would have come by now.
[[ $(show NRestarts) == 0 && $(show ActiveState) == failed ]] ||
    fail "a rig fault was restarted ($(show NRestarts) restarts, $(show ActiveState))"
ok "a rig fault ends with exit 3 and no restart"
# Each line's priority is its level (the daemon writes the syslog prefix journald reads): the
# fault is an error.
errors=$(in_ct journalctl -u heli --no-pager -o cat -p err)
grep -q "fault: motors cut" <<<"$errors" ||
    fail "the rig fault is not an error in the journal (journalctl -p err): $(tail -n 3 <<<"$errors")"
ok "the fault is in the journal at priority err"
in_ct systemctl reset-failed heli

# 4. A log that cannot be written: exit 4, restarted.
cp "$work/heli.toml" "$conf"
in_ct mount -t tmpfs -o size=200k tmpfs /var/log/heli
in_ct systemctl start heli
for _ in $(seq 300); do
    [[ $(show NRestarts) -ge 1 ]] && break
    sleep 0.1
done
[[ $(show NRestarts) -ge 1 ]] || fail "a full log disk was not restarted: $(show ActiveState), exit $(show ExecMainStatus)"
exits=$(in_ct journalctl -u heli --no-pager -o cat | grep "Main process exited" || true)
echo "$exits" | tail -3 | sed 's/^/    /'
tail -1 <<<"$exits" | grep -q "status=4/" || {
    in_ct journalctl -u heli --no-pager | tail -30 >&2
    fail "the log failure did not exit 4"
}
ok "a log failure ends with exit 4 and is restarted ($(show NRestarts) restart(s))"
in_ct systemctl stop heli || true
in_ct umount /var/log/heli || true
in_ct systemctl reset-failed heli || true

# 5. A configuration error: exit 2, no restart, and why in the journal at priority err,
# naming the file and the key.
sed 's/^substeps = [0-9]*/substeps = 0/' "$work/heli.toml" >"$conf"
grep -q '^substeps = 0' "$conf" || fail "could not break the configuration's substeps"
in_ct systemctl start heli || true
wait_for ActiveState failed 20 || fail "a bad configuration did not fail the service: $(show ActiveState)"
[[ $(show ExecMainStatus) == 2 ]] || fail "a bad configuration exited $(show ExecMainStatus), not 2"
sleep 7 # RestartSec=5s: a restart would have come by now.
[[ $(show NRestarts) == 0 ]] || fail "a configuration error was restarted ($(show NRestarts) restarts)"
errors=$(in_ct journalctl -u heli --no-pager -o cat -p err)
grep -q '/etc/heli/heli.toml: key `sim.substeps`' <<<"$errors" ||
    fail "the configuration error is not in the journal at priority err: $(tail -n 3 <<<"$errors")"
ok "a configuration error ends with exit 2, no restart, the file and the key in journalctl -p err"
cp "$work/heli.toml" "$conf"

in_ct systemctl poweroff || true
for _ in $(seq 100); do kill -0 "$nspawn_pid" 2>/dev/null || break; sleep 0.1; done
echo "systemd-test: all checks passed"

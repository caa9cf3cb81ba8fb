#!/usr/bin/env bash
# Installs the heli daemon: binary, systemd unit, system user, default configuration, udev
# rules, documentation. Idempotent: a second run changes nothing and says so. docs/deploy.md
# is the guide; `deploy/install.sh --help` lists the options.
set -euo pipefail

usage() {
    cat <<'EOF'
Usage: deploy/install.sh [OPTIONS]

Builds heli (cargo build --release) and installs it as a systemd service:
  PREFIX/bin/heli                        the binary
  /etc/systemd/system/heli.service       the unit (ExecStart= points at PREFIX/bin/heli)
  /etc/sysusers.d/heli.conf              the system user heli, created now
  /etc/heli/heli.toml                    the configuration: configs/sim.toml plus
                                         [realtime] log_dir; an existing file is kept
  /etc/udev/rules.d/90-heli.rules        /dev/heli-io, joysticks, /dev/cpu_dma_latency
  PREFIX/share/doc/heli/deploy.md        the deployment guide
Then reloads udev and systemd (when running). It never starts, stops or restarts heli.

Options:
  --prefix DIR    install prefix of the binary and docs (default /usr/local)
  --destdir DIR   stage everything under DIR (packaging, tests): no user is created and
                  nothing is reloaded
  --binary FILE   install FILE instead of target/release/heli (implies --no-build)
  --no-build      do not run cargo; install the existing target/release/heli
  --dry-run       print every action, change nothing
  -h, --help      this text
EOF
}

PREFIX=/usr/local
DESTDIR=
DRY_RUN=0
BUILD=1
BINARY=

die() {
    echo "install.sh: error: $*" >&2
    exit 1
}

need_arg() {
    [[ $# -ge 2 && -n $2 ]] || die "$1 needs an argument (see --help)"
}

while [[ $# -gt 0 ]]; do
    case $1 in
    --prefix) need_arg "$@"; PREFIX=$2; shift 2 ;;
    --prefix=*) PREFIX=${1#*=}; shift ;;
    --destdir) need_arg "$@"; DESTDIR=$2; shift 2 ;;
    --destdir=*) DESTDIR=${1#*=}; shift ;;
    --binary) need_arg "$@"; BINARY=$2; BUILD=0; shift 2 ;;
    --binary=*) BINARY=${1#*=}; BUILD=0; shift ;;
    --no-build) BUILD=0; shift ;;
    --dry-run) DRY_RUN=1; shift ;;
    -h | --help) usage; exit 0 ;;
    *) die "unknown option: $1 (see --help)" ;;
    esac
done

# The prefix ends up in ExecStart= and is substituted with sed: absolute, no spaces or
# characters special to systemd's command line or sed's replacement.
[[ $PREFIX == /* ]] || die "--prefix must be an absolute path, got '$PREFIX'"
[[ $PREFIX =~ ^[A-Za-z0-9_./+-]+$ ]] || die "--prefix may only contain letters, digits and _ . / + -, got '$PREFIX'"
PREFIX=${PREFIX%/}
[[ -n $PREFIX ]] || PREFIX=/
if [[ -n $DESTDIR ]]; then
    [[ -d $DESTDIR ]] || [[ $DRY_RUN -eq 1 ]] || mkdir -p "$DESTDIR"
    DESTDIR=$(cd "$DESTDIR" 2>/dev/null && pwd || echo "$DESTDIR")
    DESTDIR=${DESTDIR%/}
    [[ $DESTDIR != "" ]] || die "--destdir / means no destdir; leave the option out"
fi

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BINDIR=${PREFIX%/}/bin
DOCDIR=${PREFIX%/}/share/doc/heli
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

CHANGES=0
ACTIONS=0

say() { echo "  $*"; }

# run CMD...: runs a command that changes the system, or prints it under --dry-run.
run() {
    ACTIONS=$((ACTIONS + 1))
    if [[ $DRY_RUN -eq 1 ]]; then
        say "would run: $*"
    else
        say "run: $*"
        "$@"
        CHANGES=$((CHANGES + 1))
    fi
}

# install_file SRC DEST MODE [LABEL]: installs SRC as DESTDIR/DEST unless it is there already with
# the same content and mode. Sets CHANGED=1 when it changed (or would change) the file.
CHANGED=0
install_file() {
    local src=$1 dest=$DESTDIR$2 mode=$3 label=${4:-$1}
    CHANGED=0
    [[ -f $src ]] || die "$src does not exist"
    if [[ -f $dest ]] && cmp -s "$src" "$dest" && [[ $(stat -c %a "$dest") == "${mode#0}" ]]; then
        say "unchanged: $dest"
        return 0
    fi
    local what=installed
    [[ -e $dest ]] && what=updated
    CHANGED=1
    ACTIONS=$((ACTIONS + 1))
    if [[ $DRY_RUN -eq 1 ]]; then
        say "would be $what: $dest (mode $mode, from $label)"
    else
        install -D -m "$mode" "$src" "$dest"
        say "$what: $dest (mode $mode)"
        CHANGES=$((CHANGES + 1))
    fi
}

# ensure_dir DIR MODE: creates DESTDIR/DIR when missing.
ensure_dir() {
    local dir=$DESTDIR$1 mode=$2
    if [[ -d $dir ]]; then
        return 0
    fi
    ACTIONS=$((ACTIONS + 1))
    if [[ $DRY_RUN -eq 1 ]]; then
        say "would create directory: $dir (mode $mode)"
    else
        install -d -m "$mode" "$dir"
        say "created directory: $dir (mode $mode)"
        CHANGES=$((CHANGES + 1))
    fi
}

systemd_running() { [[ -z $DESTDIR && -d /run/systemd/system ]]; }

if [[ $DRY_RUN -eq 1 ]]; then
    echo "install.sh: dry run: nothing is changed"
fi
echo "install.sh: prefix $PREFIX${DESTDIR:+, staged under $DESTDIR}"

# --- 1. Build.
if [[ $BUILD -eq 1 ]]; then
    echo "== build"
    build=(cargo build --release --manifest-path "$REPO/Cargo.toml")
    if [[ $DRY_RUN -eq 1 ]]; then
        say "would run: ${build[*]}"
    elif [[ $EUID -eq 0 && -n ${SUDO_USER:-} && $SUDO_USER != root ]]; then
        # Under sudo: build as the invoking user (their toolchain, no root-owned target/).
        say "run as $SUDO_USER: ${build[*]}"
        sudo -u "$SUDO_USER" -H bash -lc "$(printf '%q ' "${build[@]}")" ||
            die "the build failed; build as yourself (cargo build --release), then rerun with --no-build"
    else
        command -v cargo >/dev/null || die "cargo not found; build first (cargo build --release), then rerun with --no-build"
        say "run: ${build[*]}"
        "${build[@]}"
    fi
fi

# --- 2. Binary.
echo "== binary"
src_bin=${BINARY:-$REPO/target/release/heli}
if [[ -f $src_bin ]]; then
    install_file "$src_bin" "$BINDIR/heli" 0755
elif [[ $DRY_RUN -eq 1 ]]; then
    ACTIONS=$((ACTIONS + 1))
    say "would be installed: $DESTDIR$BINDIR/heli from $src_bin (MISSING: build it first)"
else
    die "$src_bin does not exist: build it (cargo build --release) or drop --no-build"
fi

# --- 3. System user.
echo "== system user"
install_file "$REPO/deploy/heli.sysusers.conf" /etc/sysusers.d/heli.conf 0644
missing=()
for g in heli dialout input; do
    getent group "$g" >/dev/null || missing+=("group $g")
done
getent passwd heli >/dev/null || missing+=("user heli")
if [[ -n $DESTDIR ]]; then
    say "skipped: creating the user heli (staging under $DESTDIR; the package's postinst runs systemd-sysusers)"
elif [[ ${#missing[@]} -eq 0 ]]; then
    say "unchanged: user heli and groups heli, dialout, input exist"
else
    say "missing: ${missing[*]}"
    if command -v systemd-sysusers >/dev/null; then
        run systemd-sysusers /etc/sysusers.d/heli.conf
    else
        for g in heli dialout input; do
            getent group "$g" >/dev/null || run groupadd --system "$g"
        done
        getent passwd heli >/dev/null ||
            run useradd --system --gid heli --home-dir /var/lib/heli --no-create-home \
                --shell /usr/sbin/nologin --comment "heli helicopter-rig controller" heli
    fi
fi

# --- 4. Configuration: the user's file is never overwritten.
echo "== configuration"
ensure_dir /etc/heli 0755
config=$WORK/heli.toml
cp "$REPO/configs/sim.toml" "$config"
if ! grep -q '^\[realtime\]' "$config"; then
    cat >>"$config" <<'EOF'

# Added by deploy/install.sh for the systemd service (heli.service). The other [realtime]
# keys keep their defaults: SCHED_FIFO priority 80, mlockall, cpu_dma_latency_us 0.
[realtime]
log_dir = "/var/log/heli"  # timestamped CBOR telemetry logs (the unit's LogsDirectory=heli)
EOF
fi
dest_config=$DESTDIR/etc/heli/heli.toml
if [[ -e $dest_config ]]; then
    if cmp -s "$config" "$dest_config"; then
        say "unchanged: $dest_config (the shipped default)"
    else
        say "kept: $dest_config (yours, differs from the shipped default; not overwritten)"
        say "      compare: diff $dest_config $REPO/configs/sim.toml"
    fi
else
    install_file "$config" /etc/heli/heli.toml 0644 "configs/sim.toml + [realtime] log_dir"
fi

# --- 5. udev rules.
echo "== udev rules"
install_file "$REPO/deploy/90-heli.rules" /etc/udev/rules.d/90-heli.rules 0644
if [[ $CHANGED -eq 1 ]]; then
    if [[ -n $DESTDIR ]]; then
        say "skipped: udevadm reload (staging under $DESTDIR)"
    elif command -v udevadm >/dev/null; then
        run udevadm control --reload
        # Apply the new rules to devices already present (latency timer, groups, symlink).
        run udevadm trigger --action=change --subsystem-match=tty --subsystem-match=misc --subsystem-match=input
    else
        say "skipped: udevadm not found (the rules apply from the next boot)"
    fi
fi

# --- 6. Documentation.
echo "== documentation"
install_file "$REPO/docs/deploy.md" "$DOCDIR/deploy.md" 0644

# --- 7. systemd unit, pointed at the prefix.
echo "== systemd unit"
unit=$WORK/heli.service
sed -e "s|^ExecStart=/usr/local/bin/heli |ExecStart=$BINDIR/heli |" \
    -e "s|^Documentation=file:///usr/local/share/doc/heli/|Documentation=file://$DOCDIR/|" \
    "$REPO/deploy/heli.service" >"$unit"
grep -q "^ExecStart=$BINDIR/heli run " "$unit" || die "could not rewrite ExecStart= in deploy/heli.service"
install_file "$unit" /etc/systemd/system/heli.service 0644 "deploy/heli.service, ExecStart=$BINDIR/heli"
if [[ $CHANGED -eq 1 ]]; then
    if systemd_running; then
        run systemctl daemon-reload
        if systemctl is-active --quiet heli.service; then
            say "note: heli.service is running the old unit or binary; restart it when the rig is on the"
            say "      table: sudo systemctl restart heli (a stop makes it land first)"
        fi
    elif [[ -n $DESTDIR ]]; then
        say "skipped: systemctl daemon-reload (staging under $DESTDIR)"
    else
        say "skipped: systemctl daemon-reload (systemd is not running)"
    fi
fi

echo
if [[ $DRY_RUN -eq 1 ]]; then
    if [[ $ACTIONS -eq 0 ]]; then
        echo "install.sh: dry run: no changes needed (everything is installed)"
    else
        echo "install.sh: dry run: $ACTIONS action(s) would run; nothing was changed"
    fi
elif [[ $CHANGES -eq 0 ]]; then
    echo "install.sh: no changes (everything was already installed)"
else
    echo "install.sh: $CHANGES change(s) made"
    if [[ -z $DESTDIR ]]; then
        echo "next: sudo systemctl enable --now heli; journalctl -u heli -f (docs/deploy.md)"
    fi
fi

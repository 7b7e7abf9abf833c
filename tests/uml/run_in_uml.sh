#!/usr/bin/env bash
# Run the vcan-marked pytest suite on real SocketCAN (vcan0/vcan1).
#
# Usage: tests/uml/run_in_uml.sh [PYTEST ARGS...]
#
# * If the host kernel can create vcan interfaces, the suite runs directly.
# * Otherwise it boots a user-mode Linux (UML) kernel with the host file system
#   as root (hostfs), loads can, can-raw, can-dev, vcan, creates vcan0 and
#   vcan1 and runs `python -m pytest -m vcan ARGS` from the repo root inside it.
#
# Kernel choice: Debian stable's user-mode-linux (6.1) is installed and probed
# first. On hosts whose CPU has AMX (large XSAVE state, e.g. Sapphire Rapids)
# that kernel panics at init ("ptrace set fp regs failed, errno = 14"), because
# it passes a fixed-size XSTATE buffer to PTRACE_SETREGSET. Then the script
# fetches Debian unstable's user-mode-linux (>= 6.13 sizes the buffer from the
# host) and its libc6 with `apt-get download` (private apt state, the system's
# sources are not touched), extracts them to $MPTSC_UML_CACHE and points the
# kernel binary at that libc with patchelf. The working choice is cached.
# The unstable source is derived from the machine's own apt sources (same
# mirror or proxy as its Debian entries, suite sid; tests/uml/debian_source.py).
#
# Exit code: pytest's (read back from a status file the guest writes; the UML
# kernel's own exit code does not carry it). 98 if the guest never wrote one
# (boot failure, timeout, crash); 96/97 for provisioning errors.
# MPTSC_REQUIRE_VCAN=1 is exported to pytest: a missing vcan0 then FAILS the
# vcan tests instead of skipping them.
#
# Knobs: UML_TIMEOUT (s, default 2400), UML_MEM (default 2G), PYTHON,
# UML_FORCE=1 (use UML even if the host has vcan), MPTSC_UML_CACHE
# (default /var/cache/mptsc-uml), UML_BIN + UML_MODROOT (use this kernel),
# APT_DIR (apt configuration to derive the unstable source from, default /etc/apt).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PY0="${PYTHON:-$(command -v python3)}"
# resolve shims (pyenv) to the real interpreter: the guest's init has no pyenv
PY="$("$PY0" -c 'import sys; print(sys.executable)')" \
    || { echo "run_in_uml: python interpreter not usable: $PY0" >&2; exit 97; }
TIMEOUT="${UML_TIMEOUT:-2400}"
MEM="${UML_MEM:-2G}"
CACHE="${MPTSC_UML_CACHE:-/var/cache/mptsc-uml}"
CAN_MODULES="net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko"

log() { echo "run_in_uml: $*" >&2; }

# ------------------------------------------------------------ native vcan
native_vcan() {
    command -v ip >/dev/null 2>&1 || return 1
    ip link show vcan0 >/dev/null 2>&1 && return 0
    { ip link add dev vcan0 type vcan 2>/dev/null \
        || { modprobe vcan 2>/dev/null && ip link add dev vcan0 type vcan 2>/dev/null; }; } \
        && ip link set up vcan0
}

if [ "${UML_FORCE:-0}" != "1" ] && native_vcan; then
    log "host has native vcan0; running the suite directly"
    ip link show vcan1 >/dev/null 2>&1 || { ip link add dev vcan1 type vcan && ip link set up vcan1; } || true
    cd "$REPO"
    set +e
    MPTSC_REQUIRE_VCAN=1 "$PY" -m pytest -m vcan -p no:cacheprovider "$@"
    exit $?
fi

# ------------------------------------------------------------ packages
apt_install() {
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y --no-install-recommends "$@" >&2 \
        || { apt-get update >&2 && apt-get install -y --no-install-recommends "$@" >&2; }
}
need=()
[ -x /usr/bin/linux.uml ] || need+=(user-mode-linux)
command -v insmod >/dev/null 2>&1 || [ -x /usr/sbin/insmod ] || need+=(kmod)
command -v ip >/dev/null 2>&1 || [ -x /usr/sbin/ip ] || need+=(iproute2)
if [ "${#need[@]}" -gt 0 ]; then log "installing ${need[*]}"; apt_install "${need[@]}"; fi

# UML maps guest memory into each guest process page by page: a guest process that allocates much
# (numba compiling the loop's kernels) passes the default 65530 mappings per process and UML dies
# ("UML ran out of memory on the host side"); raise the limit where we may
MAP_COUNT=1048576
if [ "$(cat /proc/sys/vm/max_map_count 2>/dev/null || echo 0)" -lt "$MAP_COUNT" ]; then
    sysctl -q -w vm.max_map_count="$MAP_COUNT" 2>/dev/null \
        || log "warning: vm.max_map_count is $(cat /proc/sys/vm/max_map_count) and could not be raised"
fi

RUN="$(mktemp -d /tmp/mptsc-uml.XXXXXX)"
mkdir -p "$RUN/guest-tmp"
trap 'rm -rf "$RUN"' EXIT
SHM_DIR=/dev/shm; [ -d "$SHM_DIR" ] && [ -w "$SHM_DIR" ] || SHM_DIR="$RUN"

# boot BIN with init script INIT; console to stdout (CRs stripped, line by line: sed -u)
boot() { # BIN INIT UMID
    TMPDIR="$SHM_DIR" timeout -k 10 "$TIMEOUT" "$1" mem="$MEM" rootfstype=hostfs rootflags=/ rw \
        quiet uml_dir="$RUN" umid="$3" init="$2" con=null con0=fd:0,fd:1 </dev/null 2>&1 | sed -u 's/\r//g'
    return "${PIPESTATUS[0]}"
}

# ------------------------------------------------------------ kernel choice
probe() { # BIN MODROOT -> 0 if it boots, loads the CAN modules and creates vcan0
    local bin="$1" mod="$2" st="$RUN/probe.status"
    rm -f "$st"
    cat > "$RUN/probe.sh" <<P
#!/bin/sh
export PATH=/usr/sbin:/usr/bin:/sbin:/bin
mount -t proc proc /proc; mount -t sysfs sysfs /sys
for m in $CAN_MODULES; do insmod "$mod/kernel/\$m" || exit 1; done
ip link add dev vcan0 type vcan && ip link set up vcan0 && echo ok > "$st"
poweroff -f
P
    chmod +x "$RUN/probe.sh"
    local saved="$TIMEOUT"; TIMEOUT=60
    boot "$bin" "$RUN/probe.sh" "probe$$" > "$RUN/probe.log" 2>&1 || true
    TIMEOUT="$saved"
    if [ "$(cat "$st" 2>/dev/null)" = ok ]; then return 0; fi
    log "kernel $bin failed the vcan probe; last console lines:"
    grep -v '^ \[<' "$RUN/probe.log" | tail -4 | sed 's/^/    /' >&2
    return 1
}

modroot_of() { # DIR containing usr/lib/uml/modules/*/ -> module root with vcan.ko
    local d
    for d in "$1"/usr/lib/uml/modules/*/; do
        [ -f "$d/kernel/drivers/net/can/vcan.ko" ] && { echo "${d%/}"; return 0; }
    done
    return 1
}

fetch_unstable() { # -> sets BIN, MOD; Debian unstable UML + its libc in $CACHE
    local A="$CACHE/apt" dest="$CACHE/unstable"
    command -v patchelf >/dev/null 2>&1 || apt_install patchelf
    mkdir -p "$A/lists/partial" "$A/archives/partial" "$A/cache" "$A/etc"
    # the machine's own Debian mirror (or proxy) with suite sid (tests/uml/debian_source.py)
    local src
    src="$("$PY" "$REPO/tests/uml/debian_source.py" "${APT_DIR:-/etc/apt}")" \
        || { log "FAILURE: cannot derive a Debian unstable source from the apt configuration (see above)"; exit 96; }
    log "Debian unstable source: $src"
    echo "$src" > "$A/etc/sources.list"
    local o=(-o "Dir::Etc::SourceList=$A/etc/sources.list" -o Dir::Etc::SourceParts=/nonexistent
             -o "Dir::State::Lists=$A/lists" -o "Dir::Cache=$A/cache"
             -o "Dir::Cache::Archives=$A/archives" -o Debug::NoLocking=1)
    log "fetching Debian unstable user-mode-linux + libc6 into $CACHE (private apt state)"
    apt-get "${o[@]}" update >&2
    rm -rf "$A/debs" "$dest.new"; mkdir -p "$A/debs" "$dest.new"
    (cd "$A/debs" && apt-get "${o[@]}" download user-mode-linux libc6 >&2)
    for deb in "$A/debs"/*.deb; do dpkg-deb -x "$deb" "$dest.new"; done
    local L="$dest/usr/lib/x86_64-linux-gnu"
    rm -rf "$dest"; mv "$dest.new" "$dest"
    cp "$dest/usr/bin/linux.uml" "$dest/linux.uml.patched"
    patchelf --set-interpreter "$L/ld-linux-x86-64.so.2" --set-rpath "$L" "$dest/linux.uml.patched"
    BIN="$dest/linux.uml.patched"
    MOD="$(modroot_of "$dest")" || { log "no vcan.ko in the unstable package"; exit 96; }
}

if [ -n "${UML_BIN:-}" ]; then
    BIN="$UML_BIN"; MOD="${UML_MODROOT:?UML_MODROOT must be set with UML_BIN}"
elif [ -f "$CACHE/selected" ] && . "$CACHE/selected" && [ -x "${BIN:-}" ] && [ -d "${MOD:-}" ]; then
    :
else
    BIN=/usr/bin/linux.uml; MOD="$(modroot_of /)" || { log "no vcan.ko under /usr/lib/uml/modules"; exit 96; }
    if ! probe "$BIN" "$MOD"; then
        log "Debian stable's UML does not work here (AMX/XSAVE ptrace bug?); trying Debian unstable's"
        fetch_unstable
        probe "$BIN" "$MOD" || { log "FAILURE: no working UML kernel"; exit 96; }
    fi
    mkdir -p "$CACHE"; printf 'BIN=%q\nMOD=%q\n' "$BIN" "$MOD" > "$CACHE/selected"
fi
log "kernel: $BIN ($("$BIN" --version 2>/dev/null)), modules: $MOD"

# ------------------------------------------------------------ the real run
STATUS="$RUN/status"
ARGS=""
for a in "$@"; do ARGS+=" $(printf '%q' "$a")"; done
cat > "$RUN/init.sh" <<INIT
#!/bin/bash
# generated by tests/uml/run_in_uml.sh: PID 1 inside the UML guest
export PATH=$(dirname "$PY"):/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export HOME=${HOME:-/root}
export PYTHONPATH=$REPO
export PYTHONDONTWRITEBYTECODE=1
export MPTSC_REQUIRE_VCAN=1
export MPTSC_IN_UML=1
export LANG=C.UTF-8
export TERM=dumb
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mountpoint -q /dev || mount -t devtmpfs devtmpfs /dev
mkdir -p /dev/shm
mount -t tmpfs -o size=1g,mode=1777 shm /dev/shm
mount -t tmpfs -o size=512m,mode=1777 guesttmp "$RUN/guest-tmp"
export TMPDIR="$RUN/guest-tmp"
for m in $CAN_MODULES; do insmod "$MOD/kernel/\$m" || echo "guest: insmod \$m failed"; done
ip link set lo up
for i in vcan0 vcan1; do
    { ip link add dev \$i type vcan && ip link set up \$i; } || echo "guest: cannot create \$i"
done
echo "guest: up after \$(cut -d' ' -f1 /proc/uptime) s (kernel uptime); net: \$(ls /sys/class/net | tr '\n' ' ')"
cd "$REPO"
"$PY" -m pytest -m vcan -p no:cacheprovider --basetemp="$RUN/guest-tmp/pytest" $ARGS
rc=\$?
echo "\$rc" > "$STATUS"
sync
echo "guest: pytest exit \$rc at uptime \$(cut -d' ' -f1 /proc/uptime) s"
poweroff -f
INIT
chmod +x "$RUN/init.sh"

log "booting UML (timeout ${TIMEOUT}s, mem $MEM)"
start=$(date +%s%N)
set +e
boot "$BIN" "$RUN/init.sh" "mptsc$$"
krc=$?
set -e
log "UML exited ($krc) after $(( ($(date +%s%N) - start) / 1000000 )) ms wall"
if [ ! -s "$STATUS" ]; then
    log "FAILURE: guest never wrote a pytest status (kernel rc $krc; 124 = timeout)"
    exit 98
fi
rc="$(cat "$STATUS")"
log "pytest exit status in guest: $rc"
exit "$rc"

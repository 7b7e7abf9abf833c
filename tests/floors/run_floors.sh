#!/usr/bin/env bash
# The declared version floors of python-can, cantools and pymoo really work.
#
# Builds a fresh venv, installs exactly the floors that pyproject.toml declares for those three
# and for asammdf (the mf4 extra) (`>=X` read from [project].dependencies and
# [project.optional-dependencies].mf4, installed as `==X`, wheels only) together with the project
# and its mf4 extra (a regular, non-editable wheel), then runs the CLI smoke tests there, from an
# empty folder (the wheel alone: its shipped configs are package data, nothing of the work tree):
#   mptsc --help; mptsc bench serve --help; CAN_INTERFACE=virtual mptsc bench status (python-can's
#   own bus configuration: can.util.load_config); mptsc bench dbc --base-id 0x120 (cantools writes it);
#   mptsc tune tests/floors/tiny_tune.toml (a config file path; tiny budget);
#   mptsc config list (one line per shipped config: all of configs/*.toml, valve_sim among them);
#   mptsc tune with no config: the default job, the shipped valve_sim (its extends parent, model and
#   valve files resolved in the installed package), on 2 generations (--override algorithm.n_gen=2,
#   the config's population, workers and ray), writing runs/valve_sim/ under the empty folder;
#   mptsc simulate valve_sim --set train --format mf4 (a shipped config by name; asammdf writes it);
#   mptsc benchmark firmware: fails with the one line saying it needs a source checkout (no traceback).
# Needs only the package registries that pip is configured for (no other network).
#
# Usage: tests/floors/run_floors.sh
# Knobs: PYTHON (interpreter for the venv), MPTSC_FLOORS_KEEP=DIR (build the venv in DIR and
# keep it; default: a temporary directory, removed at the end).
# Exit code: 0 all smoke tests passed; 1 a smoke test failed; 3 the floors did not install.
set -uo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PY="${PYTHON:-python3}"
log() { echo "floors: $*" >&2; }
start=$(date +%s)

if [ -n "${MPTSC_FLOORS_KEEP:-}" ]; then
    WORK="$MPTSC_FLOORS_KEEP"; rm -rf "$WORK"; mkdir -p "$WORK"
else
    WORK="$(mktemp -d /tmp/mptsc-floors.XXXXXX)"
    trap 'rm -rf "$WORK"' EXIT
fi

FLOORS="$("$PY" - "$REPO/pyproject.toml" <<'PY'
import re, sys, tomllib
proj = tomllib.load(open(sys.argv[1], "rb"))["project"]
deps = proj["dependencies"] + proj["optional-dependencies"]["mf4"]
want = ("python-can", "cantools", "pymoo", "asammdf")
found = {}
for d in deps:
    m = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)\s*>=\s*([0-9][0-9A-Za-z.]*)\s*", d)
    if m and m.group(1).lower() in want:
        found[m.group(1).lower()] = m.group(2)
missing = [w for w in want if w not in found]
if missing:
    sys.exit(f"pyproject.toml declares no '>=' floor for {missing}")
print(" ".join(f"{k}=={v}" for k, v in found.items()))
PY
)" || { log "cannot read the floors from pyproject.toml"; exit 3; }
log "floors: $FLOORS"

"$PY" -m venv "$WORK/venv" || { log "python -m venv failed"; exit 3; }
VPY="$WORK/venv/bin/python"
# the project is built from the work tree (a copy: no build files left in it)
mkdir -p "$WORK/src"
tar -C "$REPO" --exclude=./.git --exclude='*.nbi' --exclude='*.nbc' --exclude=__pycache__ \
    --exclude=./runs --exclude=./sim -cf - . | tar -C "$WORK/src" -xf -
# shellcheck disable=SC2086  # FLOORS is a list of requirement words
if ! "$VPY" -m pip install --quiet --disable-pip-version-check --only-binary :all: $FLOORS "$WORK/src[mf4]" \
        >"$WORK/pip.log" 2>&1; then
    log "pip install of the floors with the project failed; its output:"
    grep -v "^WARNING: Location" "$WORK/pip.log" | sed 's/^/    /' >&2
    exit 3
fi
"$VPY" -m pip list --disable-pip-version-check 2>/dev/null \
    | grep -i -E '^(python-can|cantools|pymoo|asammdf|numpy) ' | sed 's/^/floors: installed /' >&2

fail=0
EMPTY="$WORK/empty"  # the working directory of every smoke test: nothing of the work tree in it
mkdir -p "$EMPTY"
smoke() { # NAME CMD... : run from an empty directory (nothing of the work tree on the path)
    local name="$1"; shift
    if (cd "$EMPTY" && OPENBLAS_NUM_THREADS=1 "$@" >"$WORK/$name.log" 2>&1); then
        log "ok    $name"
    else
        log "FAIL  $name; its output:"; sed 's/^/    /' "$WORK/$name.log" >&2; fail=1
    fi
}
M="$WORK/venv/bin/mptsc"
smoke help "$M" --help
smoke bench-serve-help "$M" bench serve --help
smoke bench-status-env env CAN_INTERFACE=virtual CAN_CHANNEL=floors "$M" bench status --listen 0.2
smoke bench-dbc "$M" bench dbc --base-id 0x120 --out "$WORK/bench.dbc"
smoke tune "$M" tune "$REPO/tests/floors/tiny_tune.toml" --serial --quiet --out "$WORK/run"
if [ "$fail" -eq 0 ] && [ ! -s "$WORK/run/front.csv" ]; then
    log "FAIL  tune: no front.csv in the run directory"; fail=1
fi
smoke config-list "$M" config list
shipped=$(find "$REPO/configs" -maxdepth 1 -name '*.toml' | wc -l)
listed=$(wc -l <"$WORK/config-list.log")
if [ "$listed" -ne "$shipped" ] || ! grep -q '^valve_sim  *MPTSC on the simulated valve' "$WORK/config-list.log"; then
    log "FAIL  config-list: $listed lines for $shipped shipped configs, or no valve_sim line"; fail=1
fi
smoke tune-default "$M" tune --quiet --override algorithm.n_gen=2
if [ ! -s "$EMPTY/runs/valve_sim/front.csv" ] || [ ! -s "$EMPTY/runs/valve_sim/config.toml" ]; then
    log "FAIL  tune-default: no runs/valve_sim/front.csv and config.toml under the working directory"; fail=1
fi
smoke simulate-mf4 "$M" simulate valve_sim --set train --format mf4 --out "$WORK/sim"
if ! ls "$WORK"/sim/*.mf4 >/dev/null 2>&1; then log "FAIL  simulate-mf4: no .mf4 written"; fail=1; fi
# needs the C sources of a checkout: one error line saying so, exit code 1, no traceback
(cd "$EMPTY" && "$M" benchmark firmware >"$WORK/benchmark-firmware.log" 2>&1); rc=$?
if [ "$rc" -eq 1 ] && [ "$(wc -l <"$WORK/benchmark-firmware.log")" -eq 1 ] \
        && grep -q '^error: benchmark firmware needs a source checkout' "$WORK/benchmark-firmware.log"; then
    log "ok    benchmark-firmware (refused: needs a source checkout)"
else
    log "FAIL  benchmark-firmware: exit $rc; its output:"; sed 's/^/    /' "$WORK/benchmark-firmware.log" >&2; fail=1
fi
log "done in $(( $(date +%s) - start )) s"
exit "$fail"

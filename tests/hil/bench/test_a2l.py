"""The A2L of a C bench build (``mptsc export --format a2l``) and our reader of it: the layout
equals the C header's, a2ltool's strict check passes, damaged files give one-line errors."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from hil.bench.a2l_export import a2l_text, write_a2l
from hil.config.emulator import load_emulator_config
from hil.config.ident import ident_config_hash
from hil.protocol.a2l import A2lError, read_a2l
from hil.protocol.xcp_ids import check_xcp_can_ids, xcp_can_ids, xcp_epk
from hil.protocol.xcp_map import CAL_BYTES, CAL_FIELDS, PARAM_RANGES, STATUS_BYTES, STATUS_FIELDS
from mptsc.errors import ConfigError
from tests.hil.firmware_lib import DEFAULT_CONFIG, FIRMWARE


@pytest.fixture(scope="module")
def a2l(tmp_path_factory):
    return write_a2l(DEFAULT_CONFIG, tmp_path_factory.mktemp("a2l"), udp_port=5601)


def test_reader_sees_what_the_writer_wrote(a2l):
    info = read_a2l(a2l)
    ecfg, tcfg = load_emulator_config(DEFAULT_CONFIG)
    assert info.epk == xcp_epk(ident_config_hash(tcfg, ecfg.settings))
    assert info.can_ids == xcp_can_ids(ecfg.base_id)
    assert info.udp == ("127.0.0.1", 5601)
    for name, (lo, hi) in PARAM_RANGES.items():
        item = info.characteristics[name]
        assert (item.a2l_type, item.ext, item.lower, item.upper) == ("FLOAT32_IEEE", 0, lo, hi)
    assert {f.name: f.offset for f in CAL_FIELDS} == {n: c.address for n, c in info.characteristics.items()}
    assert {f.name: f.offset for f in STATUS_FIELDS} == {n: m.address for n, m in info.measurements.items()}
    assert info.instances["record"][1] == 2


def test_layout_equals_the_c_header():
    text = (FIRMWARE / "include" / "xcp.h").read_text()
    macros = {m[1]: int(m[2]) for m in re.finditer(r"#define (XCP_(?:CAL|ST|STATUS)_\w+) (\d+)", text)}
    assert macros["XCP_CAL_BYTES"] == CAL_BYTES and macros["XCP_STATUS_BYTES"] == STATUS_BYTES
    for f in CAL_FIELDS:
        key = {"lambda": "LAMBDA", "t_p": "TP", "scenario_id": "SCENARIO"}.get(f.name, f.name.upper())
        assert macros[f"XCP_CAL_{key}"] == f.offset
    for f in STATUS_FIELDS:
        key = {"boot_counter": "BOOT"}.get(f.name, f.name.upper())
        assert macros[f"XCP_ST_{key}"] == f.offset


def test_a2ltool_strict_check(a2l, tmp_path):
    if shutil.which("a2ltool") is None:  # a tool the suite needs fails, never skips (tests/run installs it)
        pytest.fail("a2ltool (PyPI package a2ltool, in the test extra) is not installed: pip install -e '.[test]'")
    proc = subprocess.run(["a2ltool", str(a2l), "--check", "--strict"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bad = tmp_path / "bad.a2l"
    bad.write_text(a2l.read_text().replace("CM_IDENTITY 0.0 1e+30", "CM_NOWHERE 0.0 1e+30", 1))
    proc = subprocess.run(["a2ltool", str(bad), "--check", "--strict"], capture_output=True, text=True)
    assert proc.returncode != 0


@pytest.mark.parametrize(("edit", "message"), [
    (lambda t: t.replace("/end MODULE", ""), "does not close"),
    (lambda t: re.sub(r"EPK \"[^\"]*\"\n", "", t), "no EPK"),
    (lambda t: t.replace("VALUE 0x0 RL_FLOAT32", "VALUE 0x0 RL_NONE", 1), "record layout RL_NONE"),
    (lambda t: t.replace("ECU_ADDRESS 0x4", "ECU_ADDRESS four", 1), "n_samples"),
])
def test_damaged_a2l_is_one_line_error(a2l, tmp_path, edit, message):
    bad = tmp_path / "bad.a2l"
    bad.write_text(edit(a2l.read_text()))
    with pytest.raises(A2lError, match=message) as err:
        read_a2l(bad)
    assert "\n" not in str(err.value) and str(bad) in str(err.value)


def test_xcp_ids_outside_the_window():
    assert xcp_can_ids(0x100) == (0x610, 0x611)
    with pytest.raises(ConfigError, match="window"):
        xcp_can_ids(0x660)
    with pytest.raises(ConfigError, match="both"):
        check_xcp_can_ids(0x100, 0x700, 0x700)


def test_a2l_text_refuses_bad_arguments():
    with pytest.raises(ValueError, match="identifier"):
        a2l_text(DEFAULT_CONFIG, name="a-b")

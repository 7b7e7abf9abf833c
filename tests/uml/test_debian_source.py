"""tests/uml/debian_source.py: the UML harness's Debian unstable source from fixture apt dirs
(deb822 and one-line files, -security skipped, nothing derivable). Mirror URIs here are file:
paths and loopback addresses: the repository names no host."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent / "debian_source.py"
_spec = importlib.util.spec_from_file_location("debian_source", SCRIPT)
assert _spec is not None and _spec.loader is not None
ds = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ds)

KEY = "/usr/share/keyrings/debian-archive-keyring.gpg"


def _apt(tmp_path: Path, files: dict[str, str]) -> Path:
    d = tmp_path / "apt"
    (d / "sources.list.d").mkdir(parents=True)
    for name, text in files.items():
        (d / name).write_text(text, encoding="utf-8")
    return d


def _run(apt: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), str(apt)], capture_output=True, text=True)


def test_deb822_security_first_is_skipped(tmp_path: Path) -> None:
    apt = _apt(tmp_path, {"sources.list.d/debian.sources": (
        "Types: deb\n"
        "URIs: file:///srv/mirror/debian-security\n"
        "Suites: bookworm-security\n"
        "Components: main\n"
        f"Signed-By: {KEY}\n"
        "\n"
        "# a comment between stanzas\n"
        "Types: deb deb-src\n"
        "URIs: http://127.0.0.1:3142/debian/\n"
        "Suites: bookworm bookworm-updates\n"
        "Components: main contrib\n"
        f"Signed-By: {KEY}\n")})
    r = _run(apt)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"deb [signed-by={KEY}] http://127.0.0.1:3142/debian sid main"


def test_one_line_list_with_options(tmp_path: Path) -> None:
    apt = _apt(tmp_path, {
        "sources.list": (
            "# deb file:///old/debian buster main\n"
            f"deb [arch=amd64 signed-by={KEY}] file:///srv/mirror/debian-security trixie-security main\n"
            "deb-src file:///srv/src/debian trixie main\n"
            "deb file:///srv/mirror/debian trixie main non-free-firmware  # the Debian mirror\n"),
        "sources.list.d/other.list": "deb file:///srv/vendor/apt vendor-stable main\n",
    })
    assert ds.unstable_source(apt) == f"deb [signed-by={KEY}] file:///srv/mirror/debian sid main"


def test_order_and_foreign_repositories(tmp_path: Path) -> None:
    # a vendor repository first (not a Debian suite), then a disabled stanza, then Debian in a .list
    apt = _apt(tmp_path, {
        "sources.list.d/a-vendor.sources": "Types: deb\nURIs: file:///srv/vendor\nSuites: nodistro\nComponents: main\n",
        "sources.list.d/b-off.sources": "Enabled: no\nTypes: deb\nURIs: file:///srv/off/debian\nSuites: sid\n",
        "sources.list.d/c-debian.list": "deb http://127.0.0.2/debian bookworm-backports main\n",
        "sources.list.d/ignored.list.disabled": "deb file:///srv/never/debian bookworm main\n",
    })
    assert ds.unstable_source(apt) == f"deb [signed-by={KEY}] http://127.0.0.2/debian sid main"


@pytest.mark.parametrize("files, why", [
    ({}, "no apt 'deb' entry"),
    ({"sources.list.d/sec.sources": "Types: deb\nURIs: file:///srv/sec\nSuites: bookworm-security\n",
      "sources.list": "deb file:///srv/vendor vendor main\ndeb file:///srv/old stretch/updates main\n"},
     "no Debian suite among"),
])
def test_nothing_derivable_is_a_clear_error(tmp_path: Path, files: dict, why: str) -> None:
    apt = _apt(tmp_path, files)
    r = _run(apt)
    assert r.returncode == 2 and r.stdout == ""
    assert why in r.stderr and "cannot derive a Debian unstable source" in r.stderr
    if files:
        assert "bookworm-security (sec.sources)" in r.stderr and "vendor (sources.list)" in r.stderr

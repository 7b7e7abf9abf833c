"""mptsc.lazy_names: a package's published names, imported on first use."""

from __future__ import annotations

import sys
import types

import pytest

from mptsc.lazy_names import lazy_names


def test_a_published_name_is_loaded_once_and_an_unknown_one_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    package = types.ModuleType("fake_package")
    monkeypatch.setitem(sys.modules, "fake_package", package)
    table = {"dumps": "json", "join_path": "os.path:join"}
    load, names = lazy_names("fake_package", table, ["dumps", "join_path"])
    import json
    import os.path

    assert load("dumps") is json.dumps and package.__dict__["dumps"] is json.dumps  # kept: no second lookup
    assert load("join_path") is os.path.join
    assert {"dumps", "join_path"} <= set(names())
    with pytest.raises(AttributeError, match="module 'fake_package' has no attribute 'loads'"):
        load("loads")

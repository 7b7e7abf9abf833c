"""Figures without pyplot's global state (:mod:`tuning.figure`): no package module selects a
backend or uses pyplot, and the helpers clear a given figure and write only with a path."""

from __future__ import annotations

import ast
import pathlib

import matplotlib
import pytest
from matplotlib.figure import Figure

from tuning.figure import new_figure, save_figure

ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = ("mptsc", "plant_models", "tuning", "hil")


def global_state_uses(source: str) -> list[str]:
    """``matplotlib.use(...)`` calls and pyplot imports in *source* (as ``line: what``)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "use" \
                and isinstance(node.func.value, ast.Name) and node.func.value.id in ("matplotlib", "mpl"):
            found.append(f"{node.lineno}: matplotlib.use")
        elif isinstance(node, ast.Import) and any(a.name == "matplotlib.pyplot" for a in node.names):
            found.append(f"{node.lineno}: import matplotlib.pyplot")
        elif isinstance(node, ast.ImportFrom) and (node.module == "matplotlib.pyplot" or (
                node.module == "matplotlib" and any(a.name == "pyplot" for a in node.names))):
            found.append(f"{node.lineno}: from matplotlib import pyplot")
    return found


def test_the_scan_finds_planted_uses():
    planted = ("import matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
               "from matplotlib import pyplot\n")
    assert sorted(line.split(":")[0] for line in global_state_uses(planted)) == ["2", "3", "4"]
    assert global_state_uses("from matplotlib.figure import Figure\nfig = Figure()\n") == []


def test_no_package_module_touches_pyplot_or_the_backend():
    bad = [f"{path.relative_to(ROOT)}:{hit}" for pkg in PACKAGES for path in sorted((ROOT / pkg).rglob("*.py"))
           for hit in global_state_uses(path.read_text(encoding="utf-8"))]
    assert bad == []


def test_new_figure_is_unknown_to_pyplot_and_keeps_the_backend():
    backend = matplotlib.get_backend()
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    fig = new_figure(None, (3.0, 2.0))
    assert isinstance(fig, Figure) and tuple(fig.get_size_inches()) == (3.0, 2.0)
    assert plt.get_fignums() == before and matplotlib.get_backend() == backend


def test_a_given_figure_is_cleared_and_keeps_its_size():
    own = Figure(figsize=(5.0, 4.0))
    own.subplots(2, 2)
    fig = new_figure(own, (9.0, 9.0))
    assert fig is own and fig.axes == [] and tuple(fig.get_size_inches()) == (5.0, 4.0)
    with pytest.raises(TypeError, match="fig must be a matplotlib.figure.Figure"):
        new_figure("figure", (1.0, 1.0))  # type: ignore[arg-type]


def test_save_figure_writes_only_given_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)

    def drawn() -> Figure:
        fig = new_figure(None, (2.0, 2.0))
        fig.subplots().plot([0, 1], [1, 0])
        return fig

    fig = drawn()
    assert save_figure(fig, None) is fig and list(tmp_path.iterdir()) == []
    save_figure(drawn(), tmp_path / "a.png")
    save_figure(drawn(), tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()  # no timestamp in the file

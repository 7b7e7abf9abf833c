"""No function of the packages takes more than twelve parameters (issue 25: what travels together
is grouped in a named tuple or a dataclass, as the compiled loops' constants, state and record)."""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("mptsc", "plant_models", "tuning", "hil")
MOST = 12


def long_signatures(files: list[pathlib.Path]) -> list[str]:
    """``path:line: name takes N parameters`` for every function of *files* with more than MOST
    (self / cls not counted; *args and **kwargs count one each)."""
    bad = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            a = node.args
            n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)
            if (a.posonlyargs + a.args) and (a.posonlyargs + a.args)[0].arg in ("self", "cls"):
                n -= 1
            if n > MOST:
                bad.append(f"{path}:{node.lineno}: {node.name} takes {n} parameters")
    return bad


def test_no_function_takes_more_than_twelve_parameters() -> None:
    files = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    assert long_signatures(files) == []


def test_the_check_catches_a_long_signature(tmp_path: pathlib.Path) -> None:
    src = tmp_path / "m.py"
    src.write_text("def ok(a, b, *c, **d): pass\n"
                   "class K:\n    def m(self, a, b, c, d, e, f, g, h, i, j, k, l): pass\n"
                   "def long(a, b, c, d, e, f, g, h, i, j, k, l, *, m): pass\n")
    assert long_signatures([src]) == [f"{src}:4: long takes 13 parameters"]

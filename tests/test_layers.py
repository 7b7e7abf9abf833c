"""The import contract of the project (read from the source, function-local imports included).

* Layers, one way: ``mptsc`` (core, without ``mptsc.cli``) <- ``plant_models`` <- ``tuning`` <-
  ``hil`` <- ``mptsc.cli``; nothing imports ``mptsc.cli``.
* Inside ``tuning``: the root modules (errors, pareto, params_file) <- ``sim`` <- ``search`` <-
  ``front``; ``paper`` uses only the root. Inside ``hil``: ``hil.errors`` <- ``protocol`` <-
  ``config`` <- ``bench`` | ``host`` (the bench and the host never import each other).
* No import cycles between modules.
* No forwarding: a name imported from one of our modules is defined there (a package
  ``__init__`` may publish its own sub-modules' names); every package ``__init__`` has ``__all__``.
* Function-local imports of our own packages only in the CLI (its lazy start).
* The CLI over public functions: ``mptsc.cli`` imports of ``tuning``, ``hil`` and ``plant_models``
  only the names a package ``__init__`` publishes (its ``__all__`` without its sub-modules), and
  of the core only public modules and names (no leading underscore). A package ``__init__`` loads
  what it publishes lazily: its ``_LAZY`` table maps each name to the module that defines it
  (``"module"`` or ``"module:name"``), and its ``TYPE_CHECKING`` imports say the same.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("mptsc", "plant_models", "tuning", "hil")


def _show(path: pathlib.Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, pathlib.Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The module of ours that an imported dotted name refers to (longest prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in MODULES:
            return cand
    return None


def _imports(path: pathlib.Path) -> list[tuple[str, int, bool, ast.ImportFrom | ast.Import]]:
    """(imported module of ours, line, function-local?, node) of every import in *path*."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    local_nodes = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    local_nodes.add(id(sub))
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            targets = [f"{node.module}.{a.name}" for a in node.names]
        for t in targets:
            mod = _resolve(t)
            if mod is not None:
                out.append((mod, node.lineno, id(node) in local_nodes, node))
    return out


def _layer(module: str) -> tuple[int, str]:
    """(rank, group) of a module: lower ranks may not import higher ones."""
    top = module.split(".")[0]
    if module == "mptsc.cli" or module.startswith("mptsc.cli.") or module == "mptsc.__main__":
        return 40, "cli"
    return {"mptsc": 0, "plant_models": 10, "tuning": 20, "hil": 30}[top], top


TUNING_RANK = {"tuning": 0, "tuning.sim": 1, "tuning.paper": 1, "tuning.search": 2, "tuning.front": 3,
               "tuning.benchmark": 4}
HIL_RANK = {"hil": 0, "hil.protocol": 1, "hil.config": 2, "hil.bench": 3, "hil.host": 3}


def _sub(module: str, ranks: dict[str, int]) -> str:
    parts = module.split(".")
    sub = ".".join(parts[:2])
    return sub if sub in ranks else parts[0]


def layer_violations(modules: dict[str, pathlib.Path]) -> list[str]:
    """Every import that goes up a layer or sideways between sibling sub-packages."""
    bad = []
    for mod, path in modules.items():
        rank, _ = _layer(mod)
        for target, line, _, _ in _imports(path):
            t_rank, t_group = _layer(target)
            where = f"{_show(path)}:{line}: {mod} imports {target}"
            if t_group == "cli" and rank != 40:
                bad.append(where + " (nothing imports the CLI)")
            elif t_rank > rank:
                bad.append(where + " (upward import)")
            for top, ranks in (("tuning", TUNING_RANK), ("hil", HIL_RANK)):
                if mod.split(".")[0] == top and target.split(".")[0] == top:
                    a, b = _sub(mod, ranks), _sub(target, ranks)
                    if a == b:
                        continue
                    if ranks[b] > ranks[a] or (ranks[b] == ranks[a] and a != b):
                        bad.append(where + f" ({b} is not below {a})")
                    if a == "tuning.paper" and b != "tuning":
                        bad.append(where + " (the paper study uses only tuning's root modules)")
    return bad


def cycles(modules: dict[str, pathlib.Path]) -> list[list[str]]:
    """Import cycles between modules (each as the list of modules on it)."""
    graph = {m: sorted({t for t, *_ in _imports(p) if t != m and not m.startswith(t + ".")})
             for m, p in modules.items()}
    found, state, stack = [], {}, []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in graph.get(m, ()):
            if state.get(n) == 1:
                found.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return found


def _defined(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for tg in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names |= {n.id for n in ast.walk(tg) if isinstance(n, ast.Name)}
    return names


def forwarded_imports(files: list[pathlib.Path]) -> list[str]:
    """``from M import n`` where M (ours) does not define n (and is not n's own package)."""
    bad = []
    for path in files:
        for target, line, _, node in _imports(path):
            if not isinstance(node, ast.ImportFrom) or node.module != target:
                continue
            defined = _defined(MODULES[target])
            for alias in node.names:
                if alias.name in defined or f"{target}.{alias.name}" in MODULES:
                    continue
                if MODULES[target].name == "__init__.py":
                    continue  # a package's published API (checked by its __all__)
                bad.append(f"{_show(path)}:{line}: {alias.name} is not defined in {target}")
    return bad


LIBRARIES = ("tuning", "hil", "plant_models")


def _literal(tree: ast.Module, name: str) -> object:
    """The literal value assigned to *name* at the top of *tree* (None if not assigned)."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    return None


def published(package: str) -> set[str]:
    """The names *package* (ours, a package) publishes: its ``__all__`` without its sub-modules."""
    tree = ast.parse(MODULES[package].read_text(encoding="utf-8"))
    names = _literal(tree, "__all__")
    assert isinstance(names, list), f"{package}/__init__.py: __all__ must be a literal list"
    return {n for n in names if f"{package}.{n}" not in MODULES}


def _is_package(module: str) -> bool:
    return module in MODULES and MODULES[module].name == "__init__.py"


def _private(dotted: str) -> bool:
    return any(part.startswith("_") and part != "__init__" for part in dotted.split("."))


def cli_import_violations(modules: dict[str, pathlib.Path]) -> list[str]:
    """Imports in the CLI modules *modules* of anything but a published name of a ``tuning``,
    ``hil`` or ``plant_models`` package, or of a private core module or name (module-level and
    function-local imports, and ``__import__`` / ``import_module`` of a literal name)."""
    bad = []
    for path in modules.values():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            where = f"{_show(path)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.Import):
                for alias in node.names:
                    top = alias.name.split(".")[0]
                    if top in LIBRARIES:
                        bad.append(f"{where}: import {alias.name} (import published names: from PACKAGE import NAME)")
                    elif top == "mptsc" and _private(alias.name):
                        bad.append(f"{where}: import {alias.name} (a private module)")
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                top = node.module.split(".")[0]
                if top not in LIBRARIES + ("mptsc",):
                    continue
                for alias in node.names:
                    name = f"{node.module}.{alias.name}"
                    if _private(name):
                        bad.append(f"{where}: {name} (a private name)")
                    elif top == "mptsc":
                        continue
                    elif not _is_package(node.module):
                        bad.append(f"{where}: {name} ({node.module} is not a package: import from its "
                                   "package's published names)")
                    elif alias.name not in published(node.module):
                        bad.append(f"{where}: {name} (not published by {node.module}/__init__.py)")
            elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
                func = node.func
                called = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
                target = node.args[0].value
                if called in ("__import__", "import_module") and isinstance(target, str) and (
                        target.split(".")[0] in LIBRARIES or _private(target)):
                    bad.append(f"{where}: {called}({target!r}) (import published names)")
    return bad


def lazy_table_problems(package: str) -> list[str]:
    """A package ``__init__``'s ``_LAZY`` table against its ``__all__``, the modules it names and
    its ``TYPE_CHECKING`` imports."""
    path = MODULES[package]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    lazy = _literal(tree, "_LAZY")
    if lazy is None:
        return []
    assert isinstance(lazy, dict)
    bad = []
    if set(lazy) != published(package):
        bad.append(f"{_show(path)}: _LAZY and the published names of __all__ differ: "
                   f"{sorted(set(lazy) ^ published(package))}")
    for name, target in lazy.items():
        module, _, attr = target.partition(":")
        if not (module == package or module.startswith(package + ".")):
            bad.append(f"{_show(path)}: {name} -> {target} is not {package}'s own module")
        elif module not in MODULES or (attr or name) not in _defined(MODULES[module]):
            bad.append(f"{_show(path)}: {name} -> {target}: not defined there")
    checking = [n for n in tree.body if isinstance(n, ast.If) and isinstance(n.test, ast.Name)
                and n.test.id == "TYPE_CHECKING"]
    for node in (sub for block in checking for sub in ast.walk(block)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(package + "."):
            for alias in node.names:
                name = alias.asname or alias.name
                expected = node.module if alias.asname in (None, alias.name) else f"{node.module}:{alias.name}"
                if lazy.get(name) != expected:
                    bad.append(f"{_show(path)}:{node.lineno}: TYPE_CHECKING import of {name} from {expected}, "
                               f"_LAZY says {lazy.get(name)}")
    return bad


def test_layers_are_one_way() -> None:
    assert layer_violations(MODULES) == []


def test_no_import_cycles() -> None:
    assert cycles(MODULES) == []


def test_no_module_forwards_another_modules_names() -> None:
    files = list(MODULES.values()) + sorted((ROOT / "tests").rglob("*.py"))
    assert forwarded_imports(files) == []


def test_function_local_imports_of_ours_only_in_the_cli() -> None:
    bad = []
    for mod, path in MODULES.items():
        if _layer(mod)[1] == "cli" or mod == "mptsc":
            continue
        bad += [f"{_show(path)}:{line}: {target}" for target, line, local, _ in _imports(path) if local]
    assert bad == []


@pytest.mark.parametrize("package", [m for m, p in MODULES.items() if p.name == "__init__.py"])
def test_every_package_states_its_public_names(package: str) -> None:
    tree = ast.parse(MODULES[package].read_text(encoding="utf-8"))
    assigned = {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
                if isinstance(t, ast.Name)}
    assert "__all__" in assigned, f"{package}/__init__.py has no __all__"


def test_the_cli_imports_only_published_names() -> None:
    cli = {m: p for m, p in MODULES.items() if _layer(m)[1] == "cli"}
    assert cli_import_violations(cli) == []


@pytest.mark.parametrize("package", [m for m, p in MODULES.items() if p.name == "__init__.py"])
def test_published_names_are_loaded_from_their_modules(package: str) -> None:
    assert lazy_table_problems(package) == []


def test_the_cli_rule_catches_internal_imports(tmp_path: pathlib.Path) -> None:
    """Planted in a CLI module: a module below a package, a sub-module, an unpublished name, a
    private name (function-local too), ``import PACKAGE`` and a literal ``__import__``."""
    cmd = tmp_path / "cmd.py"
    cmd.write_text(
        "from tuning.search import load_config\n"  # published: fine
        "from mptsc.kernel import select_index\n"  # a public core module: fine
        "from tuning.search.config import TuneConfig\n"
        "from tuning.front import diagnose\n"
        "from hil.host import no_such_name\n"
        "import plant_models.identification\n"
        "from mptsc.kernel import _private\n"
        "def f():\n"
        "    from hil._hidden import x\n"
        "    return __import__('tuning.sim.scenarios')\n"
    )
    bad = cli_import_violations({"mptsc.cli.cmd": cmd})
    assert [line.split(": ", 1)[0].rsplit(":", 1)[1] for line in bad] == ["3", "4", "5", "6", "7", "9", "10"], bad
    assert "is not a package" in bad[0] and "not published" in bad[1] and "not published" in bad[2]


def test_the_contract_catches_an_upward_import(tmp_path: pathlib.Path) -> None:
    """The checks fail on a planted upward import, a function-local import of the CLI, a
    sideways import between sibling sub-packages and a planted cycle."""
    up = tmp_path / "up.py"
    up.write_text("from hil.protocol.codec import Codec\n")
    assert any("upward import" in v for v in layer_violations({"plant_models.up": up}))
    local = tmp_path / "local.py"
    local.write_text("def f():\n    from mptsc.cli import main\n")
    assert any("nothing imports the CLI" in v for v in layer_violations({"tuning.sim.local": local}))
    side = tmp_path / "side.py"
    side.write_text("import hil.host.client\n")
    assert any("is not below" in v for v in layer_violations({"hil.bench.side": side}))
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("import tuning.errors\n")
    b.write_text("def g():\n    import tuning.pareto\n")
    assert cycles({"tuning.errors": b, "tuning.pareto": a}) == [["tuning.errors", "tuning.pareto", "tuning.errors"]]

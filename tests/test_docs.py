"""What the documentation names exists: repository paths, dotted module names, ``mptsc`` command lines.

Sources: ``README.md``, ``CHANGELOG.md``, ``CONTRIBUTING.md`` and ``docs/**/*.md`` (their whole text), and the comments
and docstrings of the repository's ``.py``, ``.c``, ``.h`` and ``.sh`` files (plus the extension-less
bash scripts ``tests/run`` and ``.ci/run``); hidden folders, ``__pycache__``, ``build`` and
``*.egg-info`` are not read. Every test is parametrized by file, and a failure names ``file:line``.

(a) **Paths.** A repository path is a token ``TOP/...`` whose first component is one of
    :data:`TOP_DIRS` (``mptsc/``, ``plant_models/``, ``tuning/``, ``hil/``, ``tests/``, ``configs/``,
    ``notebooks/``, ``docs/``, ``.ci/``), not preceded by ``/``, ``.``, ``~``, ``-``, a word
    character or ``<`` (so ``/tmp/...``, ``~/...``, ``../x`` and ``RUN/can/...`` are no such
    token), made of word characters, ``. - / *``; trailing ``.`` and ``,`` belong to the sentence.
    It must exist relative to the repository root (a ``*`` one must match a file); a ``:LINE``
    suffix must be a line of that file. Not checked: a path right after ``--out``, ``-o``,
    ``--write-params`` or ``>`` (a file a command writes), and a path with a placeholder
    component (all capitals without a dot, e.g. ``configs/NAME``). Anything not under
    :data:`TOP_DIRS` (a user's run directory ``runs/...``, ``sim/``, ``diag/``) is not a
    repository path. In Markdown, the target of every relative link ``[text](target)`` must
    exist relative to the Markdown file, and a ``#anchor`` in a link to a Markdown file must be
    one of its headings (GitHub's anchors); ``http(s)://`` and ``mailto:`` targets are not checked.
(b) **Dotted names.** A token ``PKG.name[.name...]`` with ``PKG`` one of :data:`PACKAGES`, not
    preceded by ``/``, ``.``, ``-`` or a word character and not followed by ``-`` or ``/``, must
    be a module (``importlib.util.find_spec``) or an attribute path below the longest such module
    (``tuning.sim.closed_loop.run_batch``). Not a module name: a token whose last component is a
    file extension (``mptsc.c``, ``bench_cfg.h``); a logger name ``mptsc.<PKG>.<module>`` (the
    library logs under ``mptsc.`` + its module name) is checked as ``<PKG>.<module>``.
(c) **Command lines.** In the fenced code blocks of ``README.md`` and ``docs/``, every command
    (lines ending in ``\\`` joined; ``#`` comment lines and trailing comments dropped; commands
    split at ``&&``, ``||``, ``;``, ``|`` and ``&``; redirections dropped; leading ``VAR=value`` and
    ``time`` dropped) whose first word is ``mptsc`` must be accepted by the real parser,
    ``mptsc.cli.build_parser().parse_args(words[1:])``; argparse's ``SystemExit(2)`` is a failure.
    Placeholders in these lines must parse (``RUN_DIR``, ``knee.toml``, not ``[--flag]`` or
    ``a|b``).
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import importlib.util
import io
import os
import re
import shlex
import sys
import tokenize
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: First components of repository paths (a), and the packages whose dotted names are checked (b).
TOP_DIRS = ("mptsc", "plant_models", "tuning", "hil", "tests", "configs", "notebooks", "docs", ".ci")
PACKAGES = ("mptsc", "plant_models", "tuning", "hil", "tests")

#: Last components that make a dotted token a file name, not a module name.
FILE_EXTENSIONS = frozenset(
    "py c h toml md json npz csv dbc sh txt html png db blf asc mf4 ipynb log ini yaml yml sqlite "
    "sha256 o so a nbi nbc".split()
)

_SKIP_DIRS = {"__pycache__", "build", "node_modules"}
_SHELL_SCRIPTS = ("tests/run", ".ci/run")

_PATH = re.compile(
    r"(?<![\w./~\-<])((?:" + "|".join(re.escape(d) for d in TOP_DIRS) + r")/[\w.\-/*]*)(?::(\d+))?"
)
_OUTPUT_BEFORE = re.compile(r"(?:--out|--write-params|-o)[ =]$|>\s*$")
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*$")
_LINK = re.compile(r"\[[^\]\n]*\]\(([^)\s]+)\)")
_DOTTED = re.compile(
    r"(?<![\w./\-])((?:" + "|".join(PACKAGES) + r")(?:\.[A-Za-z_]\w*)+)(?![\w\-/])(\*)?"
)
_FENCE = re.compile(r"^\s*(```|~~~)")


@dataclass(frozen=True)
class Snippet:
    """A piece of a file's text (a comment, a docstring, a whole Markdown file) and its first line."""

    line: int
    text: str


# ---------------------------------------------------------------------------------------------
# the sources


def _walk(suffixes: tuple[str, ...]) -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = sorted(
            d for d in dirnames if not d.startswith(".") and d not in _SKIP_DIRS and not d.endswith(".egg-info")
        )
        out += [Path(dirpath) / f for f in sorted(filenames) if f.endswith(suffixes)]
    return out


def _markdown_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "CHANGELOG.md", ROOT / "CONTRIBUTING.md"]
    return [f for f in files if f.exists()] + sorted((ROOT / "docs").rglob("*.md"))


def _code_files() -> list[Path]:
    files = _walk((".py", ".c", ".h", ".sh"))
    return files + [ROOT / s for s in _SHELL_SCRIPTS if (ROOT / s).exists()]


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)


def _python_snippets(source: str) -> list[Snippet]:
    """The comments (tokenize) and docstrings (module, class, function) of Python *source*."""
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            out.append(Snippet(tok.start[0], tok.string))
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                if isinstance(first.value.value, str):
                    out.append(Snippet(first.value.lineno, first.value.value))
    return out


_C_TOKEN = re.compile(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', re.S)


def _c_snippets(source: str) -> list[Snippet]:
    """The ``/* */`` and ``//`` comments of C *source* (string and character literals skipped)."""
    return [
        Snippet(source.count("\n", 0, m.start()) + 1, m.group())
        for m in _C_TOKEN.finditer(source)
        if m.group().startswith("/")
    ]


_SH_COMMENT = re.compile(r"(?:^|(?<=\s))#(?!!)[^\n]*", re.M)


def _shell_snippets(source: str) -> list[Snippet]:
    """The ``#`` comments of a shell script (a ``#`` at a line's start or after white space)."""
    return [Snippet(source.count("\n", 0, m.start()) + 1, m.group()) for m in _SH_COMMENT.finditer(source)]


def _snippets(path: Path) -> list[Snippet]:
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".md":
        return [Snippet(1, text)]
    if path.suffix == ".py":
        return _python_snippets(text)
    if path.suffix in (".c", ".h"):
        return _c_snippets(text)
    return _shell_snippets(text)


def _line_of(snippet: Snippet, pos: int) -> int:
    return snippet.line + snippet.text.count("\n", 0, pos)


MARKDOWN = _markdown_files()
SOURCES = MARKDOWN + _code_files()


# ---------------------------------------------------------------------------------------------
# (a) paths


def _path_problem(path: str, line: str | None) -> str | None:
    path = path.rstrip(".,")
    if any(_PLACEHOLDER.match(part) for part in path.split("/")):
        return None
    if "*" in path:
        return None if any(ROOT.glob(path.rstrip("/"))) else "matches no file"
    target = ROOT / path
    if not target.exists():
        return "does not exist"
    if line is not None:
        if not target.is_file():
            return "has a line number but is not a file"
        n_lines = len(target.read_text(encoding="utf-8", errors="replace").splitlines())
        if not 1 <= int(line) <= n_lines:
            return f"has {n_lines} lines"
    return None


def anchors(md: Path) -> set[str]:
    """GitHub's anchors of the headings of *md* (lower case, punctuation dropped, spaces -> ``-``;
    a repeated heading gets ``-1``, ``-2``, ...), fenced code blocks skipped."""
    out: set[str] = set()
    fence = None
    for line in md.read_text(encoding="utf-8").splitlines():
        m = _FENCE.match(line)
        if m:
            fence = None if fence == m.group(1) else (fence or m.group(1))
            continue
        h = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if fence is None and h:
            slug = re.sub(r"[^\w\- ]", "", h.group(1).strip().lower()).replace(" ", "-")
            n, cand = 0, slug
            while cand in out:
                n += 1
                cand = f"{slug}-{n}"
            out.add(cand)
    return out


def _link_problem(md: Path, target: str) -> str | None:
    if re.match(r"^[a-z][a-z0-9+.\-]*:", target):
        return None
    file_part, _, anchor = target.partition("#")
    dest = md.parent / file_part if file_part else md
    if not dest.exists():
        return "link target does not exist"
    if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
        return f"{dest.name} has no heading #{anchor}"
    return None


def path_problems(path: Path) -> list[str]:
    """``file:line: message`` for every repository path in *path* that does not exist."""
    out = []
    for snip in _snippets(path):
        for m in _PATH.finditer(snip.text):
            line_start = snip.text.rfind("\n", 0, m.start()) + 1
            if _OUTPUT_BEFORE.search(snip.text[line_start:m.start()]):
                continue
            problem = _path_problem(m.group(1), m.group(2))
            if problem:
                out.append(f"{_rel(path)}:{_line_of(snip, m.start())}: {m.group(0).rstrip('.,')} {problem}")
        if path.suffix == ".md":
            for m in _LINK.finditer(snip.text):
                problem = _link_problem(path, m.group(1))
                if problem:
                    out.append(f"{_rel(path)}:{_line_of(snip, m.start())}: ({m.group(1)}) {problem}")
    return out


@pytest.mark.parametrize("path", SOURCES, ids=_rel)
def test_named_paths_exist(path: Path) -> None:
    problems = path_problems(path)
    assert not problems, "paths that do not exist:\n" + "\n".join(problems)


# ---------------------------------------------------------------------------------------------
# (b) dotted module names


def _hil_config_fields() -> frozenset[str]:
    from hil.config.campaign import HilConfig

    return frozenset(HilConfig.model_fields)


def _name_problem(name: str, prefix: bool = False) -> str | None:
    parts = name.split(".")
    if parts[-1] in FILE_EXTENSIONS:
        return None
    if parts[0] == "hil" and len(parts) > 1 and parts[1] in _hil_config_fields():
        return None  # a field of a campaign config's [hil] table
    if parts[0] == "mptsc" and len(parts) > 2 and parts[1] in PACKAGES and parts[1] != "mptsc":
        parts = parts[1:]  # a logger name: mptsc.<module>
    for k in range(len(parts), 0, -1):
        module = ".".join(parts[:k])
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if found:
            break
    else:
        return "is no module"
    obj = importlib.import_module(module)
    attrs = parts[k:]
    if prefix and attrs:  # NAME_*: some attribute starts with the last component
        *attrs, start = attrs
    for i, attr in enumerate(attrs):
        if not hasattr(obj, attr):
            return f"is no module, and {module} has no attribute path {'.'.join(parts[k:])}"
        obj = getattr(obj, attr)
        home = getattr(obj, "__module__", None) if i == 0 and hasattr(obj, "__qualname__") else None
        is_package = hasattr(sys.modules[module], "__path__")
        if isinstance(home, str) and home != module and not (is_package and home.startswith(module + ".")):
            return f"is defined in {home}, not in {module}"  # imported there: name where it is defined
    if prefix and parts[k:] and not any(a.startswith(start) for a in dir(obj)):
        return f"names no attribute of {module} (prefix {start}*)"
    return None


def name_problems(path: Path) -> list[str]:
    """``file:line: message`` for every dotted name of our packages in *path* that does not resolve."""
    out = []
    for snip in _snippets(path):
        for m in _DOTTED.finditer(snip.text):
            problem = _name_problem(m.group(1), prefix=bool(m.group(2)))
            if problem:
                out.append(f"{_rel(path)}:{_line_of(snip, m.start())}: {m.group(0)} {problem}")
    return out


@pytest.mark.parametrize("path", SOURCES, ids=_rel)
def test_named_modules_resolve(path: Path) -> None:
    problems = name_problems(path)
    assert not problems, "dotted names that do not resolve:\n" + "\n".join(problems)


# ---------------------------------------------------------------------------------------------
# (c) mptsc command lines


def fenced_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the lines inside fenced code blocks, continuation lines joined."""
    out: list[tuple[int, str]] = []
    fence = None
    pending: tuple[int, str] | None = None
    for no, line in enumerate(text.splitlines(), 1):
        m = _FENCE.match(line)
        if fence is None:
            if m:
                fence = m.group(1)
            continue
        if m and m.group(1) == fence:
            fence, pending = None, None
            continue
        if pending is not None:
            line, no = pending[1] + " " + line.strip(), pending[0]
            pending = None
        if line.rstrip().endswith("\\"):
            pending = (no, line.rstrip()[:-1])
            continue
        out.append((no, line))
    return out


_SEPARATORS = {"&&", "||", ";", "|", "&"}
_REDIRECT = re.compile(r"^\d*(?:>>?|<|>&|&>)")
_ASSIGNMENT = re.compile(r"^[A-Za-z_]\w*=")


def commands(line: str) -> list[list[str]]:
    """The ``mptsc`` commands of one shell *line*, each as its words (``mptsc`` first)."""
    if line.lstrip().startswith("#"):
        return []
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    words = list(lexer)
    out, current = [], []
    for word in [*words, ";"]:
        if word in _SEPARATORS:
            out.append(current)
            current = []
        else:
            current.append(word)
    found = []
    for cmd in out:
        clean, skip = [], False
        for word in cmd:
            if skip:
                skip = False
                continue
            if _REDIRECT.match(word):
                skip = _REDIRECT.sub("", word) == ""  # "> file": the file is the next word
                continue
            clean.append(word)
        while clean and (_ASSIGNMENT.match(clean[0]) or clean[0] == "time"):
            clean.pop(0)
        if clean and clean[0] == "mptsc":
            found.append(clean)
    return found


def _parse_error(parser, args: list[str]) -> str | None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            parser.parse_args(args)
        except SystemExit as exc:
            if exc.code not in (0, None):
                return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {exc.code}"
    return None


def command_problems(path: Path) -> tuple[int, list[str]]:
    """(number of mptsc commands, ``file:line: message`` for each the parser refuses) of *path*."""
    from mptsc.cli import build_parser

    parser = build_parser()
    n, out = 0, []
    for no, line in fenced_lines(path.read_text(encoding="utf-8")):
        for words in commands(line):
            n += 1
            problem = _parse_error(parser, words[1:])
            if problem:
                out.append(f"{_rel(path)}:{no}: {shlex.join(words)}\n    {problem}")
    return n, out


DOC_PAGES = [p for p in MARKDOWN if p.name != "CHANGELOG.md"]


@pytest.mark.parametrize("path", DOC_PAGES, ids=_rel)
def test_command_lines_parse(path: Path) -> None:
    _, problems = command_problems(path)
    assert not problems, "mptsc command lines the parser refuses:\n" + "\n".join(problems)


# ---------------------------------------------------------------------------------------------
# the checkers themselves


def test_checkers_find_what_they_should(tmp_path: Path) -> None:
    """Each rule flags a broken example and passes a good one (so the checks above can fail)."""
    assert _path_problem("tuning/sim/closed_loop.py", "1") is None
    assert _path_problem("tuning/sim/closed_loop.py", "999999") is not None
    assert _path_problem("hil/PROTOCOL.md", None) == "does not exist"
    assert _path_problem("configs/NAME", None) is None
    assert [m.group(1) for m in _PATH.finditer("see runs/x, /tmp/hil/x, ~/tests/x and `hil/x.py`.")] == ["hil/x.py"]
    assert _name_problem("tuning.sim.closed_loop.LANES") is None
    assert _name_problem("tuning.sim.sim_model.SimModel.prepare") is None
    assert _name_problem("mptsc.tuning.search.progress") is None
    assert _name_problem("hil.sim_adapter") is not None
    assert _name_problem("tuning.sim.closed_loop.no_such_name") is not None
    assert _name_problem("hil.host.campaign.RayBenchPool") is not None  # imported there, defined in ray_pool
    assert _name_problem("hil.host.ray_pool.RayBenchPool") is None
    assert _name_problem("tuning.tune") is None  # a package publishes its sub-modules' names
    assert _name_problem("hil.firmware.mptsc.c") is None
    assert _name_problem("hil.benches") is None  # [[hil.benches]] of a campaign config
    assert _name_problem("tuning.sim.loop_state.STATUS_", prefix=True) is None
    assert _name_problem("tuning.sim.closed_loop.NO_SUCH_", prefix=True) is not None
    assert commands("pip install -e . && mptsc tune configs/valve_sim.toml  # the main job") == [
        ["mptsc", "tune", "configs/valve_sim.toml"]]
    assert commands("mptsc bench serve -c vcan0 & mptsc bench tune x.toml") == [
        ["mptsc", "bench", "serve", "-c", "vcan0"], ["mptsc", "bench", "tune", "x.toml"]]
    assert commands("CAN_INTERFACE=virtual time mptsc config schema --kind tune > x.json") == [
        ["mptsc", "config", "schema", "--kind", "tune"]]
    assert fenced_lines("text\n```sh\nmptsc front show \\\n  RUN_DIR\n# c\n```\nmptsc x\n") == [
        (3, "mptsc front show  RUN_DIR"), (5, "# c")]
    assert anchors(ROOT / "README.md") >= {"set-up-two-commands", "tuning-from-python"}
    assert _link_problem(ROOT / "README.md", "docs/index.md#no-such-heading") is not None
    assert _link_problem(ROOT / "README.md", "#commands") is None
    md = tmp_path / "page.md"
    md.write_text("```sh\nmptsc front show RUN_DIR\nmptsc front show [--json] RUN_DIR\nmptsc tune --no-such\n```\n")
    n, problems = command_problems(md)
    assert n == 3 and len(problems) == 2, problems

"""The ``mptsc`` command line: a thin shell over library functions.

Every subcommand is one module in this package exposing ``add_subparser(subparsers)``; the
module registers its parser and sets ``func`` (called with the parsed arguments, returning an
exit code). Subcommand modules import the heavy packages (tuning, hil, plant_models, ray, can)
only inside ``func``, so ``mptsc --help`` and ``import mptsc`` stay fast.

The common options (``--debug``, ``-v``, ``--log-level``) are accepted before or after the
subcommand; help texts are shown as plain text (reStructuredText markup of the docstrings the
parsers use as descriptions is removed, see :func:`plain_text`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import pkgutil
import re
import sys
import warnings
from collections.abc import Iterator, Sequence
from typing import Protocol, TextIO

__all__ = ["EXIT_CODES", "CliError", "build_parser", "iter_parsers", "main", "plain_text"]

#: Subcommand modules, in the order ``mptsc --help`` lists them; others found in the package follow.
_ORDER = ("tune", "simulate", "paper", "identify", "front", "export", "bench", "benchmark", "config")

#: Exit codes of every subcommand (shown by ``mptsc --help``).
EXIT_CODES = {
    0: "success",
    1: "error (one 'error: ...' line; --debug shows the traceback)",
    2: "usage error (bad options or arguments)",
    3: "the run stopped on an infrastructure fault and is resumable (mptsc tune ... --resume)",
    130: "interrupted (Ctrl-C)",
}

_LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


class CliError(Exception):
    """An error meant for the user: printed as one ``error: ...`` line without a traceback."""


_ROLE = re.compile(r":(?:mod|func|class|meth|attr|data|obj|exc|ref|doc|py:\w+):`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(text: str | None) -> str | None:
    """*text* without reStructuredText markup: ``x`` -> x, :mod:`a.b` -> a.b, :func:`~a.b` -> a.b."""
    if not text:
        return text
    text = _ROLE.sub(lambda m: m.group(1), text)
    return _LITERAL.sub(lambda m: m.group(1), text)


def _subcommand_modules() -> list[str]:
    found = {
        info.name
        for info in pkgutil.iter_modules(__path__)
        if not info.name.startswith("_")
    }
    ordered = [name for name in _ORDER if name in found]
    return ordered + sorted(found - set(ordered))


def iter_parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """*parser* and every parser below it (subcommands, their actions, ...), depth first."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            seen = set()
            for sub in action.choices.values():  # aliases map to the same parser
                if id(sub) not in seen:
                    seen.add(id(sub))
                    yield from iter_parsers(sub)


def _add_common(parser: argparse.ArgumentParser, top: bool) -> None:
    """--debug, -v and --log-level; below the top level their default is SUPPRESS, so an option
    given before the subcommand is not reset by the subcommand's parser."""
    extra = {} if top else {"default": argparse.SUPPRESS}
    group = parser.add_argument_group("common options")
    group.add_argument("--debug", action="store_true", help="show full tracebacks on errors",
                       **({"default": False} if top else extra))
    group.add_argument("-v", "--verbose", action="count", help="more log output (-v: DEBUG)",
                       **({"default": 0} if top else extra))
    group.add_argument("--log-level", type=str.upper, choices=_LOG_LEVELS,
                       help="level of the mptsc.* log lines on stderr (default INFO: progress of tune "
                            "when stderr is not a terminal, sessions of bench serve, warnings)",
                       **({"default": None} if top else extra))


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mptsc")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every subcommand registered."""
    epilog = "exit codes:\n" + "\n".join(f"  {code:<4} {text}" for code, text in EXIT_CODES.items())
    parser = argparse.ArgumentParser(
        prog="mptsc",
        description="Model predictive trajectory set control: tune, simulate and test on benches.",
        epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"mptsc {_version()}",
                        help="show the installed version and exit")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _subcommand_modules():
        importlib.import_module(f"{__name__}.{name}").add_subparser(subparsers)
    for sub in iter_parsers(parser):
        _add_common(sub, top=sub is parser)
        sub.description = plain_text(sub.description)
        sub.epilog = plain_text(sub.epilog)
        for action in sub._actions:
            action.help = plain_text(action.help)
            for choice in getattr(action, "_choices_actions", ()):
                choice.help = plain_text(choice.help)
    return parser


class _StderrHandler(logging.StreamHandler):
    """A stream handler writing to whatever ``sys.stderr`` is at emit time (pytest and
    notebooks replace it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: TextIO) -> None:  # StreamHandler.__init__ assigns it
        pass


@contextlib.contextmanager
def logging_to_stderr(verbose: int, level: str | None) -> Iterator[None]:
    """One stderr handler on the ``mptsc`` logger while the command runs (the CLI's only
    logging setup; the library configures none). Default INFO; -v DEBUG; --log-level wins.
    The logger's previous level and handlers are restored afterwards (``main`` called in-process)."""
    if level is None:
        level = "INFO" if verbose <= 0 else "DEBUG"
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    logger = logging.getLogger("mptsc")
    saved = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False  # a root handler (basicConfig in a notebook) would print twice
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]


#: BLAS threads per process: every matrix here is tiny (p <= 6), and threaded BLAS on a busy
#: machine costs milliseconds per call in thread start-up (set before numpy is imported).
_SINGLE_THREADED_BLAS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class _ShowWarning(Protocol):
    """The signature of ``warnings.showwarning``."""

    def __call__(self, message: Warning | str, category: type[Warning], filename: str, lineno: int,
                 file: TextIO | None = None, line: str | None = None) -> None: ...


def _one_line_warnings(show: _ShowWarning) -> _ShowWarning:
    """A ``warnings.showwarning`` that prints our own warnings as one ``warning: ...`` line on
    stderr (like errors) and hands the others to *show* (Python's)."""

    def showwarning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                    file: TextIO | None = None, line: str | None = None) -> None:
        if category.__module__.split(".")[0] in ("mptsc", "plant_models", "tuning", "hil"):
            print(f"warning: {message}", file=sys.stderr if file is None else file)
        else:
            show(message, category, filename, lineno, file, line)

    return showwarning


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mptsc`` console script; returns the process exit code (see
    :data:`EXIT_CODES`)."""
    for var in _SINGLE_THREADED_BLAS:
        os.environ.setdefault(var, "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        with logging_to_stderr(args.verbose, args.log_level), warnings.catch_warnings():
            if not args.debug:  # catch_warnings restores Python's showwarning afterwards
                warnings.showwarning = _one_line_warnings(warnings.showwarning)
            return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # the CLI's one place that turns errors into a line
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

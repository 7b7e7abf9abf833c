"""``mptsc benchmark TARGET``: speed measurements that print figures and same-run ratios.

Each target is a module of this package exposing ``add_arguments(parser)`` and
``run(args) -> int``; the module imports what it measures lazily inside ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil

__all__ = ["add_subparser"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("benchmark", help="measure speed (controller, sim, tune, can, firmware)")
    targets = parser.add_subparsers(dest="target", metavar="TARGET", required=True)
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        sub = targets.add_parser(info.name, help=(module.__doc__ or "").strip().splitlines()[0])
        module.add_arguments(sub)
        sub.set_defaults(func=module.run)

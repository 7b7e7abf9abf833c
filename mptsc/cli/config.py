"""``mptsc config list|show|schema``: the shipped configs, a config resolved, the JSON Schema of every config kind.

``list`` names the configs shipped with the package, one a line with the first clause of its
leading comment (``--folder``: print the folder they are installed in); a CONFIG argument of any
command may be one of these names (:mod:`mptsc.shipped_configs`). ``show CONFIG`` prints the file
as the tools see it: ``extends`` resolved, validated, every default filled in, files as absolute
paths. ``schema [--kind KIND]`` prints the JSON Schema (from the pydantic models) for editors:
tune, campaign, bench, valve, model.
"""

from __future__ import annotations

import argparse


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("config", help="show a resolved config, print config JSON Schemas",
                              description=__doc__)
    sub = p.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    listing = sub.add_parser("list", help="name the shipped configs (one a line, with a description)")
    listing.add_argument("--folder", action="store_true", help="print the folder of the shipped configs instead")
    listing.set_defaults(func=run_list)
    show = sub.add_parser("show", help="print a config resolved (extends, defaults, paths) as TOML")
    show.add_argument("config", metavar="CONFIG", help="any config file of the project, or a shipped config name")
    show.set_defaults(func=run_show)
    schema = sub.add_parser("schema", help="print the JSON Schema of a config kind")
    schema.add_argument("--kind", default="tune", choices=("tune", "campaign", "bench", "valve", "model"),
                        help="which config (default: tune, a tuning job)")
    schema.set_defaults(func=run_schema)


def run_list(args: argparse.Namespace) -> int:
    from mptsc.shipped_configs import describe, shipped_folder, shipped_names

    if args.folder:
        print(shipped_folder())
        return 0
    names = shipped_names()
    width = max((len(n) for n in names), default=0)
    for name in names:
        print(f"{name:<{width}}  {describe(name)}".rstrip())
    return 0


def run_show(args: argparse.Namespace) -> int:
    from hil.config import resolved_config
    from mptsc.config_io import write_toml
    from mptsc.shipped_configs import resolve_config

    kind, data = resolved_config(resolve_config(args.config))
    print(write_toml(data, header=f"{args.config} resolved ({kind} config)"), end="")
    return 0


def run_schema(args: argparse.Namespace) -> int:
    import json

    from hil.config import json_schema

    print(json.dumps(json_schema(args.kind), indent=2))
    return 0

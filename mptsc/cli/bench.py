"""``mptsc bench serve|status|tune``: the emulated test bench, benches on a bus, HIL campaigns.

* ``serve`` - a CAN node that behaves like a real bench: the MPTSC at 10 kHz on the simulated
  valve, safety limits, watchdog, upload (default: the shipped ``bench_emulator`` config).
* ``status`` - lists the benches heard on a bus: state, last error, boot counter, session
  owner, heartbeat period, configuration and DBC hashes.
* ``conformance`` - runs the rules of PROTOCOL.md against whatever bench answers on a bus
  (one line per rule, non-zero exit on a failure; leaves the bench released and IDLE); with
  ``--protocol xcp --a2l FILE`` the rules of an XCP slave against its A2L (on UDP or CAN).
* ``dbc`` - writes the bench DBC with a bench's base id applied (absolute frame ids), for
  decoding a bus log in CANalyzer, CANape, asammdf or ``cantools decode``.
* ``tune`` - a HIL tuning campaign (e.g. the shipped ``hil_vcan``): the NSGA-II tuner, store and
  resume of ``mptsc tune`` with the candidates run on the campaign's benches.

Bus options follow python-can's command-line tools (``can.cli.add_bus_arguments``:
``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--bus-kwargs`` ...) plus ``--context``;
each key comes from, first match: the command line, the campaign's ``[[hil.benches]]`` table
(``tune``), the environment (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``), python-can's
configuration file (``~/.canrc``: ``[default]`` or the context's section). Every bus gets
acceptance filters for the bench windows it serves (``status``: every window).
"""

from __future__ import annotations

import argparse
import sys

#: the emulator's default config: a shipped config's name (:func:`mptsc.shipped_configs.resolve_config`)
DEFAULT_EMULATOR_CONFIG = "bench_emulator"


def _base_id(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer like 0x100, got {text!r}") from None


def _add_bus_args(p: argparse.ArgumentParser) -> None:
    import can.cli  # python-can's own option set (light import: no interface is loaded)

    can.cli.add_bus_arguments(p)
    p.add_argument("--context", default=argparse.SUPPRESS, metavar="NAME",
                   help="python-can configuration context: section [NAME] of ~/.canrc (then [default]), "
                        "CAN_INTERFACE_NAME ... (then CAN_INTERFACE ...)")


def _bus_overrides(args: argparse.Namespace) -> dict:
    """The bus keys given on the command line (can.cli leaves unset options out of *args*)."""
    keys = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "context")
    cfg = {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
    cfg.update(getattr(args, "bus_kwargs", {}) or {})
    return cfg


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="bench emulator, benches on a bus, HIL tuning campaigns",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="bench_command", metavar="ACTION", required=True)

    s = sub.add_parser("serve", help="run the emulated bench on a CAN bus")
    _add_bus_args(s)
    s.add_argument("--config", default=DEFAULT_EMULATOR_CONFIG, metavar="FILE",
                   help=f"emulator config: a file or a shipped config name (default {DEFAULT_EMULATOR_CONFIG})")
    s.add_argument("--base-id", type=_base_id, help="CAN id of offset 0, multiple of 0x20 (default from the config)")
    s.add_argument("--realtime", action="store_true", default=None, help="pace the loop to wall-clock time")
    s.add_argument("--boot-counter", type=int, help="boot counter to report (default from the config)")
    s.add_argument("--boot-file", metavar="FILE", help="keep the boot counter in FILE, +1 per start")
    s.add_argument("--duration", type=float, help="stop after this many seconds (default: until SIGINT/SIGTERM)")
    s.add_argument("--plant", choices=("valve", "linear_model"),
                   help="emulated plant: the simulated valve or the identified linear model as the C bench's "
                        "sim port (default from the config's [bench] plant, else valve)")
    s.set_defaults(func=run_serve)

    st = sub.add_parser("status", help="list the benches on a bus")
    _add_bus_args(st)
    st.add_argument("--listen", type=float, default=0.5, help="listening time in s (default 0.5)")
    st.set_defaults(func=run_status)

    c = sub.add_parser("conformance", help="check a bench against the rules of PROTOCOL.md (or its XCP slave "
                                           "against its A2L)")
    _add_bus_args(c)
    c.add_argument("--base-id", type=_base_id, default=0x100, help="CAN id of offset 0 (default 0x100)")
    c.add_argument("--protocol", choices=("mptsc", "xcp"), default="mptsc",
                   help="mptsc: PROTOCOL.md on the bus (default); xcp: the XCP slave the --a2l describes")
    c.add_argument("--a2l", metavar="FILE", help="the bench's A2L (--protocol xcp)")
    c.add_argument("--transport", choices=("udp", "can"), default="udp",
                   help="XCP transport (default udp; can: on the bus the bus options give)")
    c.add_argument("--host", help="XCP on UDP: the slave's address (default: the A2L's)")
    c.add_argument("--port", type=int, help="XCP on UDP: the slave's port (default: the A2L's)")
    c.add_argument("--lease", type=float, default=1.0, metavar="S", help="the bench's lease in s (default 1.0)")
    c.set_defaults(func=run_conformance)

    d = sub.add_parser("dbc", help="write the bench DBC with absolute frame ids (base id + offset)")
    d.add_argument("--base-id", type=_base_id, default=0x100,
                   help="CAN id of offset 0, multiple of 0x20 (default 0x100)")
    d.add_argument("--out", metavar="FILE", help="DBC file to write (default: print to standard output)")
    d.set_defaults(func=run_dbc)

    t = sub.add_parser("tune", help="HIL tuning campaign over the benches of a campaign config",
                       description="HIL tuning campaign. Bus options given here win over every bench's "
                                   "[[hil.benches]] keys; keys left out come from the environment "
                                   "(CAN_INTERFACE ...) or python-can's config file (~/.canrc).")
    t.add_argument("config", metavar="CAMPAIGN", help="campaign config: a file or a shipped config name, e.g. hil_vcan")
    t.add_argument("--out", help="run directory (default runs/NAME)")
    t.add_argument("--resume", action="store_true", help="continue an interrupted campaign")
    t.add_argument("--force", action="store_true", help="overwrite an existing run directory")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_bus_args(t)
    t.set_defaults(func=run_tune)


def run_serve(args: argparse.Namespace) -> int:
    from hil.bench import next_boot_counter, open_endpoint, serve_endpoint
    from mptsc.shipped_configs import resolve_config

    args.config = str(resolve_config(args.config, what="--config"))
    boot = args.boot_counter
    if args.boot_file:
        boot = next_boot_counter(args.boot_file)
    bus, ep = open_endpoint(args.config, bus_overrides=_bus_overrides(args), base_id=args.base_id,
                            realtime=args.realtime, boot_counter=boot, plant=args.plant)
    try:
        return serve_endpoint(bus, ep, duration_s=args.duration)
    finally:
        bus.shutdown()


def run_status(args: argparse.Namespace) -> int:
    from hil.host import format_table, scan
    from hil.protocol import EVERY_WINDOW, open_bus

    bus = open_bus(None, windows=EVERY_WINDOW, overrides=_bus_overrides(args))
    try:
        benches = scan(bus, args.listen)
        print(format_table(benches, bus.channel_info))
    finally:
        bus.shutdown()
    return 0


def run_conformance(args: argparse.Namespace) -> int:
    def show(line: str) -> None:
        print(line, flush=True)

    if args.protocol == "xcp":
        from hil.host import run_xcp_conformance

        if not args.a2l:
            raise ValueError("bench conformance --protocol xcp: give the bench's --a2l FILE")
        results = run_xcp_conformance(args.a2l, args.transport, host=args.host, port=args.port,
                                      bus_config=_bus_overrides(args), lease_s=args.lease, print_fn=show)
    else:
        from hil.host import run_conformance as check
        from hil.protocol import open_bus

        bus = open_bus(None, windows=[args.base_id], overrides=_bus_overrides(args))
        try:
            results = check(bus, args.base_id, print_fn=show)
        finally:
            bus.shutdown()
    failed = [r for r in results if not r.passed]
    print(f"{len(results) - len(failed)} of {len(results)} rules passed")
    return 1 if failed else 0


def run_dbc(args: argparse.Namespace) -> int:
    from hil.protocol import absolute_dbc_text, write_dbc

    if args.out:
        path = write_dbc(args.out, args.base_id)
        print(f"wrote the bench DBC for base id 0x{args.base_id:X} to {path}")
    else:
        print(absolute_dbc_text(args.base_id), end="")
    return 0


def run_tune(args: argparse.Namespace) -> int:
    from mptsc.shipped_configs import resolve_config

    return campaign(str(resolve_config(args.config)), args.out, resume=args.resume, force=args.force,
                    quiet=args.quiet, bus_overrides=_bus_overrides(args))


def campaign(config: str, out: str | None, *, resume: bool, force: bool, quiet: bool,
             bus_overrides: dict | None = None) -> int:
    """A HIL campaign (``bench tune``, and ``tune`` of a config with a ``[hil]`` table) through
    :func:`hil.run_campaign`; the summary table, or exit code 3 when it stopped on an
    infrastructure fault (resumable)."""
    from hil import run_campaign
    from tuning import InfrastructureError
    from tuning.search import print_summary

    try:
        summary = run_campaign(config, out, resume=resume, force=force, quiet=quiet, bus_overrides=bus_overrides)
    except InfrastructureError as exc:
        print(f"error: {exc}\nthe campaign stopped; continue it with: mptsc bench tune {config} --resume"
              + (f" --out {out}" if out else ""), file=sys.stderr)
        return 3
    print_summary([summary])
    return 0

"""CAN throughput: frames/s through the host adapter and the bench emulator, upload time vs ideal.

Runs the emulated bench in a thread of this process on the bus in use (``--interface
virtual`` by default, or e.g. ``--interface socketcan --channel vcan0``) and measures

* command round trips per second (IDENT_REQUEST -> IDENT through client and endpoint),
* frames/s of the upload of one experiment's record (data + block-CRC frames),
* that upload's wall time next to the ideal time of the same frames on a 1 Mbit/s classic
  CAN bus (about 130 bits per 8-byte frame incl. stuffing and inter-frame space), as a ratio
  (target <= 1.5 where the bus allows).
"""

from __future__ import annotations

import argparse
import json
import time
import uuid

#: bits per classic 8-byte data frame on the wire (11-bit id, worst-case-ish stuffing, IFS)
BITS_PER_FRAME = 130
IDEAL_BITRATE = 1_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-i", "--interface", default="virtual", help="python-can interface (default virtual)")
    parser.add_argument("-c", "--channel", help="channel (default: a private virtual channel)")
    parser.add_argument("--base-id", type=lambda s: int(s, 0), default=0x100, help="bench base id (default 0x100)")
    parser.add_argument("--duration-ms", type=float, default=200.0,
                        help="experiment length [ms] = record size (default 200 ms = 2000 samples)")
    parser.add_argument("--window", type=int, default=4, help="upload window in blocks (default 4)")
    parser.add_argument("--pings", type=int, default=300, help="command round trips to time (default 300)")
    parser.add_argument("--repeat", type=int, default=3, help="experiments; the best upload counts (default 3)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.bench import BenchEndpoint, make_engine
    from hil.config import BenchSettings, ident_config_hash
    from hil.host import BenchClient
    from hil.protocol import BenchParams, open_bus
    from mptsc.cli.tune import DEFAULT_CONFIG
    from mptsc.shipped_configs import resolve_config
    from tuning.search import load_config

    default_config = resolve_config(DEFAULT_CONFIG)
    if args.duration_ms <= 0 or args.duration_ms > 4900:
        raise ValueError("--duration-ms must be in (0, 4900]")
    if args.repeat < 1:
        raise ValueError("--repeat must be >= 1")
    channel = args.channel or (f"bench-{uuid.uuid4().hex[:8]}" if args.interface == "virtual" else None)
    if channel is None:
        raise ValueError("--channel is required with --interface " + args.interface)
    scen = [{"name": "bench", "start": 0.0, "target": 10.0, "duration_s": args.duration_ms / 1000.0,
             "pressure_bar": 100.0, "seed": 1}]
    cfg = load_config(default_config, {"scenarios.train": scen, "scenarios.validation": []})
    settings = BenchSettings(sensor_noise=False)
    h = ident_config_hash(cfg, settings)
    bench_bus = open_bus({"interface": args.interface, "channel": channel}, windows=[args.base_id])
    host_bus = open_bus({"interface": args.interface, "channel": channel}, windows=[args.base_id])
    ep = BenchEndpoint(bench_bus, make_engine(cfg, settings), config_hash=h, base_id=args.base_id)
    try:
        with ep:
            cl = BenchClient(host_bus, base_id=args.base_id, config_hash=h)
            cl.preflight()
            # command round trips (IDENT_REQUEST -> IDENT), nothing else on the bus
            t0 = time.perf_counter()
            for _ in range(args.pings):
                cl.ident_round_trip(1.0)
            rtt = (time.perf_counter() - t0) / args.pings
            cl.take()
            bp = BenchParams(3.0, 1e-5, 20.0, 0.8, 0.002, 0)
            best = None
            for _ in range(args.repeat):
                cl.start(cl.write_params(bp))
                cl.wait_result(10.0, poll_after_s=args.duration_ms / 1000.0)
                t_up = time.perf_counter()
                _, n, _ = cl.fetch(60.0, window_blocks=args.window)
                dt = time.perf_counter() - t_up
                st = cl.upload_stats
                assert st is not None  # fetch() set it
                cl.upload_done()
                frames = st.data_frames + st.crc_frames
                if best is None or dt < best[0]:
                    best = (dt, frames, st.requests, n, st.timeouts)
            cl.release()
    finally:
        bench_bus.shutdown()
        host_bus.shutdown()
    assert best is not None  # --repeat >= 1 (checked above)
    dt, frames, requests, n, timeouts = best
    info_frames = 2 + 2 * 2  # two UPLOAD_INFO requests answered with RESULT + UPLOAD_INFO
    ideal = (frames + requests + info_frames) * BITS_PER_FRAME / IDEAL_BITRATE
    row = {
        "interface": args.interface, "channel": channel, "samples": n, "upload_frames": frames,
        "requests": requests, "upload_s": dt, "upload_frames_per_s": frames / dt,
        "ideal_1mbit_s": ideal, "ratio_to_ideal": dt / ideal, "timeouts": timeouts,
        "command_round_trip_ms": rtt * 1e3, "commands_per_s": 1.0 / rtt, "window_blocks": args.window,
    }
    if args.json:
        print(json.dumps(row))
    else:
        print(f"bus {args.interface}:{channel}")
        print(f"  command round trip (IDENT_REQUEST -> IDENT): {rtt * 1e3:.3f} ms = {1 / rtt:.0f} commands/s")
        print(f"  upload of {n} samples: {frames} frames + {requests} requests in {dt * 1e3:.1f} ms = "
              f"{frames / dt:.0f} frames/s (window {args.window} blocks, {timeouts} timeouts)")
        print(f"  ideal on 1 Mbit/s classic CAN ({BITS_PER_FRAME} bits/frame): {ideal * 1e3:.1f} ms; "
              f"measured / ideal = {dt / ideal:.2f} (target <= 1.5)")
    return 0

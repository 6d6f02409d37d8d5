"""`smactl sim`, `smactl proxy` and `smactl virtual-mcu`: the simulated bench from the shell.

`sim` runs the plant, the MCU stand-in on a pty and the tracker server (sim.devices.bench_sim);
`proxy` puts the fault-injection proxy between a host and an MCU port (sim.devices.fault_proxy);
`virtual-mcu` runs the virtual MCU alone (sim.devices.virtual_mcu). The simulator is imported
only when one of them runs: `smactl run` on a lab PC never loads it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from smactl.controller.cli import argtypes
from smactl.controller.config.configfile import ConfigError


def add_cli(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    _add_sim(subparsers)
    _add_proxy(subparsers)
    _add_virtual_mcu(subparsers)


def parse_window(text: str) -> tuple[float, float]:
    """`T0:T1` (seconds after ready) -> (t0, t1)."""
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T0:T1 in seconds, got {text!r}") from None
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"need 0 <= T0 < T1, got {text!r}")
    return a, b


def _cmd_sim(args: argparse.Namespace) -> int:
    from smactl.sim.devices.bench_sim import run_sim

    try:
        return run_sim(args.config, args.mcu, args.csv, args.csv_period,
                       dropouts=tuple(args.dropout), unplugs=tuple(args.unplug),
                       live_port=args.live)
    except ConfigError as exc:
        print(f"smactl sim: config error: {exc}", file=sys.stderr)
        return 2


def _add_sim(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = subparsers.add_parser("sim", help="simulated bench: plant + MCU on a pty + tracker server")
    p.add_argument("--config", required=True, help="the daemon's config (config/sim.yaml)")
    p.add_argument("--mcu", choices=("virtual", "simavr"), default=None,
                   help="MCU stand-in (default: the config's sim.mcu)")
    p.add_argument("--csv", default=None, help="write the plant's true state to this CSV")
    p.add_argument("--csv-period", type=argtypes.positive, default=0.02, help="CSV row period, s")
    p.add_argument("--dropout", type=parse_window, action="append", default=[],
                   metavar="T0:T1", help="tracker sends nothing from T0 to T1 s after ready")
    p.add_argument("--unplug", type=parse_window, action="append", default=[], metavar="T0:T1",
                   help="the virtual MCU's port vanishes from T0 to T1 s after ready")
    p.add_argument("--live", type=argtypes.tcp_port, default=None, metavar="PORT",
                   help="serve the plant's true state to Foxglove on 127.0.0.1:PORT")
    p.set_defaults(func=_cmd_sim)
    return p


def _add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--mcu", required=True, help="the MCU's serial port or pty path")
    ap.add_argument("--link", required=True, help="symlink to create for the host to open")
    ap.add_argument("--drop", type=argtypes.probability, default=0.0,
                    help="per-byte drop probability")
    ap.add_argument("--corrupt", type=argtypes.probability, default=0.0,
                    help="per-byte bit-flip probability")
    ap.add_argument("--duplicate", type=argtypes.probability, default=0.0,
                    help="per-byte duplicate probability")
    ap.add_argument("--delay", type=argtypes.probability, default=0.0,
                    help="per-byte delay probability")
    ap.add_argument("--delay-ms", type=argtypes.nonnegative, default=10.0,
                    help="delay of a delayed byte")
    ap.add_argument("--seed", type=argtypes.nonnegative_int, default=0,
                    help="seed of the fault draws")
    ap.add_argument("--direction", choices=("both", "to-mcu", "to-host"), default="both",
                    help="which direction the faults hit")
    ap.set_defaults(func=_cmd_proxy)


def _cmd_proxy(args: argparse.Namespace) -> int:
    from smactl.sim.devices.fault_proxy import HOST_TO_MCU, MCU_TO_HOST, FaultConfig, FaultProxy

    directions = {
        "both": (HOST_TO_MCU, MCU_TO_HOST), "to-mcu": (HOST_TO_MCU,), "to-host": (MCU_TO_HOST,),
    }[args.direction]
    try:
        cfg = FaultConfig(
            drop=args.drop, corrupt=args.corrupt, duplicate=args.duplicate, delay=args.delay,
            delay_s=args.delay_ms / 1000.0, seed=args.seed, directions=directions,
        )
    except ValueError as exc:
        print(f"smactl proxy: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with FaultProxy(args.mcu, args.link, cfg) as proxy:
        print(f"proxy {args.link} <-> {args.mcu} ({cfg})", flush=True)
        stop.wait()
        for name, st in proxy.stats.items():
            print(f"{name}: {st}", flush=True)
    return 0


def _add_proxy(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    ap = subparsers.add_parser(
        "proxy", help="fault-injection proxy between host and MCU serial ports",
        description="A fault-injection byte proxy between a host and an MCU serial port "
                    "(pty to pty).",
    )
    _add_arguments(ap)
    return ap


def _add_virtual_mcu(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    from smactl.drivers.mcu import frame as fr

    ap = subparsers.add_parser("virtual-mcu", help="the virtual MCU alone on a pty (protocol v2, "
                               "byte-identical to the firmware); prints its PWM changes")
    ap.add_argument("--link", required=True, help="symlink path for the MCU's serial port")
    ap.add_argument("--protocol-version", type=int, default=fr.PROTOCOL_VERSION,
                    help="protocol version the virtual MCU reports")
    ap.add_argument("--duty-max", type=int, default=fr.DUTY_FULL,
                    help="the largest duty it accepts (full scale)")
    ap.add_argument("--test-build", action="store_true", help="answer TEST_HANG")
    ap.add_argument("--board-id", type=lambda v: int(v, 0), default=None,
                    help="IDENT board_id (u32, e.g. 0x5EED0002)")
    ap.set_defaults(func=_cmd_virtual_mcu)
    return ap


def _cmd_virtual_mcu(args: argparse.Namespace) -> int:
    from smactl.sim.devices.virtual_mcu import DEFAULT_BOARD_ID, McuConfig, VirtualMcu

    cfg = McuConfig(
        protocol_version=args.protocol_version, duty_max=args.duty_max,
        test_build=args.test_build,
        board_id=DEFAULT_BOARD_ID if args.board_id is None else args.board_id,
    )
    mcu = VirtualMcu(args.link, cfg, on_duty=lambda t, d: print(f"pwm t_s={t:.6f} duty={d:.4f}",
                                                                flush=True))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with mcu:
        print(f"ready pty={mcu.slave_path} link={args.link}", flush=True)
        stop.wait()
    return 0

"""python -m nighthawk_spot: the Spot pause/resume sidecar (see ../README.md)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

import zenoh

from .backends import Backend, SimBackend
from .sidecar import Keys, Sidecar, exposures, json_publisher, zenoh_config

log = logging.getLogger("nighthawk_spot")

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m nighthawk_spot",
        description="Pauses and resumes Spot (or the graph's simulated robot) on requests from the graph.",
    )
    parser.add_argument("--backend", choices=["sim", "sdk"], required=True)
    parser.add_argument(
        "--robot", default="spot", help="robot id in the keys spot/<robot>/... (default: spot)"
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"zenoh endpoint to connect to; repeatable (default: {DEFAULT_CONNECT})",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint to listen on; repeatable",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="serve even on a plain (unauthenticated) endpoint off loopback; without it such an endpoint "
        "needs --zenoh-config with mutual TLS",
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a Zenoh json5 config, e.g. security/sidecar.json5 from `nighthawk security init` (mutual TLS); "
        "--connect/--listen replace its endpoints when given",
    )
    parser.add_argument("--hostname", help="robot address (sdk backend)")
    parser.add_argument(
        "--max-hold-s",
        type=float,
        default=120.0,
        help="the longest a hold may last from its newest request, whatever the request asks (default: 120)",
    )
    parser.add_argument(
        "--rpc-timeout-s",
        type=float,
        default=5.0,
        help="bound on every call to the robot (default: 5)",
    )
    parser.add_argument(
        "--heartbeat-s",
        type=float,
        default=1.0,
        help="sdk backend: seconds between PlayMission heartbeats after a resume (default: 1.0)",
    )
    args = parser.parse_args(argv)
    if args.backend == "sdk" and not args.hostname:
        parser.error("--backend sdk needs --hostname")
    for name in ("heartbeat_s", "max_hold_s", "rpc_timeout_s"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0")
    try:
        args.keys = Keys.for_robot(args.robot)
    except ValueError as err:
        parser.error(str(err))
    return args


def sdk_backend(args: argparse.Namespace) -> Backend:
    try:
        from . import sdk
    except ImportError as err:
        sys.exit(
            f"error: --backend sdk needs the Boston Dynamics SDK ({err}); "
            "install bosdyn-client and bosdyn-mission: .venv/bin/pip install -r tools/requirements.txt"
        )
    try:
        return sdk.connect(args.hostname, heartbeat_s=args.heartbeat_s, rpc_timeout_s=args.rpc_timeout_s)
    except sdk.SdkSetupError as err:
        sys.exit(f"error: {err}")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")

    stop = threading.Event()
    # Handlers only set the event: the request loop notices within its poll interval and closes
    # the session on its way out.
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())

    connect = args.connect or ([] if args.zenoh_config else [DEFAULT_CONNECT])
    try:
        conf = zenoh_config(connect, args.listen, args.zenoh_config)
    except zenoh.ZError as err:
        sys.exit(f"error: cannot read the zenoh config: {err}")
    exposed = exposures(conf)
    if exposed and not args.insecure:
        sys.exit(
            "error: refusing to serve robot commands through " + ", ".join(exposed) + ": anyone on the "
            "network could pause the robot or forge its state. Use mutual TLS (`nighthawk security init "
            f"security --robot {args.robot}`, then --zenoh-config security/sidecar.json5), loopback "
            "endpoints only, or --insecure on a network you trust"
        )
    for exposure in exposed:
        log.warning("--insecure: serving through %s", exposure)
    # The robot first: a sidecar that says `ready` can serve requests.
    robot = sdk_backend(args) if args.backend == "sdk" else None
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as err:
        if robot is not None:
            robot.close()
        sys.exit(f"error: cannot open the zenoh session: {err}")
    backend = robot or SimBackend(json_publisher(session), args.keys.sim)
    try:
        log.info("serving %s with the %s backend", args.keys.cmd, backend.name)
        sidecar = Sidecar(session, args.keys, backend, max_hold_s=args.max_hold_s, rpc_timeout_s=args.rpc_timeout_s)
        sidecar.serve(stop, lambda: print("ready", flush=True))
    finally:
        backend.close()
        session.close()
    log.info("stopped")


if __name__ == "__main__":
    main()

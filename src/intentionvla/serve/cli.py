"""`intentionvla serve --policy CKPT`: serve a checkpoint over openpi's websocket protocol."""
from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys

from intentionvla.serve.safety import SafetyLimits
from intentionvla.serve.server import PolicyServer, ServerConfig, checkpoint_metadata


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("serve", help="serve a policy checkpoint over websocket (openpi protocol)",
                              description="Serve a checkpoint; see docs/serving.md.")
    p.add_argument("--policy", required=True, help="checkpoint directory")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default: loopback only)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--api-key", default=os.environ.get("INTENTIONVLA_API_KEY"),
                   help="require 'Authorization: Api-Key <KEY>' (default: $INTENTIONVLA_API_KEY)")
    p.add_argument("--debug", action="store_true", help="send tracebacks to clients with errors")
    p.add_argument("--max-message-bytes", type=int, default=ServerConfig.max_message_bytes)
    p.add_argument("--max-connections", type=int, default=ServerConfig.max_connections)
    p.add_argument("--idle-timeout", type=float, default=ServerConfig.idle_timeout_s, metavar="S",
                   help="close a connection that sends nothing for S seconds (0: never; default %(default)s)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--workspace", type=_floats(6), default=None, metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
                   help="workspace box for end-effector targets (m)")
    p.add_argument("--max-delta-pos", type=float, default=SafetyLimits.max_delta_pos, help="m per step")
    p.add_argument("--max-delta-rot", type=float, default=SafetyLimits.max_delta_rot, help="rad per step")
    p.set_defaults(func=run_serve)


def _floats(n: int):
    def parse(text: str) -> tuple[float, ...]:
        values = tuple(float(v) for v in text.split(","))
        if len(values) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return values
    return parse


def safety_limits(args: argparse.Namespace) -> SafetyLimits:
    box = {} if args.workspace is None else {"workspace_low": args.workspace[:3],
                                             "workspace_high": args.workspace[3:]}
    return SafetyLimits(max_delta_pos=args.max_delta_pos, max_delta_rot=args.max_delta_rot, **box)


def run_serve(args: argparse.Namespace) -> int:
    if not os.path.isdir(args.policy):
        raise FileNotFoundError(f"checkpoint directory not found: {args.policy}")
    # Bad limits and settings fail before the checkpoint loads.
    config = ServerConfig(host=args.host, port=args.port, api_key=args.api_key, debug=args.debug,
                          max_message_bytes=args.max_message_bytes,
                          max_connections=args.max_connections, safety=safety_limits(args),
                          idle_timeout_s=args.idle_timeout or None)
    from intentionvla.infer.policy import CheckpointPolicy

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.host not in ("127.0.0.1", "localhost", "::1") and not args.api_key:
        print(f"warning: serving on {args.host} without --api-key: anyone who can reach it can "
              "command the robot", file=sys.stderr)
    metadata = checkpoint_metadata(args.policy)  # the steps per chunk its clients should execute
    policy = CheckpointPolicy.from_checkpoint(args.policy, device=args.device)  # as `eval` loads it
    try:
        asyncio.run(PolicyServer(policy, config, metadata).run())
    except KeyboardInterrupt:
        pass
    return 0

"""`intentionvla serve --policy CKPT`: serve a checkpoint over openpi's websocket protocol."""
from __future__ import annotations

import asyncio
import logging
import os
import sys
from dataclasses import dataclass
from typing import Annotated

import tyro

from intentionvla.core.run_config import add_command, comma_separated
from intentionvla.serve.safety import SafetyLimits
from intentionvla.serve.server import PolicyServer, ServerConfig, checkpoint_metadata

API_KEY_ENV = "INTENTIONVLA_API_KEY"
BOX = "XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX"


@dataclass
class ServeConfig:
    """Serve a checkpoint; see docs/serving.md."""

    policy: str  # checkpoint directory
    host: str = "127.0.0.1"  # bind address (the default: loopback only)
    port: int = 8000
    api_key: str | None = None  # require 'Authorization: Api-Key <KEY>' (None: $INTENTIONVLA_API_KEY)
    debug: bool = False  # send tracebacks to clients with errors
    max_message_bytes: int = ServerConfig.max_message_bytes
    max_connections: int = ServerConfig.max_connections
    idle_timeout: Annotated[float, tyro.conf.arg(metavar="S")] = ServerConfig.idle_timeout_s  # close a connection that sends nothing for S seconds (0: never)
    device: str = "cpu"
    workspace: comma_separated(float, BOX) | None = None  # workspace box for end-effector targets (m)
    max_delta_pos: float = SafetyLimits.max_delta_pos  # m per step
    max_delta_rot: float = SafetyLimits.max_delta_rot  # rad per step

    def validate(self) -> None:
        if self.workspace is not None and len(self.workspace) != 6:
            raise ValueError(f"--workspace: expected 6 comma-separated numbers ({BOX}), "
                             f"got {','.join(map(str, self.workspace))!r}")

    def key(self) -> str | None:
        return os.environ.get(API_KEY_ENV) if self.api_key is None else self.api_key

    def safety_limits(self) -> SafetyLimits:
        self.validate()
        box = {} if self.workspace is None else {"workspace_low": tuple(self.workspace[:3]),
                                                 "workspace_high": tuple(self.workspace[3:])}
        return SafetyLimits(max_delta_pos=self.max_delta_pos, max_delta_rot=self.max_delta_rot, **box)

    def server_config(self) -> ServerConfig:
        return ServerConfig(host=self.host, port=self.port, api_key=self.key(), debug=self.debug,
                            max_message_bytes=self.max_message_bytes, max_connections=self.max_connections,
                            safety=self.safety_limits(), idle_timeout_s=self.idle_timeout or None)


def register(subparsers) -> None:
    add_command(subparsers, "serve", "serve a policy checkpoint over websocket (openpi protocol)", run_serve,
                ServeConfig)


def run_serve(args: ServeConfig) -> int:
    args.validate()
    if not os.path.isdir(args.policy):
        raise FileNotFoundError(f"checkpoint directory not found: {args.policy}")
    config = args.server_config()  # bad limits and settings fail before the checkpoint loads
    from intentionvla.infer.policy import CheckpointPolicy

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.host not in ("127.0.0.1", "localhost", "::1") and not config.api_key:
        print(f"warning: serving on {args.host} without --api-key: anyone who can reach it can "
              "command the robot", file=sys.stderr)
    metadata = checkpoint_metadata(args.policy)  # the steps per chunk its clients should execute
    policy = CheckpointPolicy.from_checkpoint(args.policy, device=args.device)  # as `eval` loads it
    try:
        asyncio.run(PolicyServer(policy, config, metadata).run())
    except KeyboardInterrupt:
        pass
    return 0

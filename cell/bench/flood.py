"""A flood of one kind of message, from a process of its own (`cell bench faults`).

``python -m cell.bench.flood --connect EP --key KEY --payload FILE --seconds S [--query]``
puts FILE's bytes on KEY (or queries KEY with them) as fast as one process can for S
seconds, then prints one JSON line: how many it sent. It ignores every reply.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import zenoh

from cell.bus import deploy_config, make_config

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cell.bench.flood")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--key", required=True)
    parser.add_argument("--payload", type=Path, required=True)
    parser.add_argument("--seconds", type=float, required=True)
    parser.add_argument("--query", action="store_true")
    args = parser.parse_args(argv)
    payload = args.payload.read_bytes()
    config = make_config(deploy_config("controller"), connect=[args.connect])
    sent = 0
    with zenoh.open(config) as session:
        publisher = None if args.query else session.declare_publisher(args.key)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            for _ in range(100):
                if publisher is not None:
                    publisher.put(payload)
                else:
                    session.get(args.key, lambda _reply: None, payload=payload, timeout=5.0)
            sent += 100
        if publisher is not None:
            publisher.undeclare()
    print(json.dumps({"sent": sent, "seconds": args.seconds}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

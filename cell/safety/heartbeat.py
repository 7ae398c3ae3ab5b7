"""The lease holder's heartbeat, sent by a process of its own (`cell.clients.heartbeat`).

``python -m cell.safety.heartbeat --config FILE --key KEY --lease ID --holder NAME
--period S --parent PID --header HEX`` opens a zenoh session like its controller's (FILE,
listening nowhere) and puts a `cell.protocol.Heartbeat` on KEY every S seconds while its
controller is well:

- it ends when its parent is gone, or closes its stdin (the lease is released);
- it sends nothing while the parent process is stopped (SIGSTOP, a debugger: its state in
  ``/proc`` is ``T``), so that the robot's watchdog stops a frozen controller's motion;
- it sends nothing when the parent's pulse, a byte on stdin every heartbeat, has not come
  for `PULSE_TIMEOUT_S` (a controller whose Python is wedged).

It imports only zenoh and the standard library, and writes the message itself (HEX is the
protocol's header, given by the controller; the body is the message's JSON), so that it
starts in a fraction of a second.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import sys
import time
from pathlib import Path

import zenoh

__all__ = ["PULSE_TIMEOUT_S", "main"]

PULSE_TIMEOUT_S = 1.0
"""The heartbeat stops when the controller's pulse has been missing this long."""


def stopped(pid: int) -> bool:
    """Whether process ``pid`` is stopped by a signal or a tracer (Linux /proc)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state in ("T", "t")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cell.safety.heartbeat")
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--key", required=True)
    parser.add_argument("--lease", required=True)
    parser.add_argument("--holder", required=True)
    parser.add_argument("--period", type=float, required=True)
    parser.add_argument("--parent", type=int, required=True)
    parser.add_argument("--header", required=True)
    args = parser.parse_args(argv)
    header = bytes.fromhex(args.header)
    config = zenoh.Config.from_json5(args.config.read_text(encoding="utf-8"))
    config.insert_json5("listen/endpoints", json.dumps([]))  # the controller's, not ours
    stdin = sys.stdin.buffer.fileno()
    with zenoh.open(config) as session:
        publisher = session.declare_publisher(
            args.key,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        last_pulse, seq = time.monotonic(), 0

        def beat() -> None:
            nonlocal seq
            body = {"seq": seq, "t_s": time.monotonic(), "lease": args.lease,
                    "holder": args.holder}  # fmt: skip
            publisher.put(header + json.dumps(body, separators=(",", ":")).encode())
            seq += 1

        beat()
        print("ready", flush=True)
        while os.getppid() == args.parent:
            ready, _, _ = select.select([stdin], [], [], args.period)
            if ready:
                if not os.read(stdin, 4096):
                    break  # the controller released the lease
                last_pulse = time.monotonic()
            if stopped(args.parent) or time.monotonic() - last_pulse > PULSE_TIMEOUT_S:
                continue  # a frozen controller's robot must stop: no heartbeat
            beat()
        publisher.undeclare()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

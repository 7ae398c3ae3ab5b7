"""Simulation truth for judging a run: where each body truly is, where each hole was drilled.

This is the only module of the controller side that reads ``cell/<cell>/sim/**`` (a test
keeps it so). Its values are for reports and benchmarks, labelled as simulation truth;
the control path measures with the tracker, as it must in a real cell.

Body names are those the sim agents publish (docs/simulation.md): ``flange``, ``c1``,
``c2``, ``chuck``, ``chuck.capto`` (the male Capto seat in the chuck), ``bushing``,
``base``, ``reflector``, ``<module>.capto``, ``<frame>.capto`` and ``<frame>``.
"""

from __future__ import annotations

import contextlib
import threading
import time

import zenoh

from cell.bus import Bus, Latest
from cell.geometry import Pose
from cell.protocol import BodyPose, DrilledHole, SimRobotTruth, decode, parse_key

__all__ = ["RECORD_LIMIT", "TruthMonitor"]

RECORD_LIMIT = 2_000_000
"""Samples a recording keeps at most (over two hours of a 250 Hz body stream)."""


class TruthMonitor:
    """The latest true pose of every simulated body, and the holes the robot drilled."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._raw: dict[str, bytes] = {}
        self._recording: dict[str, list[bytes]] = {}
        self._arrived = threading.Condition()
        self._subscriber = bus.session.declare_subscriber(bus.keys.sim_bodies(), self._on_body)
        self._robots: Latest[SimRobotTruth] = bus.latest(
            bus.keys.sim_states("robot"), SimRobotTruth
        )

    def _on_body(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        body = parse_key(str(sample.key_expr)).body
        if body is None:
            return
        raw = sample.payload.to_bytes()
        with self._arrived:
            self._raw[body] = raw
            recording = self._recording.get(body)
            if recording is not None and len(recording) < RECORD_LIMIT:
                recording.append(raw)
            self._arrived.notify_all()

    def bodies(self) -> list[str]:
        """The bodies whose truth has arrived."""
        with self._arrived:
            return sorted(self._raw)

    def pose(self, body: str, timeout_s: float = 1.0) -> Pose:
        """The latest true T_world_<body>; waits up to ``timeout_s`` for its first value.

        Raises `KeyError` naming the bodies known when none arrives.
        """
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while body not in self._raw:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    known = ", ".join(sorted(self._raw)) or "none yet"
                    raise KeyError(
                        f"no simulation truth for body {body!r} within {timeout_s:g} s "
                        f"(bodies: {known}); is the simulated cell running?"
                    )
                self._arrived.wait(remaining)
            raw = self._raw[body]
        key = self.bus.keys.sim_body(body)
        return decode(raw, BodyPose, key=key, reader="truth monitor").T_world_body.to_pose()

    def record(self, body: str) -> None:
        """Keep every true pose of ``body`` that arrives from now on (a ballbar's samples)."""
        with self._arrived:
            self._recording[body] = []

    def recorded(self, body: str) -> list[Pose]:
        """The true poses of ``body`` since `record`, oldest first; recording ends."""
        with self._arrived:
            raws = self._recording.pop(body, [])
        key = self.bus.keys.sim_body(body)
        poses = []
        for raw in raws:
            try:
                poses.append(
                    decode(raw, BodyPose, key=key, reader="truth monitor").T_world_body.to_pose()
                )
            except Exception:
                continue  # truth only labels the report: a garbled sample is dropped
        return poses

    def holes(self) -> list[DrilledHole]:
        """Where each hole was truly drilled (drill-frame coordinates), with its planned id."""
        truth = self._robots.latest()
        return [] if truth is None else list(truth.holes)

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()
        self._robots.close()

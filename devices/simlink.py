"""A simulated agent's traffic under ``cell/<cell>/sim/**``: the truth it owns and reads.

Only simulated drivers use this; a real driver never publishes ``sim/**``. Each key has one
writer (docs/simulation.md): a sim agent publishes the true poses of the bodies it owns
(`BodyPose` on ``sim/body/<body>``) and its own truth (``sim/state/<kind>/<id>``), reads
the truth of the others, serves its part of the sim commands, and holds a sim liveliness
token so that a controller can tell a simulated cell from a real one.

Truth carries the cell's seed. After ``reset`` to a new seed every reader ignores truth
that still carries the old one, so agents that reset a few milliseconds apart never mix
two cells.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel

from cell.bus import STREAM, Bus, CommandContext, CommandError, Latest, Publisher
from cell.protocol import (
    SIM_COMMANDS,
    SIM_STATE_MODELS,
    Ack,
    BodyPose,
    DeviceId,
    SimReset,
    SimTruth,
)
from devices.agent import DriverError
from devices.poses import matrix_of, pose_model

__all__ = ["BodyPublisher", "SimLink", "TruthPublisher"]

S = TypeVar("S", bound=SimTruth)

MOVED_M = 1e-8  # a body that moved less than this (and turned less than this in rad) is still
REPUBLISH_S = 0.5  # a body or truth that does not change is published again this often


class BodyPublisher:
    """Publishes one body's true pose when it moves, and every half second when it does not."""

    def __init__(self, link: SimLink, body: str) -> None:
        self.body = body
        self._link = link
        self._publisher = link.bus.publisher(link.bus.keys.sim_body(body), STREAM)
        self._last: NDArray[np.float64] | None = None
        self._last_t = -math.inf
        self._seq = 0

    def publish(self, T_world_body: NDArray[np.float64], force: bool = False) -> None:
        now = time.monotonic()
        last = self._last
        if not force and last is not None and now - self._last_t < REPUBLISH_S:
            moved = float(np.abs(T_world_body[:3, 3] - last[:3, 3]).max())
            turned = float(np.abs(T_world_body[:3, :3] - last[:3, :3]).max())
            if moved < MOVED_M and turned < MOVED_M:
                return
        self._last, self._last_t = T_world_body.copy(), now
        message = BodyPose(
            seq=self._seq,
            t_s=now,
            body=self.body,
            T_world_body=pose_model(T_world_body),
            seed=self._link.seed,
        )
        self._seq += 1
        self._publisher.put(message)


class TruthPublisher:
    """Publishes the agent's own truth (``sim/state/<kind>/<id>``) on change and twice a second."""

    def __init__(self, link: SimLink) -> None:
        self._link = link
        self._publisher: Publisher = link.bus.publisher(link.bus.keys.sim_state(link.device))
        self._last: dict[str, Any] | None = None
        self._last_t = -math.inf
        self._seq = 0

    def publish(self, force: bool = False, **fields: Any) -> None:
        now = time.monotonic()
        fields["seed"] = self._link.seed
        if not force and fields == self._last and now - self._last_t < REPUBLISH_S:
            return
        self._last, self._last_t = fields, now
        model = SIM_STATE_MODELS[self._link.device.kind]
        self._publisher.put(model(seq=self._seq, t_s=now, **fields))
        self._seq += 1


class SimLink:
    """The sim side of one agent's bus: truth publishers and readers, sim commands, reset."""

    def __init__(self, bus: Bus, device: DeviceId, seed: int) -> None:
        self.bus = bus
        self.device = device
        self.seed = seed
        self._bodies: dict[str, Latest[BodyPose]] = {}

    def declare(self) -> None:
        """Hold the sim liveliness token: the cell is simulated (declare before the device's)."""
        self.bus.declare_token(self.bus.keys.sim_alive(self.device))

    # -- publishing ------------------------------------------------------------------------
    def body(self, name: str) -> BodyPublisher:
        return BodyPublisher(self, name)

    def truth(self) -> TruthPublisher:
        return TruthPublisher(self)

    # -- reading ---------------------------------------------------------------------------
    def watch_body(self, name: str) -> Latest[BodyPose]:
        """The latest true pose of a body another agent owns."""
        latest = self._bodies.get(name)
        if latest is None:
            latest = self._bodies[name] = self.bus.latest(self.bus.keys.sim_body(name), BodyPose)
        return latest

    def body_matrix(self, name: str, max_age_s: float | None = None) -> NDArray[np.float64] | None:
        """T_world_<name> of this seed's cell, or None if unknown (or older than ``max_age_s``)."""
        latest = self.watch_body(name)
        message = latest.latest()
        if message is None or message.seed not in (None, self.seed):
            return None
        if max_age_s is not None and (latest.age_s() or 0.0) > max_age_s:
            return None
        return matrix_of(message.T_world_body)

    def watch_truth(self, device: DeviceId, model: type[S]) -> Latest[S]:
        """The latest truth of another agent; ``model`` is its kind's, e.g. `SimPlcTruth`."""
        if model is not SIM_STATE_MODELS[device.kind]:
            raise ValueError(f"the truth of {device} is a {SIM_STATE_MODELS[device.kind].__name__}")
        return self.bus.latest(self.bus.keys.sim_state(device), model)

    def current(self, latest: Latest[S], max_age_s: float | None = None) -> S | None:
        """The latest truth of this seed's cell from ``latest``, or None."""
        message = latest.latest()
        if message is None or message.seed != self.seed:
            return None
        if max_age_s is not None and (latest.age_s() or 0.0) > max_age_s:
            return None
        return message

    # -- sim commands ------------------------------------------------------------------------
    def serve(self, verb: str, handler: Callable[[Any, CommandContext], BaseModel]) -> None:
        """Serve a sim command of `cell.protocol.SIM_COMMANDS` on ``sim/cmd/<verb>``."""
        request, reply = SIM_COMMANDS[verb]

        def guarded(message: Any, context: CommandContext) -> BaseModel:
            try:
                return handler(message, context)
            except DriverError as exc:
                raise CommandError(exc.code, exc.reason) from None

        self.bus.serve(self.bus.keys.sim_cmd(verb), request, guarded, reply)

    def serve_reset(self, reset: Callable[[int], None]) -> None:
        """Answer ``reset``: rebuild the model from the new seed, then acknowledge."""

        def handler(request: SimReset, context: CommandContext) -> Ack:
            self.seed = request.seed  # from now on, truth of the old seed is ignored
            reset(request.seed)
            return Ack(detail=str(self.device))

        self.serve("reset", handler)

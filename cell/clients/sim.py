"""The simulation's operator: does by hand, in the simulated cell, what a person does in a real one.

A task's operator message ("mount the reflector on c2", "put the drill in the chuck")
is carried out by the sim agent that owns the body (``sim/cmd/<verb>``). This module and
`cell.simtruth` are the controller side's only users of ``sim/`` keys: it sends commands
and tells whether the cell is simulated; it never reads simulation truth.
"""

from __future__ import annotations

from cell.bus import Bus, CommandError, DeadlineError
from cell.clients.errors import DeviceDeadline, DeviceRefused
from cell.protocol import (
    SIM_COMMANDS,
    Ack,
    DeviceId,
    Message,
    MountReflector,
    MountTool,
    PlaceSmr,
    SimBeamBreak,
    SimReset,
    parse_key,
)

__all__ = ["SimOperator", "sim_agents", "simulated"]

OPERATOR = "sim/operator"


def sim_agents(bus: Bus, timeout_s: float = 2.0) -> frozenset[DeviceId]:
    """The simulated agents on the bus now (their ``sim/alive`` tokens)."""
    replies = bus.session.liveliness().get(bus.keys.sim_alive_all(), timeout=timeout_s)
    agents = set()
    for reply in replies:
        if reply.ok is not None:
            device = parse_key(str(reply.ok.key_expr)).device
            if device is not None:
                agents.add(device)
    return frozenset(agents)


def simulated(bus: Bus, timeout_s: float = 2.0) -> bool:
    """Whether the cell on this bus is simulated: a simulated agent answers."""
    return bool(sim_agents(bus, timeout_s))


class SimOperator:
    """Operator actions in the simulated cell; errors name the sim agent that refused."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus

    def agents(self) -> frozenset[DeviceId]:
        """The simulated agents on the bus now."""
        return sim_agents(self.bus)

    def _command(self, verb: str, request: Message, timeout_s: float) -> Ack:
        _, reply_model = SIM_COMMANDS[verb]
        try:
            reply = self.bus.query(self.bus.keys.sim_cmd(verb), request, reply_model, timeout_s)
        except CommandError as exc:
            raise DeviceRefused(exc.device or OPERATOR, exc.code, f"{verb}: {exc.reason}") from None
        except DeadlineError as exc:
            raise DeviceDeadline(OPERATOR, "deadline", str(exc)) from None
        assert isinstance(reply, Ack)
        return reply

    def mount_reflector(
        self, target: str, body: str | None, timeout_s: float = 5.0, index: int = 0
    ) -> None:
        """Move reflector ``target`` onto ``body`` (c1, c2, chuck, a module, the drill frame),
        its adapter in the Capto's orientation ``index``.

        The beam breaks while it is carried; wait for the tracker (`Tracker.wait_ok`).
        """
        request = MountReflector(target=target, body=body, index=index)
        self._command("mount_reflector", request, timeout_s)

    def place_smr(
        self,
        body: str | None,
        feature: str = "",
        u: float = 0.0,
        v: float = 0.0,
        hole: str | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        """Put the ball prism on ``feature`` of ``body`` at (u, v) (`cell.protocol.PlaceSmr`);
        None takes it away. The tracker keeps its lock while the ball is carried."""
        request = PlaceSmr(body=body, feature=feature, u=u, v=v, hole=hole)
        self._command("place_smr", request, timeout_s)

    def mount_tool(self, tool: str | None, timeout_s: float = 5.0) -> None:
        """Put the drill in the robot's (closed, empty) chuck, or take it out (None)."""
        self._command("mount_tool", MountTool(tool=tool), timeout_s)

    def break_beam(self, duration_s: float = 0.0, timeout_s: float = 5.0) -> None:
        """Someone walks through the tracker's beam for ``duration_s``."""
        self._command("break_beam", SimBeamBreak(duration_s=duration_s), timeout_s)

    def reset(self, seed: int, timeout_s: float = 30.0) -> list[str]:
        """Rebuild every simulated agent's model from ``seed`` (no process restarts).

        Returns the devices that reset; raises `DeviceDeadline` naming those that did not
        answer, `DeviceRefused` for one that refused.
        """
        expected = {str(device) for device in self.agents()}
        key = self.bus.keys.sim_cmd("reset")
        answers = self.bus.query_all(key, SimReset(seed=seed), Ack, timeout_s, len(expected))
        done: list[str] = []
        for answer in answers:
            if isinstance(answer, CommandError):
                device = answer.device or OPERATOR
                raise DeviceRefused(device, answer.code, f"reset: {answer.reason}")
            done.append(answer.detail)
        missing = sorted(expected - set(done))
        if missing:
            raise DeviceDeadline(
                OPERATOR,
                "deadline",
                f"reset to seed {seed}: no answer from {', '.join(missing)} within {timeout_s:g} s",
            )
        return sorted(done)

    def close(self) -> None:
        """Nothing to undeclare: every command is one query."""

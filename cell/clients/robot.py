"""The robot proxy: its reported state, motions that answer when they have finished."""

from __future__ import annotations

from cell.clients.base import DeviceClient
from cell.geometry import Pose
from cell.pose_model import PoseModel
from cell.protocol import (
    Ack,
    Empty,
    MotionResult,
    MoveRequest,
    PathRequest,
    RobotState,
    SetTool,
    SoftServo,
)

__all__ = ["Robot"]

Softness = tuple[float, float, float, float, float, float]
THESIS_SOFTNESS: Softness = (70.0, 100.0, 100.0, 100.0, 100.0, 100.0)
"""SoftAct per axis as the thesis's RAPID program sets it (app. A): axis 1 at 70 %."""


class Robot(DeviceClient[RobotState]):
    """An IRB4400 agent: ``state`` is the report R; ``move_l``/``move_j`` block until done."""

    kind = "robot"

    def state(self) -> RobotState:
        """The latest report; raises `DeviceStalled` if it is older than its limit."""
        return self._latest_state()

    def wait_state_after(self, t_or_seq: int | float, timeout_s: float = 2.0) -> RobotState:
        """A state published after a given point: a fresh report R.

        An ``int`` is a ``seq`` of this robot's stream (a later state, or one after the
        agent restarted); a ``float`` is a ``time.monotonic()`` instant of this process
        (a state that arrived after it).
        """
        if isinstance(t_or_seq, bool) or not isinstance(t_or_seq, int | float):
            raise TypeError(
                f"wait_state_after takes a seq (int) or a time (float), not {t_or_seq!r}"
            )
        if isinstance(t_or_seq, int):
            return self._wait_state(
                lambda s: s.wait_newer(t_or_seq, timeout_s),
                f"state after seq {t_or_seq}",
                timeout_s,
            )
        return self._wait_state(lambda s: s.wait_after(t_or_seq, timeout_s), "new state", timeout_s)

    def _move(
        self,
        verb: str,
        T_base_flange: Pose,
        speed_mps: float,
        zone_m: float | None,
        speed_rad_s: float | None,
        configuration: tuple[int, int, int, int] | None,
        timeout_s: float,
    ) -> MotionResult:
        if not isinstance(T_base_flange, Pose):
            raise TypeError(
                f"{verb} takes the target T_base_flange as a Pose, got {T_base_flange!r}"
            )
        request = MoveRequest(
            T_base_flange=PoseModel.from_pose(T_base_flange),
            speed_mps=speed_mps,
            speed_rad_s=speed_rad_s,
            zone_m=zone_m,
            configuration=configuration,
        )
        result = self._call(verb, request, timeout_s)
        assert isinstance(result, MotionResult)
        return result

    def move_l(
        self,
        T_base_flange: Pose,
        *,
        speed_mps: float,
        zone_m: float | None = None,
        speed_rad_s: float | None = None,
        configuration: tuple[int, int, int, int] | None = None,
        timeout_s: float = 60.0,
    ) -> MotionResult:
        """MoveL the flange to ``T_base_flange``; answers when the motion has finished.

        Raises `DeviceRefused` (code unreachable, joint_limit, busy, stopped, estop, fault,
        expired), `DeviceDeadline`, or `DeviceLost` / `DeviceStalled` if the robot vanishes
        or freezes on the way.
        """
        return self._move(
            "move_l", T_base_flange, speed_mps, zone_m, speed_rad_s, configuration, timeout_s
        )

    def move_j(
        self,
        T_base_flange: Pose,
        *,
        speed_mps: float,
        zone_m: float | None = None,
        configuration: tuple[int, int, int, int] | None = None,
        timeout_s: float = 60.0,
    ) -> MotionResult:
        """MoveJ (axes interpolated) to ``T_base_flange``; errors as `move_l`."""
        return self._move(
            "move_j", T_base_flange, speed_mps, zone_m, None, configuration, timeout_s
        )

    def move_path(
        self,
        targets: list[Pose],
        *,
        speed_mps: float,
        accel_mps2: float = 2.0,
        zone_m: float | None = None,
        timeout_s: float = 120.0,
    ) -> MotionResult:
        """MoveL through every target (T_base_flange) at ``speed_mps`` without stopping at
        them, from where the robot stands; answers when the path has ended. Errors as
        `move_l`."""
        if not all(isinstance(target, Pose) for target in targets):
            raise TypeError("move_path takes its targets T_base_flange as Poses")
        request = PathRequest(
            targets=[PoseModel.from_pose(target) for target in targets],
            speed_mps=speed_mps,
            accel_mps2=accel_mps2,
            zone_m=zone_m,
        )
        result = self._call("move_path", request, timeout_s)
        assert isinstance(result, MotionResult)
        return result

    def stop(self, timeout_s: float = 5.0) -> None:
        """Controlled stop on the path; a robot standing still is left alone."""
        self._call("stop", Empty(), timeout_s)

    def set_tool(
        self,
        name: str,
        T_flange_tool: Pose,
        mass_kg: float = 0.0,
        cog_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        timeout_s: float = 5.0,
    ) -> None:
        """The active tool (ABB tooldata: the frame and the load)."""
        request = SetTool(
            name=name,
            T_flange_tool=PoseModel.from_pose(T_flange_tool),
            mass_kg=mass_kg,
            cog_m=cog_m,
        )
        reply = self._call("set_tool", request, timeout_s)
        assert isinstance(reply, Ack)

    def soft_servo(
        self, active: bool, softness_percent: Softness = THESIS_SOFTNESS, timeout_s: float = 5.0
    ) -> None:
        """SoftAct / SoftDeact; returns once the servo has reached it (0.5 s, thesis app. A)."""
        self._call(
            "soft_servo", SoftServo(active=active, softness_percent=softness_percent), timeout_s
        )

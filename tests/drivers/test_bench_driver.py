"""`cell bench driver` measures the command path too: its MoveLs reach the robot."""

from __future__ import annotations

import pytest

from cell.bench import driver

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("protocol", ["rsi", "egm"])
def test_the_driver_bench_commands_moves_that_the_robot_accepts_and_times_them(
    protocol: str,
) -> None:
    """Without the PLC's reset heartbeat and the cell's lease the robot refuses every MoveL,
    and the bench would time the answers of a robot that never moves."""
    result = driver.run(protocol, duration_s=3.0, priority=0)
    assert result.commands > 0
    assert result.refused == []
    assert result.command_s.size > 0  # the first correction on the wire, for commands
    assert result.cycles > 600  # 3 s at 4 ms, less the start
    assert result.answer_s.size > 0.9 * result.cycles

"""Clamping a locked hexapod off its Capto, stiff and under soft servo (thesis app. A SoftAct).

`cell.bench.fidelity.clamping.clamp_locked_module`: the contact must settle where two
springs in series do (the robot's compliance measured by loading it, the module's wind-up
stiffness), and stay there; soft servo must make the robot, not the module, give way.
The robot–module contact is solved implicitly each tick (`ContactCoupling`); handed over
explicitly one tick late, as before, the soft-servo clamp diverged.
"""

from __future__ import annotations

import pytest
from fidelity_check import check

from cell.bench.fidelity import clamping as cx
from cell.bench.fidelity import table as fidelity

SEEDS = [0, 7]


@pytest.mark.parametrize("seed", SEEDS)
def test_clamping(seed: int) -> None:
    stiff = cx.clamp_locked_module(seed, soft=False)
    soft = cx.clamp_locked_module(seed, soft=True)
    check(fidelity.clamp_rows([stiff, soft]))
    print(f"\n{cx.describe(stiff)}\n{cx.describe(soft)}")
    # A stiff IRB4400 pushes the locked hexapod by a third of the offset, and in rotation
    # almost all of it (docs/controller.md); under soft servo the robot gives way.
    assert stiff.push_position_m > 0.3 * 0.5e-3
    assert stiff.push_rotation_rad > 0.9 * 1.9e-3
    assert soft.push_position_m < 0.1 * stiff.push_position_m
    assert soft.push_rotation_rad < 0.4 * stiff.push_rotation_rad
    assert soft.ripple_Nm < 1e-3

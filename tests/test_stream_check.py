"""`check_against_stream`: a measurement agrees with the tracker's own stream, or says why not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cell import protocol as p
from cell.clients.provenance import check_against_stream
from cell.pose_model import PoseModel

RATE_HZ = 100.0


def _stream(
    n: int, t0: float = 10.0, seed: int = 0, sigma_m: float = 20e-6
) -> list[p.TrackerSample]:
    rng = np.random.default_rng(seed)
    samples = []
    for i in range(n):
        position = np.array([1.0, 2.0, 3.0]) + rng.normal(0.0, sigma_m, 3)
        pose = PoseModel(position_m=tuple(float(v) for v in position))
        samples.append(
            p.TrackerSample(
                seq=100 + i,
                t_s=t0 + i / RATE_HZ,
                target="reflector",
                mode="6dof",
                status="ok",
                T_world_reflector=pose,
                sigma_position_m=sigma_m,
            )
        )
    return samples


def test_a_measurement_of_the_streams_samples_agrees_to_floating_point() -> None:
    stream = _stream(60)
    measurement = p.TrackerMeasurement.from_samples(stream[20:50])
    assert check_against_stream(measurement, stream, requested_after_t_s=stream[19].t_s) is None


def test_a_measurement_shifted_by_three_millimetres_is_refused() -> None:
    stream = _stream(60)
    honest = p.TrackerMeasurement.from_samples(stream[20:50])
    x, y, z = honest.T_world_reflector.position_m
    forged = honest.model_copy(
        update={"T_world_reflector": PoseModel(position_m=(x + 3.006e-3, y, z))}
    )
    why = check_against_stream(forged, stream, requested_after_t_s=stream[19].t_s)
    assert why is not None
    assert "3006.0 µm" in why


def test_a_subset_of_the_samples_on_the_stream_agrees_within_its_spread() -> None:
    stream = _stream(60)
    measurement = p.TrackerMeasurement.from_samples(stream[20:50])
    seen = [s for i, s in enumerate(stream) if i % 4 != 1]  # a quarter lost on the way
    assert check_against_stream(measurement, seen, requested_after_t_s=stream[19].t_s) is None
    few = stream[:21] + stream[45:]  # 5 of its 30 samples
    why = check_against_stream(measurement, few, requested_after_t_s=stream[19].t_s)
    assert why is not None
    assert "too few to check it" in why


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"t_first_s": 10.05, "t_last_s": 10.10}, "not later than the stream's newest sample"),
        ({"t_first_s": 10.30, "t_last_s": 11.50}, "beyond the stream's newest sample"),
        ({"n": 10}, "it says it averaged 10"),
        ({"n": 200}, "too few to check it"),
    ],
)
def test_windows_and_counts_the_stream_does_not_show_are_refused(
    change: dict[str, object], message: str
) -> None:
    stream = _stream(60)
    measurement = p.TrackerMeasurement.from_samples(stream[20:50]).model_copy(update=change)
    why = check_against_stream(measurement, stream, requested_after_t_s=stream[19].t_s)
    assert why is not None
    assert message in why


def test_a_second_publisher_on_the_stream_is_seen_by_its_sequence_numbers() -> None:
    stream = _stream(60)
    measurement = p.TrackerMeasurement.from_samples(stream[20:50])
    forged = stream[30].model_copy(update={"T_world_reflector": PoseModel(position_m=(1, 2, 4))})
    mixed = [*stream[:31], forged, *stream[31:]]
    why = check_against_stream(measurement, mixed, requested_after_t_s=stream[19].t_s)
    assert why is not None
    assert "appears twice" in why


def test_a_rotation_off_by_a_milliradian_is_refused() -> None:
    stream = _stream(60)
    honest = p.TrackerMeasurement.from_samples(stream[20:50])
    pose = honest.pose()
    turned = Rotation.from_rotvec([1e-3, 0.0, 0.0]) * pose.rotation
    quat = tuple(float(v) for v in turned.as_quat(scalar_first=True))
    forged = honest.model_copy(
        update={
            "T_world_reflector": PoseModel(
                position_m=honest.T_world_reflector.position_m, quat_wxyz=quat
            )
        }
    )
    why = check_against_stream(forged, stream, requested_after_t_s=stream[19].t_s)
    assert why is not None
    assert "0.001 rad" in why


def test_a_claimed_spread_does_not_widen_what_is_accepted() -> None:
    stream = _stream(60)
    honest = p.TrackerMeasurement.from_samples(stream[20:50])
    x, y, z = honest.T_world_reflector.position_m
    forged = honest.model_copy(
        update={
            "T_world_reflector": PoseModel(position_m=(x + 1e-3, y, z)),
            "std_position_m": 1.0,
            "n": 60,  # as if the stream had missed half of them
        }
    )
    why = check_against_stream(forged, stream, requested_after_t_s=stream[19].t_s)
    assert why is not None
    assert "1000." in why


def test_two_samples_of_three_seen_are_judged_by_the_trackers_own_sigma() -> None:
    stream = _stream(60)
    measurement = p.TrackerMeasurement.from_samples(stream[20:23])
    seen = [s for s in stream if s.seq != stream[21].seq]
    assert check_against_stream(measurement, seen, requested_after_t_s=stream[19].t_s) is None

"""Payload-aware compensation models: ridge, DDPG, their region, their files, the journal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cell.compensation import CompensationLoop
from cell.geometry import Pose
from cell.learning.ddpg import MLP, DDPGConfig, train_ddpg
from cell.learning.journal import PAYLOAD_KEY, samples_from_journal
from cell.learning.model import CompensationModel, ModelFileError, OutOfTrainingRange
from cell.learning.path import circumscribed_polygon
from cell.learning.ridge import fit_ridge
from cell.learning.samples import Region, Samples
from cell.store import Store

CENTER = np.array([0.5, 0.0, 0.35])
ON_CIRCLE = CENTER + np.array([0.05, 0.0, 0.0])
PAYLOADS = (1.177, 2.197, 3.201, 4.197)


def _error(x: np.ndarray, eta: np.ndarray | float) -> np.ndarray:
    """A smooth geometric error plus a payload sag linear in the mass (as the KR6's)."""
    x = np.atleast_2d(x)
    eta = np.broadcast_to(eta, (len(x),))[:, None]
    d = x - CENTER
    geometric = np.array([1.2e-3, -0.7e-3, 0.4e-3]) + d @ np.array(
        [[0.01, 0.002, 0.0], [-0.003, 0.008, 0.001], [0.0, 0.002, 0.004]]
    )
    sag = eta * np.array([0.01e-3, 0.0, -0.065e-3]) * (1.0 + 2.0 * d[:, :1])
    return geometric + sag


def _samples(rng: np.random.Generator, n: int = 400) -> Samples:
    vertices = circumscribed_polygon(CENTER, 0.05)
    positions = vertices[rng.integers(0, len(vertices), n)] + rng.normal(0, 1e-3, (n, 3))
    payloads = rng.choice(PAYLOADS, n)
    errors = _error(positions, payloads) + rng.normal(0, 5e-6, (n, 3))
    return Samples(positions, payloads, errors, "synthetic")


def test_ridge_learns_the_payload_dependent_error_to_the_noise() -> None:
    rng = np.random.default_rng(0)
    training, validation = _samples(rng).split(0.2, rng)
    ridge, stats = fit_ridge(training, validation)
    assert stats["mean_m"] < 15e-6  # the noise is 5 µm per coordinate: ≈ 8 µm in norm
    test = circumscribed_polygon(CENTER, 0.05)
    for eta in (1.177, 2.5, 4.197):  # 2.5 kg lies between trained payloads
        np.testing.assert_allclose(ridge.predict(test, eta), _error(test, eta), atol=10e-6)


def test_a_model_corrects_so_that_the_point_lands_on_the_target() -> None:
    rng = np.random.default_rng(1)
    samples = _samples(rng)
    training, validation = samples.split(0.2, rng)
    ridge, stats = fit_ridge(training, validation)
    model = CompensationModel("ridge", ridge, Region.of(samples), {"source": "synthetic"}, stats)
    targets = circumscribed_polygon(CENTER, 0.05)
    delta = model.correction(targets, 3.201)
    landed = targets + delta + _error(targets + delta, 3.201)
    assert np.abs(landed - targets).max() < 10e-6


def test_an_out_of_range_payload_or_position_is_refused_by_name() -> None:
    rng = np.random.default_rng(2)
    samples = _samples(rng)
    ridge, stats = fit_ridge(*samples.split(0.2, rng))
    model = CompensationModel("ridge", ridge, Region.of(samples), {}, stats, name="kr6-ridge")
    with pytest.raises(OutOfTrainingRange, match=r"kr6-ridge was trained for payloads of 1\.177"):
        model.correction(ON_CIRCLE, 6.0)
    with pytest.raises(OutOfTrainingRange, match=r"6\.000 kg is outside"):
        model.correction(ON_CIRCLE, 6.0)
    # The circle's centre is 50 mm from every trained position: not trained there.
    with pytest.raises(OutOfTrainingRange, match=r"not trained near \[500\.0, 0\.0, 350\.0\] mm"):
        model.correction(CENTER, 2.0)
    model.correction(ON_CIRCLE, 4.25)  # within the margin of 0.1 kg


def test_a_model_file_keeps_what_it_learnt_and_where(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    samples = _samples(rng)
    ridge, stats = fit_ridge(*samples.split(0.2, rng))
    model = CompensationModel(
        "ridge", ridge, Region.of(samples), {"source": samples.source, "samples": 400}, stats
    )
    loaded = CompensationModel.load(model.save(tmp_path / "m.json"))
    assert loaded.training == {"source": "synthetic", "samples": 400}
    assert loaded.validation == pytest.approx(stats)
    x = circumscribed_polygon(CENTER, 0.05)[:5]
    np.testing.assert_allclose(loaded.correction(x, 2.0), model.correction(x, 2.0), atol=1e-9)
    (tmp_path / "old.json").write_text('{"schema": "cell.learning/0"}')
    with pytest.raises(ModelFileError, match=r"old\.json: schema 'cell\.learning/0' is not"):
        CompensationModel.load(tmp_path / "old.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ModelFileError, match=r"broken\.json: not a readable model file"):
        CompensationModel.load(tmp_path / "broken.json")


def test_the_networks_gradients_are_those_of_finite_differences() -> None:
    rng = np.random.default_rng(4)
    net = MLP([4, 8, 8, 3], rng, tanh_output=True)
    for p in net.params:  # larger weights than DDPG's initialisation, to test every layer
        p[...] = rng.normal(0, 0.5, p.shape)
    x = rng.normal(size=(5, 4))
    w = rng.normal(size=(5, 3))

    def loss() -> float:
        return float((net(x) * w).sum())

    _, cache = net.forward(x)
    grads, grad_x = net.backward(cache, w)
    h = 1e-6
    for p, g in zip(net.params, grads, strict=True):
        flat, gflat = p.reshape(-1), g.reshape(-1)
        for i in range(0, flat.size, max(1, flat.size // 7)):
            keep = flat[i]
            flat[i] = keep + h
            up = loss()
            flat[i] = keep - h
            down = loss()
            flat[i] = keep
            assert gflat[i] == pytest.approx((up - down) / (2 * h), rel=1e-4, abs=1e-8)
    x0 = x[0, 1]
    x[0, 1] = x0 + h
    up = loss()
    x[0, 1] = x0 - h
    down = loss()
    x[0, 1] = x0
    assert grad_x[0, 1] == pytest.approx((up - down) / (2 * h), rel=1e-4)


class _Path:
    """A path environment over the synthetic error: the point lands at c + e(c)."""

    def __init__(self, seed: int) -> None:
        self.vertices = circumscribed_polygon(CENTER, 0.05)[::3]
        self.rng = np.random.default_rng(seed)

    def begin(self, episode: int) -> np.ndarray:
        self.eta = PAYLOADS[(episode // 2) % len(PAYLOADS)]
        return np.c_[self.vertices, np.full(len(self.vertices), self.eta)]

    def act(self, step: int, action_m: np.ndarray) -> np.ndarray:
        command = self.vertices[step] + action_m
        return command + _error(command, self.eta)[0] + self.rng.normal(0, 5e-6, 3)


def test_ddpg_training_is_seeded_and_reproducible() -> None:
    config = DDPGConfig(hidden=16, batch=32, updates_per_step=1)
    a, history_a = train_ddpg(_Path(0), 3, (1.177, 4.197), seed=5, config=config)
    b, history_b = train_ddpg(_Path(0), 3, (1.177, 4.197), seed=5, config=config)
    c, _ = train_ddpg(_Path(0), 3, (1.177, 4.197), seed=6, config=config)
    for p, q in zip(a.params, b.params, strict=True):
        np.testing.assert_array_equal(p, q)
    assert history_a.mean_error_m == history_b.mean_error_m
    assert not np.array_equal(a.params[0], c.params[0])
    assert history_a.sigma is not None  # Σ of eq. 8, from the warm-up episode


def test_ddpg_learns_to_compensate() -> None:
    """In 14 short episodes (a few seconds) the actor halves a 1.5 mm error at every payload;
    `cell bench payload` measures how far it gets in the seed's 40."""
    env = _Path(1)
    policy, history = train_ddpg(env, 14, (1.177, 4.197), seed=0)
    assert history.mean_error_m[0] > 1e-3
    x = env.vertices
    for eta in PAYLOADS:
        command = x + policy.action(x, eta)
        residual = np.linalg.norm(command + _error(command, eta) - x, axis=1)
        assert residual.mean() < 0.5 * history.mean_error_m[0]


def test_samples_come_from_the_journal_with_the_declared_payload(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    with Store.open(tmp_path) as store:
        run = store.start_run("t.xml", "0" * 64, cell_id="lab", simulation=True, task_count=3)
        expected = []
        for task, payload in enumerate((1.2, 3.2, None)):
            store.start_task(run, task, type="adjust")
            B = Pose.from_quat((ON_CIRCLE).tolist(), [1, 0, 0, 0])
            loop = CompensationLoop(B)
            for _ in range(2):
                R = B.position + rng.normal(0, 1e-3, 3)
                L = R + _error(R, payload or 0.0)[0]
                measured = Pose.from_quat(L.tolist(), [1, 0, 0, 0])
                reported = Pose.from_quat(R.tolist(), [1, 0, 0, 0])
                store.record_iteration(
                    run, task, loop.update(measured, reported, 0.0), measured=measured,
                    reported=reported,
                )  # fmt: skip
                if payload is not None:
                    expected.append((R, payload, L - R))
                if loop.iterations[-1].steer is None:
                    break
            result = {} if payload is None else {PAYLOAD_KEY: payload}
            store.finish_task(run, task, "completed", result=result)
        samples = samples_from_journal(store)
    assert len(samples) == len(expected)
    np.testing.assert_allclose(samples.positions_m, [e[0] for e in expected], atol=1e-9)
    np.testing.assert_allclose(samples.payloads_kg, [e[1] for e in expected])
    np.testing.assert_allclose(samples.errors_m, [e[2] for e in expected], atol=1e-9)
    assert "without L, R or a declared payload skipped" in samples.source

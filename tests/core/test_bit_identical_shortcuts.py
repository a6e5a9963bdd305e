"""The servo loop's shortcuts give exactly, to the last bit, what the plain code gives."""

import numpy as np
import pytest

from _linear_cases import start
from eyefuse.core.estimators import KalmanFilter
from eyefuse.core.estimators.base import Frame
from eyefuse.core.fusion import NormalMatrix, normal_equations
from eyefuse.core.lastaxis import all_last, any_last, max_last, min_last, norm_last
from eyefuse.core.linalg3 import inv3
from eyefuse.servo.result import LogRecorder


@pytest.mark.parametrize("shape", [(1000, 2), (1000, 3), (7, 3, 2), (3, 500, 3), (1, 3)])
def test_last_axis_reductions_equal_numpy_bit_for_bit(rng, shape):
    x = rng.normal(size=shape) * 10.0 ** rng.uniform(-3, 3, size=shape)
    x.flat[::17] = np.nan
    b = rng.uniform(size=shape) < 0.5
    assert np.array_equal(norm_last(x), np.linalg.norm(x, axis=-1), equal_nan=True)
    assert np.array_equal(min_last(x), np.min(x, axis=-1), equal_nan=True)
    assert np.array_equal(max_last(x), np.max(x, axis=-1), equal_nan=True)
    assert np.array_equal(all_last(b), np.all(b, axis=-1))
    assert np.array_equal(any_last(b), np.any(b, axis=-1))


def test_inverse_keeps_the_memory_layout_of_its_input(rng):
    A = rng.normal(size=(50, 3, 3))
    for X in (A, np.swapaxes(A, 1, 2)):
        assert inv3(X).strides == (np.swapaxes(np.empty_like(X), 1, 2) / 1.0).strides


def test_normal_matrix_equals_normal_equations_as_weights_change(rng):
    B, J = 300, 3
    H = rng.normal(size=(B, 2 * J, 3)) * 200
    weights = np.ones((B, J))
    normal = NormalMatrix()
    normal.new_jacobian(H)
    for k in range(6):
        if k % 2:
            weights = weights.copy()
            weights[rng.uniform(size=(B, J)) < 0.1] = rng.uniform()
        if k == 4:
            H += 1.0  # a new H, edited in place: told explicitly, not found by identity
            normal.new_jacobian(H)
        z = rng.normal(size=(B, 2 * J)) * 30
        A, b, changed = normal(z, weights)
        assert changed.all() if k in (0, 4) else not changed.all()
        A_ref, b_ref = normal_equations(H, z, weights)
        assert np.array_equal(A, A_ref) and np.array_equal(b, b_ref)


def _kalman_run(rng, B, J, steps, full):
    H = rng.normal(size=(B, 2 * J, 3)) * 200
    D = np.eye(3) * 50.0
    kf = KalmanFilter()
    start(kf, H, D)
    weights = np.ones((B, J))
    out = []
    for k in range(steps):
        if k == steps // 2:
            weights = weights.copy()
            weights[: B // 4, 0] = 0.0  # a camera lost in some runs: their A changes
        if full:
            kf._A = None  # forget the settled runs: every P updated in full
        frame = Frame(rng.normal(size=(B, 2 * J)) * 5, None, None, weights, np.zeros((B, 3)))  # type: ignore[arg-type]
        e = kf.update(frame)
        out.append((e.xi.copy(), e.error_mm.copy(), e.covariance_mm2.copy(), kf.P.copy()))
    return out


def test_kalman_filter_settled_runs_match_full_updates():
    fast = _kalman_run(np.random.default_rng(3), 200, 2, 80, full=False)
    full = _kalman_run(np.random.default_rng(3), 200, 2, 80, full=True)
    for a, b in zip(fast, full, strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


def test_log_recorder_equals_stacking_rows_also_past_its_capacity(rng):
    rows = [
        {"z": rng.normal(size=(4, 6)), "active": rng.uniform(size=4) < 0.5,
         "camera_state": rng.integers(0, 3, size=(4, 3)).astype(np.int8)}
        for _ in range(7)
    ]  # fmt: skip
    recorder = LogRecorder(capacity=2)
    stacked = {name: np.stack([r[name] for r in rows]) for name in rows[0]}
    for r in rows:
        recorder.add(**r)
    for name, a in recorder._arrays.items():
        got = a[: recorder.rows]
        assert got.dtype == stacked[name].dtype and np.array_equal(got, stacked[name])

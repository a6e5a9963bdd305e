import numpy as np

import eyefuse
from eyefuse.core.fusion import stack_H
from eyefuse.core.h_quality import Remedy, judge_h
from eyefuse.sim import pair_apart


def _H(cameras, D, rng, sigma, runs=200):
    """H of test moves D (columns) from the origin, each entry with frame-difference noise."""
    F = np.stack([c.affine_at(np.zeros(3)) @ D for c in cameras])  # (J, 2, 3)
    F = np.broadcast_to(F, (runs, *F.shape)) + rng.normal(0, sigma * np.sqrt(2), (runs, *F.shape))
    return stack_H(F)


def test_orthogonal_cameras_are_determined_and_one_optical_axis_is_not() -> None:
    rng = np.random.default_rng(3)
    D = 50.0 * np.eye(3)
    sigma = np.full((200, 2), 1.0)
    good = judge_h(_H(pair_apart(90.0), D, rng, 1.0), np.ones((200, 2)), sigma, 1.0, D)
    same = judge_h(_H(pair_apart(0.0), D, rng, 1.0), np.ones((200, 2)), sigma, 1.0, D)
    assert good.determined.mean() > 0.99
    assert same.determined.mean() < 0.02
    assert "longer or repeated test moves" in same.describe(int(np.argmin(same.determined)))


def test_longer_test_moves_lower_epsilon_in_proportion() -> None:
    rng = np.random.default_rng(4)
    sigma = np.full((200, 2), 2.0)
    eps = [
        np.median(judge_h(_H(pair_apart(30.0), L * np.eye(3), rng, 2.0), np.ones((200, 2)), sigma,
                          1.0, L * np.eye(3)).epsilon)
        for L in (50.0, 200.0)
    ]  # fmt: skip
    assert 3.0 < eps[0] / eps[1] < 5.0


def test_a_noise_free_rig_is_determined_and_a_dropped_camera_leaves_too_few_rows() -> None:
    rng = np.random.default_rng(5)
    D = 50.0 * np.eye(3)
    H = _H(eyefuse.paper_cameras(2), D, rng, 0.0, runs=3)
    q = judge_h(H, np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]), np.zeros((3, 2)), 1.0, D)
    assert q.remedy.tolist() == [Remedy.NONE, Remedy.CAMERAS, Remedy.CAMERAS]
    assert np.isinf(q.worst_mm[1:]).all()


def test_garbage_in_h_is_a_judgement_not_an_exception() -> None:
    H = np.full((2, 4, 3), np.nan)
    H[1] = 1e300
    q = judge_h(H, np.ones((2, 2)), np.ones((2, 2)), 1.0, 50.0 * np.eye(3))
    assert not q.determined.any()

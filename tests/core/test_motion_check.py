import numpy as np

from eyefuse.core.motion_check import judge_motion


def test_exact_motion_passes_and_every_kind_of_wrong_motion_is_caught() -> None:
    commanded = np.array([[10.0, -5.0, 2.0]] * 6)
    reported = commanded.copy()
    reported[1] = 0.0  # stalled
    reported[2] *= 0.5  # half the distance
    reported[3, 0] *= -1  # x flipped
    reported[4, [0, 1]] = commanded[4, [1, 0]]  # x and y swapped
    reported[5, 2] = np.nan  # a broken report
    v = judge_motion(commanded, reported, np.ones(6, dtype=bool), repeatability_mm=0.05)
    assert v.failed.tolist() == [False, True, True, True, True, True]
    assert v.stalled.tolist() == [False, True, False, False, False, False]
    assert "along x it moved -10 mm of 10 mm" in v.describe(3)
    assert "did not move:" in v.describe(1)


def test_within_twice_the_repeatability_is_agreement() -> None:
    commanded = np.array([[10.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    reported = commanded + np.array([[0.09, -0.09, 0.0], [0.11, 0.0, 0.0]])
    v = judge_motion(commanded, reported, np.ones(2, dtype=bool), repeatability_mm=0.05)
    assert v.failed.tolist() == [False, True]


def test_runs_not_sent_a_move_are_not_judged() -> None:
    v = judge_motion(np.zeros((2, 3)), np.ones((2, 3)), np.array([False, True]), 0.0)
    assert v.failed.tolist() == [False, True]


def test_a_move_just_longer_than_the_tolerance_made_as_commanded_is_not_stalled() -> None:
    commanded = np.array([[-0.174, 0.076, -0.063], [0.0, 0.0, 0.21]])
    reported = commanded + np.array([[0.00026, 0.0, 0.0], [0.0, 0.0, -0.21]])
    v = judge_motion(commanded, reported, np.ones(2, dtype=bool), repeatability_mm=0.1)
    assert np.linalg.norm(commanded[0]) > 0.2 >= np.linalg.norm(reported[0])
    assert v.failed.tolist() == [False, True] and v.stalled.tolist() == [False, True]

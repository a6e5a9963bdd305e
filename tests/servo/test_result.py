"""A `ServoResult` speaks for itself: statuses by name and count, iterations, the estimate."""

import numpy as np

import eyefuse


def _result(runs=40, seed=1):
    rng = np.random.default_rng(seed)
    world = eyefuse.SimWorld(
        eyefuse.paper_cameras(3), eyefuse.sample_scenario(runs, rng), np.sqrt(5), rng
    )
    config = eyefuse.ServoConfig(gain=0.3, termination=eyefuse.Termination.parse("5p|5mm"))
    return eyefuse.servo(world, eyefuse.make_estimator("paper-kf"), config)


def test_the_summary_names_every_status_with_its_count():
    result = _result()
    text = str(result)
    counts = result.status_counts()
    assert sum(counts.values()) == 40
    for status, n in counts.items():
        assert f"{status.name} {n}" in text
    assert text.splitlines()[0] == "ServoResult: 40 runs, 3 cameras"
    assert f"mean {result.iterations.mean():.1f}, max {result.iterations.max()}" in text
    assert f"median {np.nanmedian(result.estimated_residual_mm()):.2f} mm" in text
    assert "\n" not in repr(result) and "array" not in repr(result)


def test_the_estimated_residual_is_the_last_active_rows_estimate_less_its_move():
    result = _result(runs=5)
    log = result.log
    for b in range(5):
        k = np.flatnonzero(log.active[:, b])[-1]
        expected = np.linalg.norm(log.error_mm[k, b] + log.move_mm[k, b])
        assert result.estimated_residual_mm()[b] == expected


def test_statuses_print_as_names():
    result = _result(runs=3)
    assert str(result.statuses()[0]) in {s.name for s in eyefuse.Status}

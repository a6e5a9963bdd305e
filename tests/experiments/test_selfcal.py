"""`reproduce selfcal`: its cells span the issue's range, a block gives what the tally
needs, and the report is written (JSON, CSV, figure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eyefuse.experiments import EXPERIMENTS, load_all
from eyefuse.experiments.beyond import selfcal as sc
from eyefuse.experiments.common import Options


def test_the_cells_span_the_issue() -> None:
    distances = {c.distance_mm for c in sc.CELLS}
    assert min(distances) == 500.0 and max(distances) == 3000.0
    assert {c.cameras for c in sc.CELLS} == {2, 3, 6}
    assert len({c.baseline_deg for c in sc.CELLS}) >= 2
    assert len({c.noise_px for c in sc.CELLS}) >= 3


def test_arc_cameras_look_at_the_scene() -> None:
    cams = sc.arc_cameras(3, 1000.0, 90.0)
    for cam in cams:
        assert np.isclose(np.linalg.norm(cam.centre_mm), 1000.0)
        _, seen = cam.project(np.zeros((1, 3)))
        assert seen.all()
        assert np.allclose(cam.project(np.zeros(3))[0], cam.principal_px)


def test_a_block_and_its_row() -> None:
    cell = sc.Cell(500.0, 90.0, 2, 2.0)
    block = sc.run_block(cell, range(3), seed=4, methods=("km-rls", "calibrated", "selfcal"))
    for m in ("km-rls", "calibrated", "selfcal"):
        assert block["residual"][m].shape == (sc.MOVES + 1, 3)
    tally = sc._Tally(3, ("km-rls", "calibrated", "selfcal"))
    tally.add(block)
    row = tally.row(cell)
    assert row["runs"] == 3
    assert set(row["done"]) >= {"within_1_1", "not_worse_than_affine", "best_affine"}
    assert row["methods"]["selfcal"]["d_mean"]["50"] == pytest.approx(
        block["residual"]["selfcal"][50].mean()
    )
    assert 0.0 <= row["selfcal_pinhole_at_end"] <= 1.0
    best = row["done"]["best_affine"]
    paired = block["residual"]["selfcal"][50] - block["residual"][best][50]
    assert row["done"]["paired_minus_best_affine_mm"] == pytest.approx(paired.mean())
    # the unknown cameras' bound, per run, for the same frames: never below CRB_cal
    for n in sc.CHECKPOINTS:
        assert np.all(block["self"][n] >= block["calibrated"][n] * (1 - 1e-9))
    assert row["done"]["attainable"] == (
        row["bounds"]["self"]["50"] <= 1.1 * row["bounds"]["calibrated"]["50"]
    )


def test_the_bounds_are_for_the_frames_selfcal_is_given() -> None:
    """More tool-only frames lower both bounds (the calibrated one by about 5 % after 10
    frames here); the nominal test-move poses given explicitly are the default (`compare`'s
    bounds), and the poses the servo hands over are the test moves' four and the tour's
    six, the last where the first frame is taken."""
    from eyefuse.bounds import nominal_offsets
    from eyefuse.experiments.beyond.compare import TruePositions, _bounds
    from eyefuse.experiments.paper.settings import REPRODUCED
    from eyefuse.methods import make_estimator
    from eyefuse.servo import servo
    from eyefuse.sim import SimWorld, sample_scenario

    cameras = sc.arc_cameras(2, 1000.0, 30.0)
    rng = np.random.default_rng(3)
    scenario = sample_scenario(5, rng, sc.travel_mm(1000.0), 50.0)
    after = scenario.start + 50.0 - scenario.target  # after +50 mm along x, y and z
    tests, _ = nominal_offsets(after, 50.0 * np.eye(3), REPRODUCED.gain, sc.MOVES)
    args = (cameras, scenario.start, scenario.target, 2.0, REPRODUCED, (10, 50))
    plain, explicit = _bounds(*args), _bounds(*args, tool_only_mm=tests)
    more = _bounds(*args, tool_only_mm=np.concatenate([tests, tests + 40.0], axis=1))
    for k in (0, 1):
        for n in (10, 50):
            np.testing.assert_array_equal(plain[k][n], explicit[k][n])
            assert np.all(more[k][n] <= plain[k][n])
    assert np.all(more[1][10] < 0.99 * plain[1][10])

    world = SimWorld(cameras, scenario, 0.0, rng)
    recorder = TruePositions(make_estimator("calibrated", cameras=cameras), world)
    servo(world, recorder, sc._config("calibrated"))
    assert len(recorder.poses) == 10
    np.testing.assert_allclose(recorder.poses[0] - scenario.target, tests[:, 0], atol=1e-9)
    np.testing.assert_allclose(recorder.poses[-1], recorder.positions[0], atol=1e-9)


def test_registered_and_writes_its_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    load_all()
    assert "selfcal" in EXPERIMENTS and EXPERIMENTS["selfcal"].default_runs == 1000
    monkeypatch.setattr(sc, "CELLS", (sc.Cell(500.0, 90.0, 2, 2.0),))
    monkeypatch.setattr(sc, "METHODS", ("km-rls", "calibrated", "selfcal"))
    report = sc.selfcal(Options(runs=2, out=tmp_path, progress=False))
    names = {p.name for p in report.files}
    assert names == {"selfcal.json", "selfcal.csv", "selfcal.png"}
    assert report.data["done"]["cells"] == 1

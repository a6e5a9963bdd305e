"""`eyefuse reproduce orientation`: one small block, and the done check."""

import math

import numpy as np

from eyefuse.experiments.beyond.orientation import done_check
from eyefuse.experiments.beyond.orientation_runs import MOVES, AngleTally, run_block


def test_a_block_gives_angles_statuses_and_a_bound():
    block = run_block(2, math.sqrt(5), 20.0, range(0, 6), 1, (1, 0), ("paper-ls", "km-rls"))
    for name in ("paper-ls", "km-rls"):
        a = block.angle_deg[name]
        assert a.shape == (MOVES + 1, 6) and np.all(np.isfinite(a))
        assert np.all(a[-1] < a[0])  # every run turned towards the target
    # the same poses and noise for both methods: the same error before the first turn
    np.testing.assert_array_equal(block.angle_deg["paper-ls"][0], block.angle_deg["km-rls"][0])
    for kind in ("calibrated", "affine"):
        bound = block.bound_deg[kind]
        assert 0 < bound[50].mean() < bound[20].mean() < bound[10].mean() < 5.0
    # the affine model has the contrast Jacobians as unknowns too: never less, per run
    for n in (10, 20, 50):
        assert np.all(block.bound_deg["affine"][n] >= block.bound_deg["calibrated"][n])
    tally = AngleTally(6, ("paper-ls", "km-rls"))
    tally.add(block)
    rows = tally.rows({"cameras": 2, "noise_px": math.sqrt(5), "test_move_deg": 20.0})
    assert {r["method"] for r in rows} == {"paper-ls", "km-rls"}
    assert all(r["over_bound_50"] > 0.5 for r in rows)  # nobody far below the bound
    assert all(r["over_affine_50"] < r["over_bound_50"] for r in rows)


def test_done_check_reads_the_paper_cell_and_the_faults():
    def row(J, method, d50, b50, a50):
        return {"cameras": J, "noise_px": math.sqrt(5), "test_move_deg": 20.0, "method": method,
                "angle_mean_deg": {"50": d50}, "bound_deg": {"50": b50},
                "over_bound_50": d50 / b50, "affine_bound_deg": {"50": a50},
                "over_affine_50": d50 / a50}  # fmt: skip

    grid = [row(2, "a", 0.6, 0.5, 0.52), row(2, "b", 0.55, 0.5, 0.52), row(3, "a", 0.5, 0.4, 0.43)]
    faults = [{"mode": "none", "method": "a", "diverged": 3},
              {"mode": "noisy", "method": "a", "diverged": 0}]  # fmt: skip
    done = done_check(grid, faults)
    assert done["J2"]["best"] == "b" and done["J2"]["within_1_2"]
    assert not done["J3"]["within_1_2"]  # 1.25
    assert done["J3"]["within_1_2_affine"]  # 1.16: each bound reported on its own
    assert done["zero_divergences"] and "none/a" not in done["fault_divergences"]

"""The fuzz suite: adversarial worlds drive the real servo; the invariants hold every step.

CI runs the `ci` profile (200 cases x 50 runs = 10^4 adversarial runs, seconds); set
EYEFUSE_FUZZ=long for the long profile (20 000 cases x 50 runs = 10^6 runs).
"""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import eyefuse
from eyefuse.sim import faults as cam
from eyefuse.sim import robot_faults as arm

from .adversarial import FALSE_CLAIM_MM, Case, Frozen, HugePixels, NaNBurst, RandomValidity, build

RUNS = 50
LONG = os.environ.get("EYEFUSE_FUZZ") == "long"
settings.register_profile(
    "fuzz", max_examples=20_000 if LONG else 200, deadline=None, derandomize=not LONG,
    suppress_health_check=[HealthCheck.too_slow],
)  # fmt: skip

after = st.integers(0, 8)
robot_faults = st.one_of(
    st.none(),
    st.builds(arm.Stalled, after=after),
    st.builds(arm.Scaled, st.sampled_from([0.0, 0.1, 0.5, 0.9, 1.1, 2.0, 10.0, -1.0]), after=after),
    st.builds(arm.AxisFlipped, st.integers(0, 2), after=after),
    st.builds(arm.AxesSwapped, st.just(0), st.integers(1, 2), after=after),
    st.builds(arm.Rotated, st.tuples(*[st.floats(-30, 30)] * 3), after=after),
    st.builds(arm.LostSteps, st.floats(0.05, 1.0), after=after),
)
camera_faults = st.one_of(
    st.sampled_from(list(cam.FAULTS.values())),
    st.builds(NaNBurst, st.integers(0, 20), st.integers(1, 10)),
    st.builds(HugePixels, st.floats(0.01, 0.5), st.sampled_from([1e5, 65535.0, -1.0, 9e5])),
    st.builds(RandomValidity, st.floats(0.0, 1.0)),
    st.builds(Frozen, st.integers(0, 30)),
)


@st.composite
def cases(draw: st.DrawFn) -> Case:
    J = draw(st.sampled_from([2, 3, 4, 6]))
    broken = draw(st.lists(st.integers(0, J - 1), max_size=J - 1, unique=True))
    swap = None
    if draw(st.booleans()) and J >= 2:
        swap = (0, 1, draw(st.integers(0, 30)))
    return Case(
        seed=draw(st.integers(0, 2**31 - 1)),
        n_cameras=J,
        noise_px=draw(st.sampled_from([0.0, 0.5, 1.0, 2.0])),
        random_placement=J > 3 or draw(st.booleans()),
        robot_fault=draw(robot_faults),
        camera_faults=tuple((j, draw(camera_faults)) for j in broken),
        swap=swap,
    )


@settings(settings.get_profile("fuzz"))
@given(case=cases())
def test_no_invariant_breaks_in_an_adversarial_world(case: Case) -> None:
    sim, world, limits = build(case, RUNS)
    config = eyefuse.ServoConfig(safety=limits)
    try:
        result = eyefuse.servo(world, eyefuse.KalmanFilter(), config)
    except eyefuse.RankDeficientError:
        return  # refused before any correction move, with a message: allowed
    converged = np.isin(result.status, [s for s in eyefuse.Status if s.converged])
    residual = sim.residual_mm()
    assert not np.any(converged & (residual > FALSE_CLAIM_MM)), (
        f"{int(np.sum(converged & (residual > FALSE_CLAIM_MM)))} runs claim convergence "
        f"up to {residual[converged].max():.0f} mm away"
    )
    assert not np.any(converged & world.betrayed), "converged although the arm disagreed"

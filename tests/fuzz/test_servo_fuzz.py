"""The fuzz suite: adversarial worlds drive the real servo; the invariants hold every move.

Each hypothesis example is one adversarial rig (`adversarial.Case`: 2-6 cameras, paper or
random placement, σ 0-2 px, a misbehaving arm, failing cameras, swapped cables) of
`RUNS` batched runs, driven by `eyefuse.servo` through `adversarial.Watchdog`, which
checks every commanded move (finite, within `max_step_mm`, the reported position plus
the move inside the box, no move of a run whose arm already disagreed); at the end no run
may claim convergence farther than `FALSE_CLAIM_MM` from its target or after its arm
disagreed.

Profiles (the environment variable EYEFUSE_FUZZ picks one):

- unset (CI): 200 examples x 50 runs = 10^4 adversarial runs, derandomized (the same
  examples on every run), no shrinking, about 35 s on one core;
- EYEFUSE_FUZZ=long: 20 000 examples x 50 runs = 10^6 runs, random examples, a failure
  shrunk to a minimal rig (about an hour on one core:
  `EYEFUSE_FUZZ=long pytest tests/fuzz -x`).
"""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import eyefuse
from eyefuse.core.health import HealthSettings, checks
from eyefuse.sim import faults as cam
from eyefuse.sim import robot_faults as arm
from eyefuse.world import Observation, check_observation

from .adversarial import FALSE_CLAIM_MM, Case, run_case

RUNS = 50
LONG = os.environ.get("EYEFUSE_FUZZ") == "long"
settings.register_profile(
    "eyefuse-fuzz",
    max_examples=20_000 if LONG else 200,
    deadline=None,
    derandomize=not LONG,
    database=None,
    # CI reports the first falsifying rig as drawn; the long profile also shrinks it
    phases=list(Phase) if LONG else [Phase.explicit, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

frame = st.integers(0, 30)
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
    st.builds(cam.Frozen, frame),
    st.builds(cam.NaNBurst, frame, st.integers(1, 10)),
    st.builds(cam.HugePixels, st.floats(0.01, 0.5), st.sampled_from([1e5, 65535.0, -1.0, 9e5])),
    st.builds(cam.RandomValidity, st.floats(0.0, 1.0)),
    st.builds(cam.Dropout, frame, st.none()),
)


@st.composite
def cases(draw: st.DrawFn) -> Case:
    """A rig with at least one healthy camera (all failing is not a fusion problem)."""
    J = draw(st.sampled_from([2, 3, 4, 6]))
    broken = draw(st.lists(st.integers(0, J - 1), max_size=J - 1, unique=True))
    swap = (0, 1, draw(frame)) if draw(st.booleans()) else None
    return Case(
        seed=draw(st.integers(0, 2**31 - 1)),
        n_cameras=J,
        noise_px=draw(st.sampled_from([0.0, 0.5, 1.0, 2.0])),
        random_placement=J > 3 or draw(st.booleans()),
        robot_fault=draw(robot_faults),
        camera_faults=tuple((j, draw(camera_faults)) for j in broken),
        swap=swap,
    )


@settings(settings.get_profile("eyefuse-fuzz"))
@given(case=cases())
def test_no_invariant_breaks_in_an_adversarial_world(case: Case) -> None:
    verdict = run_case(case, RUNS)
    assert not verdict.broken, verdict.message()


def test_the_false_claim_bound_is_above_healthy_claims() -> None:
    """FALSE_CLAIM_MM judges broken rigs, not accuracy: healthy paper rigs at the fuzz's
    widest noise converge inside it (and not trivially: farther than a fifth of it)."""
    worst = 0.0
    for seed in range(20):
        for J in (2, 3):
            verdict = run_case(Case(seed, J, 2.0, random_placement=False), RUNS)
            assert not verdict.broken, verdict.message()
            worst = max(worst, verdict.worst_converged_mm)
    assert FALSE_CLAIM_MM / 5 < worst < FALSE_CLAIM_MM


# -- the boundary: whatever pixels a camera sends, nothing raises --------------------------

B, J = 4, 3
weird = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, -1.0, 0.0, 65535.0, 1e6])
pixels = st.lists(
    st.one_of(weird, st.floats(allow_nan=True, allow_infinity=True)),
    min_size=B * J * 2,
    max_size=B * J * 2,
).map(lambda v: np.array(v, dtype=float).reshape(B, J, 2))
flags = st.lists(st.booleans(), min_size=B * J, max_size=B * J).map(
    lambda v: np.array(v).reshape(B, J)
)


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(tool=pixels, target=pixels, tool_valid=flags, target_valid=flags)
def test_any_pixels_pass_the_boundary_without_an_exception(
    tool, target, tool_valid, target_valid
) -> None:
    obs = check_observation(Observation(tool, target, tool_valid, target_valid), B, J)
    for px, valid in ((obs.tool_px, obs.tool_valid), (obs.target_px, obs.target_valid)):
        assert np.all(np.isfinite(px[valid]))  # what stays valid is a usable number
        assert np.all(np.abs(px[valid]) <= eyefuse.world.MAX_ABS_PX)


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(data=st.data())
def test_any_pixels_in_a_servo_never_raise(data: st.DataObject) -> None:
    """A world whose every frame is arbitrary garbage: the servo stops, it does not crash."""

    class Garbage:
        n_runs, n_cameras = B, J

        def __init__(self) -> None:
            self.tool = np.zeros((B, 3))

        def observe(self) -> Observation:
            return Observation(
                data.draw(pixels), data.draw(pixels), data.draw(flags), data.draw(flags)
            )

        def move(self, delta_mm, active) -> None:
            self.tool += np.where(np.asarray(active)[:, None], delta_mm, 0.0)

        def position_mm(self):
            return self.tool.copy()

    config = eyefuse.ServoConfig(
        termination=eyefuse.Termination.parse("5p|5mm", 12), health=HealthSettings()
    )
    try:
        result = eyefuse.servo(Garbage(), eyefuse.KalmanFilter(), config)
    except eyefuse.RankDeficientError:
        return
    assert np.all(np.isfinite(result.log.move_mm))


matrices = st.lists(
    st.one_of(weird, st.floats(-1e3, 1e3)), min_size=B * 2 * J * 3, max_size=B * 2 * J * 3
).map(lambda v: np.array(v, dtype=float).reshape(B, 2 * J, 3))


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(H=matrices, z=matrices, valid=flags)
def test_the_health_checks_never_raise_on_any_numbers(H, z, valid) -> None:
    """The SVDs and inverses of the checks are guarded: garbage in, no exception."""
    with np.errstate(all="ignore"):
        strength = checks.test_move_strength(H)
        t = checks.cross_check(
            H, z[..., 0], valid.astype(float), valid, np.full((B, J), 2.0), 1.0, 0.25, 0.05
        )
    assert strength.shape == (B, J) and t.shape == (B, J)

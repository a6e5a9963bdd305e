"""Per-run random streams: a run draws the same numbers whatever runs share its chunk."""

import numpy as np
import pytest

from eyefuse.experiments.streams import BLOCK, RunGenerator, RunStreams, stream_bytes
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.faults import FAULTS


def _draws(generator, B, frames=600):
    """A mixed sequence of draws crossing several blocks: normals, uniforms, both shapes."""
    out = []
    for k in range(frames):
        out.append(generator.normal(0.0, 2.0, (B, 3, 2)))
        if k % 7 == 0:
            out.append(generator.random(B))
            out.append(generator.uniform(-1.0, 1.0, (B, 3)))
        if k % 11 == 0:
            out.append(generator.standard_normal((B, 5)))
    return out


def test_a_chunk_draws_exactly_its_runs_rows_of_the_whole():
    whole = _draws(RunStreams(4, range(0, 30)).generator(), 30)
    part = _draws(RunStreams(4, range(7, 19)).generator(), 12)
    assert sum(a.size for a in part) > 3 * BLOCK * 12  # several blocks of each run
    for w, p in zip(whole, part, strict=True):
        np.testing.assert_array_equal(w[7:19], p)


def test_a_block_is_philox_keyed_by_run_and_seed_word():
    streams = RunStreams(9, range(3, 6), keys=(2,))
    word = int(np.random.SeedSequence([9, 2]).generate_state(1, np.uint64)[0])
    for stream, index, draw in ((0, 2, "standard_normal"), (1, 0, "random")):
        bits = np.random.Philox(key=[4, word], counter=[0, index, stream, 0])
        expected = getattr(np.random.Generator(bits), draw)(BLOCK)
        np.testing.assert_array_equal(streams.block(stream, index)[:, 1], expected)  # run 4


def test_seeds_keys_and_runs_give_other_numbers_and_generators_start_over():
    def first(seed, runs, keys=()):
        return RunStreams(seed, runs, keys).generator().standard_normal((len(runs), 4))

    a = first(1, range(5))
    assert not np.array_equal(a, first(2, range(5)))
    assert not np.array_equal(a, first(1, range(5), keys=(1,)))
    assert not np.array_equal(a[1:], first(1, range(5))[:-1])  # runs differ from each other
    streams = RunStreams(1, range(5))
    np.testing.assert_array_equal(streams.generator().standard_normal((5, 4)), a)
    np.testing.assert_array_equal(streams.generator().standard_normal((5, 4)), a)


def test_the_values_are_standard_normal_and_uniform():
    g = RunStreams(3, range(200)).generator()
    z, u = g.standard_normal((200, 500)), g.random((200, 500))
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01
    assert abs(u.mean() - 0.5) < 0.005 and 0 <= u.min() and u.max() < 1
    assert abs(np.corrcoef(z[:, :-1].ravel(), z[:, 1:].ravel())[0, 1]) < 0.01


def test_an_empty_draw_takes_nothing():
    g = RunStreams(1, range(3)).generator()
    assert g.normal(0.0, 1.0, (3, 0, 2)).shape == (3, 0, 2)
    np.testing.assert_array_equal(
        g.standard_normal((3, 2)), RunStreams(1, range(3)).generator().standard_normal((3, 2))
    )


def test_draws_are_copies_not_views_of_the_kept_blocks():
    streams = RunStreams(1, range(3))
    a = streams.generator().standard_normal((3, 4))
    a[:] = 0.0
    assert np.all(streams.generator().standard_normal((3, 4)) != 0.0)


def test_anything_but_a_per_run_draw_is_refused():
    g = RunStreams(1, range(4)).generator()
    assert isinstance(g, np.random.Generator)
    with pytest.raises(TypeError, match=r"shape \(4, \.\.\.\)"):
        g.normal(0.0, 1.0, 3)
    with pytest.raises(TypeError, match=r"shape \(4, \.\.\.\)"):
        g.random()
    with pytest.raises(TypeError, match=r"RunGenerator\.integers"):
        g.integers(10, size=4)
    with pytest.raises(TypeError, match=r"RunGenerator\.choice"):
        g.choice(4)
    with pytest.raises(ValueError, match="non-empty range"):
        RunStreams(1, range(0))


@pytest.mark.parametrize("fault", ["intermittent_dropout", "wrong_matches", None])
def test_a_world_and_its_faults_see_the_same_numbers_in_any_chunk(fault):
    """SimWorld, sample_scenario and the faults draw only (B, ...) arrays: each run's
    frames are the same in a chunk of 3 as in a batch of 10."""

    def frames(runs):
        rng = RunStreams(5, runs).generator()
        assert isinstance(rng, RunGenerator)
        faults = {1: FAULTS[fault]} if fault else None
        world = SimWorld(paper_cameras(3), sample_scenario(len(runs), rng), 4.5, rng, faults)
        out = []
        for _ in range(20):
            obs = world.observe()
            out.append(np.concatenate([obs.tool_px, obs.target_px], axis=-1))
            world.move(np.full((len(runs), 3), 1.5), np.ones(len(runs), bool))
        return np.stack(out)

    np.testing.assert_array_equal(frames(range(10))[:, 4:7], frames(range(4, 7)))


def test_the_kept_bytes_are_whole_blocks():
    assert stream_bytes(1) == stream_bytes(BLOCK) == 8 * BLOCK
    assert stream_bytes(BLOCK + 1) == 16 * BLOCK

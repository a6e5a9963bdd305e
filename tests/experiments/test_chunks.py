"""Chunks of runs and the statistics streamed over them: the same bits for any chunking."""

import math

import numpy as np
import pytest

from eyefuse.experiments import chunks
from eyefuse.experiments.chunks import Mean, Quantile, Sum, chunk_size, memory_budget, plan


def _cut(values, size):
    return [values[i : i + size] for i in range(0, len(values), size)]


@pytest.mark.parametrize(("runs", "size"), [(10, 3), (1000, 1000), (1001, 1000), (5, 9), (1, 1)])
def test_a_plan_covers_the_runs_in_order_in_nearly_equal_chunks(runs, size):
    parts = plan(runs, size, start=7)
    assert [r for part in parts for r in part] == list(range(7, 7 + runs))
    lengths = [len(p) for p in parts]
    assert max(lengths) <= size and max(lengths) - min(lengths) <= 1
    assert len(parts) == math.ceil(runs / size)


def test_the_chunk_comes_from_the_budget_or_the_caller():
    assert memory_budget(available=10**12) == chunks.MAX_BUDGET
    assert memory_budget(available=4 * 10**8) == 10**8
    assert chunk_size(1000, budget=10**6) == 1000
    assert chunk_size(1000, budget=10**9) == chunks.MAX_CHUNK
    assert chunk_size(10**7, budget=10**6) == 1  # never less than one run
    assert chunk_size(1000, chunk_runs=17) == 17


def test_sums_are_the_same_float_for_any_chunking():
    rng = np.random.default_rng(1)
    x = rng.lognormal(2.0, 1.5, 5000)
    totals = set()
    for size in (1, 7, 1000, 1024, 1500, 5000):
        s = Sum()
        for part in _cut(x, size):
            s.add(part)
        totals.add(s.total)
    assert len(totals) == 1
    assert totals.pop() == pytest.approx(math.fsum(x), rel=1e-15)


def test_vector_sums_are_the_same_for_any_chunking():
    x = np.random.default_rng(2).normal(size=(3000, 4))
    results = []
    for size in (3, 1024, 3000):
        s = Sum((4,))
        for part in _cut(x, size):
            s.add(part)
        results.append(s.total)
    for r in results[1:]:
        np.testing.assert_array_equal(r, results[0])
    np.testing.assert_allclose(results[0], x.sum(axis=0), rtol=1e-12)


def test_a_masked_mean_and_its_standard_error():
    rng = np.random.default_rng(3)
    x, mask = rng.normal(7.0, 3.0, 2000), rng.random(2000) < 0.3
    m = Mean()
    for part, keep in zip(_cut(x, 333), _cut(mask, 333), strict=True):
        m.add(part, keep)
    assert m.count == mask.sum()
    assert m.mean == pytest.approx(x[mask].mean(), rel=1e-13)
    assert m.se == pytest.approx(x[mask].std(ddof=1) / math.sqrt(mask.sum()), rel=1e-9)
    empty, one = Mean(), Mean()
    empty.add(x, np.zeros_like(mask))
    one.add(x[:1])
    assert empty.mean is None and empty.se is None and one.se is None


@pytest.mark.parametrize("n", [1, 2, 3, 10, 999, 1000, 2001])
def test_quantiles_are_numpys_exactly_for_any_chunking(n):
    rng = np.random.default_rng(n)
    x = np.round(rng.exponential(5.0, n), 1)  # ties included
    for size in (1, 13, 400, n):
        q = Quantile(n)
        for part in _cut(x, size):
            q.add(part)
        assert q.median == np.median(x)
        for p in (50, 95, 99):
            assert q.percentile(p) == np.percentile(x, p), (n, size, p)


def test_quantiles_of_a_masked_subset_and_counts_above():
    rng = np.random.default_rng(4)
    x, keep = rng.normal(size=3000), rng.random(3000) < 0.6
    q = Quantile(3000, lowest=0.9)
    for part, k in zip(_cut(x, 250), _cut(keep, 250), strict=True):
        q.add(part, k)
    assert q.percentile(95) == np.percentile(x[keep], 95)
    t = np.percentile(x[keep], 97)
    assert q.count_above(t) == np.sum(x[keep] > t)
    with pytest.raises(ValueError, match="below the values kept"):
        q.count_above(-10.0)
    with pytest.raises(ValueError, match="order statistic"):
        q.median  # noqa: B018  (below the kept top tenth)
    assert Quantile(5).median is None and Quantile(5).percentile(95) is None


def test_a_quantile_keeps_only_the_top_it_needs():
    q = Quantile(100_000, lowest=0.95)
    for part in _cut(np.arange(100_000, dtype=float), 1000):
        q.add(part)
    assert q._held <= 2 * (5000 + 2)  # never more than twice the kept top 5 %
    assert q.percentile(95) == np.percentile(np.arange(100_000, dtype=float), 95)


def test_chunk_tasks_split_groups_only_where_chunks_are_fewer_than_workers():
    from eyefuse.experiments.chunks import chunk_tasks

    groups = ["a", "b", "c", "d"]
    one = [range(0, 10)]
    assert chunk_tasks(one, groups, 1) == [(range(0, 10), ("a", "b", "c", "d"))]
    assert chunk_tasks(one, groups, 2) == [(range(0, 10), ("a", "c")), (range(0, 10), ("b", "d"))]
    assert len(chunk_tasks(one, groups, 9)) == 4  # never more tasks than groups
    two = [range(0, 5), range(5, 10)]
    assert chunk_tasks(two, groups, 2) == [(r, tuple(groups)) for r in two]

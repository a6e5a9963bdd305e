"""The static-target filter: running mean and pixel-noise estimate."""

import numpy as np
import pytest

from eyefuse.core.estimators.target_filter import StaticTarget


def test_mean_and_noise_match_batch_statistics(rng):
    B, J, K = 4, 3, 30
    truth = rng.uniform(0, 600, (B, J, 2))
    frames = truth + rng.normal(0, 2.5, (K, B, J, 2))
    weights = (rng.uniform(size=(K, B, J)) > 0.2).astype(float)
    f = StaticTarget(B, J, prior_noise_px=2.0, prior_dof=1e-9)
    for k in range(K):
        f.add(np.where(weights[k][..., None] > 0, frames[k], np.nan), weights[k])
    seen = weights > 0
    count = seen.sum(0)
    mean = np.where(seen[..., None], frames, 0).sum(0) / count[..., None]
    np.testing.assert_allclose(f.mean_px, mean, atol=1e-9)
    scatter = (np.where(seen[..., None], frames - mean, 0) ** 2).sum(axis=(0, 2, 3))
    dof = 2 * (count - 1).sum(axis=1)
    np.testing.assert_allclose(f.noise_var_px2, scatter / dof, rtol=1e-6)
    np.testing.assert_allclose(f.stacked_inverse_count, np.repeat(1 / count, 2, axis=1))


def test_prior_rules_before_frames():
    f = StaticTarget(2, 2, prior_noise_px=3.0)
    np.testing.assert_allclose(f.noise_var_px2, 9.0)
    assert np.all(np.isinf(f.stacked_inverse_count))


def test_weights_as_relative_precisions_give_the_reference_noise(rng):
    """A camera twice as noisy with weight 1/4 leaves σ̂ at the reference camera's σ."""
    B, K = 200, 40
    sigma = np.array([1.5, 3.0])
    frames = 300.0 + rng.normal(0, 1, (K, B, 2, 2)) * sigma[None, None, :, None]
    weights = np.broadcast_to((sigma[0] / sigma) ** 2, (B, 2))
    f = StaticTarget(B, 2, prior_noise_px=1.0, prior_dof=1e-9)
    for k in range(K):
        f.add(frames[k], weights)
    assert np.mean(f.noise_var_px2) == pytest.approx(1.5**2, rel=0.02)


def test_restart_forgets_one_camera_only(rng):
    f = StaticTarget(3, 2)
    for _ in range(6):
        f.add(rng.normal(100, 1, (3, 2, 2)), np.ones((3, 2)))
    jump = np.zeros((3, 2, 2))
    jump[:, 1] = 50.0
    surprise = f.surprise(rng.normal(100, 1, (3, 2, 2)) + jump, np.ones((3, 2)))
    assert np.all(surprise[:, 1] > 100) and np.all(surprise[:, 0] < 30)
    f.restart(np.array([[False, True]] * 3))
    assert np.all(f.count[:, 0] == 6) and np.all(f.count[:, 1] == 0)
    assert np.all(np.isinf(f.stacked_inverse_count[:, 2:]))



def test_the_oracles_gauss_newton_step_never_raises_on_a_singular_or_broken_system():
    from eyefuse.baselines import calibrated

    N = np.zeros((3, 3, 3))
    N[0] = 2.0 * np.eye(3)
    N[2] = np.nan  # run 1: singular (a camera of weight 0), run 2: garbage
    step = calibrated._solve(N, np.ones((3, 3)))
    np.testing.assert_allclose(step, [[0.5] * 3, [0.0] * 3, [0.0] * 3])

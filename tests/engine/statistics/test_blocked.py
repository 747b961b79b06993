"""engine/statistics/blocked.py: the score model's residual noise and score intervals."""

from __future__ import annotations

import math

import numpy as np

from engine.statistics.blocked import (
    ROUNDS,
    WARM_ROUNDS,
    BlockedScores,
    candidate_variances,
    fit_additive,
    residual_variance,
    score_half_width,
)


def _design(noise: float, tests=(40, 40, 1), images: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    beta = rng.normal(0, 0.3, images)
    mu = np.array([0.5, 0.6, 0.7])
    cand, image, q = [], [], []
    for c, n in enumerate(tests):  # prefixes of one image order, as a blocked run has
        for i in range(n):
            cand.append(c)
            image.append(i)
            q.append(mu[c] + beta[i] + rng.normal(0, noise))
    return np.array(cand), np.array(image), np.array(q), mu


def test_residual_variance_recovers_the_noise_not_the_image_spread():
    cand, image, q, _ = _design(noise=0.05)
    mu, beta = fit_additive(cand, image, q, n_cand=3, n_image=40, rounds=60)
    var, df = residual_variance(cand, image, q, mu, beta)
    assert df == len(q) - 3 - 40 + 1
    assert 0.03 < math.sqrt(var) < 0.07  # the image effects (sd 0.3) are not in it


def test_a_candidate_with_one_test_has_an_interval_and_it_covers():
    cand, image, q, truth = _design(noise=0.05)
    mu, beta = fit_additive(cand, image, q, n_cand=3, n_image=40, rounds=60)
    var, df = residual_variance(cand, image, q, mu, beta)
    one = score_half_width(var, df, 1)
    forty = score_half_width(var, df, 40)
    assert math.isfinite(one) and one > forty > 0
    assert abs(mu[2] - truth[2]) < one + 0.05  # the shift of the first image's effect


def test_no_interval_without_spare_results():
    cand, image, q, _ = _design(noise=0.05, tests=(2, 1, 1), images=2)
    mu, beta = fit_additive(cand, image, q, n_cand=3, n_image=2)
    var, df = residual_variance(cand, image, q, mu, beta)
    assert df < 1 and math.isnan(var) and math.isnan(score_half_width(var, df, 3))


def test_the_running_model_is_the_warm_started_backfit_over_every_result():
    """BlockedScores keeps the sums a round of backfitting needs (an images x images
    product per round); its fit after each burst of results is the one the rounds
    over every result give, warm-started from the last fit, up to rounding."""
    rng = np.random.default_rng(5)
    images = [f"img{i}" for i in range(12)]
    effect = rng.normal(0, 0.3, 12)
    model = BlockedScores(images)
    cand, image, q = [], [], []
    beta, tested = None, {}
    for step in range(400):
        c = int(rng.integers(0, 40))
        i = tested.get(c, 0) % 12           # each candidate walks the image order
        tested[c] = tested.get(c, 0) + 1
        value = 0.5 + 0.01 * c + effect[i] + rng.normal(0, 0.05)
        model.add(c, images[i], value)
        cand.append(model._cids[c])
        image.append(i)
        q.append(value)
        if step % 7 == 3 or step == 399:    # refits at irregular bursts of results
            k = len(model._cids)
            arrays = np.array(cand), np.array(image), np.array(q)
            mu, beta = fit_additive(*arrays, n_cand=k, n_image=12,
                                    rounds=ROUNDS if beta is None else WARM_ROUNDS, start=beta)
            var = candidate_variances(*arrays, mu, beta)
            cids = list(tested)
            got_mu, got_var = model.arrays(cids, [np.nan] * len(cids), [np.nan] * len(cids))
            order = [model._cids[c] for c in cids]
            assert np.allclose(got_mu, mu[order], rtol=0, atol=1e-12)
            assert np.allclose(model._beta, beta, rtol=0, atol=1e-12)
            assert np.allclose(got_var, var[order], rtol=1e-9, atol=1e-15, equal_nan=True)


def test_own_reads_and_refits_give_numpy_s_very_numbers():
    """own() is the mean and ddof-1 variance numpy gives of a candidate's qualities less
    their image effects, and a refit's residual variances are candidate_variances', bit
    for bit (a run's decisions must not move with how they are computed)."""
    rng = np.random.default_rng(11)
    images = [f"img{i}" for i in range(9)]
    model = BlockedScores(images)
    tested: dict[int, int] = {}
    for step in range(300):
        c = int(rng.integers(0, 25)) if step % 4 else int(rng.integers(0, 3))
        i = tested.get(c, 0) % 9
        tested[c] = tested.get(c, 0) + 1
        model.add(c, images[i], float(rng.normal(-0.5, 2.0)))
        rows = model._at[model._cids[c]]
        q = model._q[rows]
        if model._beta is not None:
            q = q - model._beta[model._image[rows]]
        mean, var = model.own(c)
        assert mean == float(q.mean())
        assert (math.isnan(var) and len(q) < 2) or var == float(q.var(ddof=1))
        if step % 5 == 0:
            model.arrays(list(tested), [0.0] * len(tested), [0.0] * len(tested))
            k = model._n
            want = candidate_variances(model._cand[:k], model._image[:k], model._q[:k],
                                       model._mu, model._beta, model._tests[:len(model._cids)])
            assert np.array_equal(model._resid_var, want, equal_nan=True)


def test_a_pool_of_scored_candidates_reads_the_model_and_no_fallback():
    """arrays() of a pool whose every candidate has a score is the model's numbers, bit
    for bit, whatever the fallbacks (known() gives them without reading any); a pool
    with an untested candidate takes its fallback there, and known() says None."""
    rng = np.random.default_rng(3)
    images = [f"img{i}" for i in range(6)]
    model = BlockedScores(images)
    for step in range(60):
        c = int(rng.integers(1, 9))
        model.add(c, images[step % 6], float(rng.normal(0.5, 0.2)))
    pool = sorted(model._cids)
    mean, var = model.arrays(pool, [7.0] * len(pool), [8.0] * len(pool))
    rows = [model._cids[c] for c in pool]
    assert np.array_equal(mean, model._mu[rows]) and 7.0 not in mean
    assert np.array_equal(var, model._resid_var[rows], equal_nan=True)
    got = model.known(np.array(pool))
    assert got is not None and np.array_equal(got[0], mean)
    assert np.array_equal(got[1], var, equal_nan=True)
    with_new = pool + [99]
    mean, var = model.arrays(with_new, [7.0] * len(with_new), [8.0] * len(with_new))
    assert mean[-1] == 7.0 and var[-1] == 8.0
    assert np.array_equal(mean[:-1], model._mu[rows])
    assert model.known(with_new) is None

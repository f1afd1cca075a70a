"""The duration-sharpness grid of the calibration is extended until its choice lies inside it
(issue 12, section 2)."""

from __future__ import annotations

from teleseg.cloud.train import TrainConfig
from teleseg.data.generator import generate_dataset
from teleseg.recognition.calibrate import TEMPERATURES, calibrate_temperature


def test_the_grid_grows_past_a_winning_edge():
    ds = generate_dataset(letters="CGOS", n_demos=6, n_samples=100, seed=4)
    cfg = TrainConfig(n_states=6, max_iter=10)
    grid = calibrate_temperature(ds, cfg, duration_scales=(1.0,), dofs=(3.0,), extend=False)
    assert list(grid["nll_by_duration_scale"]) == ["1"] and grid["duration_scale"] == 1.0
    cal = calibrate_temperature(ds, cfg, duration_scales=(1.0,), dofs=(3.0,))
    tried = {float(k): v for k, v in cal["nll_by_duration_scale"].items()}
    chosen = cal["duration_scale"]
    assert len(tried) >= 2 and chosen < 1.0  # the fitted spreads were not the best
    assert min(tried) < chosen  # a sharper one was tried, and did no better (at the floor of
    assert tried[min(tried)] >= tried[chosen]  # every spread it is the same model: equal)
    assert tried[chosen] == min(tried.values())
    assert all(k == chosen or tried[k] >= tried[chosen] for k in tried)


def test_the_folds_nll_sums_pool_into_the_nll_of_all_their_sequences():
    """The folds add up their NLL sums in their own threads: pooled, they give the NLL of all
    their sequences at once (the mean over every prefix, then over the tempos), also for folds
    of different sizes (the mean of the folds' means would not)."""
    import numpy as np

    from teleseg.recognition.calibrate import _NLL, TEMPERATURES, _nll_from_sums

    rng = np.random.default_rng(5)
    ll = [-np.abs(rng.normal(size=(9, 30, 5))) * rng.choice([1, 30], size=(9, 30, 5))
          for _ in range(2)]  # two tempos
    y = rng.integers(5, size=9)
    whole = _NLL(ll, y)
    parts = [_NLL([a[:2] for a in ll], y[:2]).sums(TEMPERATURES),
             _NLL([a[2:] for a in ll], y[2:]).sums(TEMPERATURES)]
    got = _nll_from_sums(parts, TEMPERATURES)
    for tau in TEMPERATURES:
        np.testing.assert_allclose(got[tau], whole(tau), rtol=1e-12)


def _falling_then_rising(rng, n: int):
    """``n`` values that fall strictly to their least at a random index ``c``, then rise
    strictly (random steps); (values, c)."""
    import numpy as np

    c = int(rng.integers(n))
    steps = rng.uniform(0.01, 1.0, n)
    return np.array([steps[i:c].sum() if i <= c else steps[c:i].sum() for i in range(n)]), c


def test_the_walk_stops_past_the_least_of_falling_then_rising_values():
    """walk_down against the whole grid's argmin (the first of equal ones), on seeded random
    curves that fall then rise, with a tie of the two least or a plateau to the end: it calls
    the least one and at most one past it."""
    import numpy as np

    from teleseg.recognition.calibrate import walk_down

    rng = np.random.default_rng(11)
    for trial in range(3000):
        n = int(rng.integers(1, 12))
        v, c = _falling_then_rising(rng, n)
        if trial % 3 == 1 and c + 1 < n:
            v[c + 1] = v[c]  # the two least tie
        if trial % 3 == 2:
            v[c:] = v[c]  # a plateau from the least to the end (spreads at their floor)
        called = []
        k = walk_down(list(range(n)), lambda i, v=v, called=called: called.append(i) or v[i])
        assert called == list(range(k)) and k == min(n, c + 2), (trial, v, k)
        assert int(np.argmin(v[:k])) == int(np.argmin(v))


def test_the_search_chooses_what_the_whole_grid_chooses():
    """calibrate_temperature's walk over the dofs (search=True) against every dof filtered
    (search=False): the same choice and numbers."""
    ds = generate_dataset(letters="CGOS", n_demos=6, n_samples=100, seed=4)
    cfg = TrainConfig(n_states=6, max_iter=10)
    fast = calibrate_temperature(ds, cfg)
    grid = calibrate_temperature(ds, cfg, search=False)
    for key in ("temperature", "dof", "duration_scale"):
        assert fast[key] == grid[key], key
    # the bisection computed the NLL at a few temperatures, the same numbers there
    assert len(fast["nll"]) < len(grid["nll"]) == len(TEMPERATURES)
    assert fast["nll"].items() <= grid["nll"].items()
    tried, full = fast["nll_by_duration_scale"], grid["nll_by_duration_scale"]
    assert all(full[k] == v for k, v in tried.items() if k in full)
    assert fast["nll_by_dof"].items() <= grid["nll_by_dof"].items()


def test_the_bisection_finds_the_first_least_of_falling_then_rising_values():
    """first_least against the whole range's argmin (the first of equal ones), on seeded random
    curves that fall strictly then rise strictly, with a tie of the two least in a third of
    them; it asks each index once."""
    import numpy as np

    from teleseg.recognition.calibrate import first_least

    rng = np.random.default_rng(12)
    for trial in range(3000):
        v, c = _falling_then_rising(rng, int(rng.integers(1, 40)))
        n = len(v)
        if trial % 3 == 1 and c + 1 < n:
            v[c + 1] = v[c]
        asked = []
        seen = first_least(n, lambda idx, v=v, asked=asked: asked.extend(idx) or v[idx].tolist())
        assert len(asked) == len(set(asked)) == len(seen) <= 2 * int(np.ceil(np.log2(n))) + 1
        assert min(sorted(seen), key=seen.get) == int(np.argmin(v)), (trial, v, seen)


def test_the_nll_is_convex_in_the_inverse_temperature_so_the_bisection_is_exact():
    """On seeded random log-likelihoods (letters far apart and near, true letters on top or
    not), the least NLL over the temperatures' grid where the bisection asks is the least over
    the whole grid, at the same temperature."""
    import numpy as np

    from teleseg.recognition.calibrate import _NLL, first_least

    rng = np.random.default_rng(13)
    for _ in range(40):
        n, L = int(rng.integers(1, 12)), int(rng.integers(2, 8))
        ll = [-np.abs(rng.normal(size=(n, 20, L))) * rng.choice([0.1, 3, 300], size=(n, 20, L))]
        nll = _NLL(ll, rng.integers(L, size=n))
        whole = nll.many(TEMPERATURES)
        seen = first_least(len(TEMPERATURES),
                           lambda idx, whole=whole: [whole[TEMPERATURES[i]] for i in idx])
        assert TEMPERATURES[min(sorted(seen), key=seen.get)] == min(whole, key=whole.get)


def test_a_held_out_nll_that_is_not_a_number_stops_the_calibration():
    """A NaN would be the least of the grid (every comparison with it is false): a
    CalibrationError naming the temperature instead."""
    import numpy as np
    import pytest

    from teleseg.recognition.calibrate import CalibrationError, _nll_from_sums

    sums = (np.array([[1.0, np.nan, 3.0]]), np.array([2.0]))
    with pytest.raises(CalibrationError, match="not a number at temperature 2"):
        _nll_from_sums([sums], (1.0, 2.0, 4.0))

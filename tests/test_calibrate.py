"""Student-t emissions against scipy, and the Cloud's cross-validated calibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_t

from teleseg.cloud.train import TrainConfig
from teleseg.data.dataset import Dataset
from teleseg.data.features import features
from teleseg.models import hsmm
from teleseg.models.gaussian import log_mvn, log_student_t
from teleseg.recognition import LetterFilter, SensorNoise, recognize_batch
from teleseg.recognition.calibrate import TEMPERATURES, calibrate_temperature

from .conftest import random_spd


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dof=st.floats(0.5, 200.0), d=st.integers(1, 4))
def test_student_t_equals_scipy(seed, dof, d):
    rng = np.random.default_rng(seed)
    covs = random_spd(rng, 3, d)
    mu = rng.normal(size=(3, d))
    x = rng.normal(size=(7, d)) * 4
    want = np.stack([multivariate_t(mu[k], covs[k], df=dof).logpdf(x).reshape(7)
                     for k in range(3)], -1)
    np.testing.assert_allclose(log_student_t(x, mu, covs, dof), want, rtol=1e-9, atol=1e-9)


def test_student_t_with_infinite_dof_is_the_gaussian_and_tends_to_it():
    rng = np.random.default_rng(1)
    covs, mu, x = random_spd(rng, 2, 3), rng.normal(size=(2, 3)), rng.normal(size=(5, 3))
    g = log_mvn(x, mu, covs)
    np.testing.assert_array_equal(log_student_t(x, mu, covs, np.inf), g)
    np.testing.assert_allclose(log_student_t(x, mu, covs, 1e7), g, rtol=1e-5)
    with pytest.raises(ValueError, match="degrees of freedom"):
        log_student_t(x, mu, covs, 0.0)


def test_filter_with_student_t_emissions_equals_the_pure_hsmm_filter(small_bank, small_data):
    p = small_bank.hsmm
    noise = SensorNoise(np.array([0.5, 0.5, 30.0, 30.0]))
    x = features(small_data["R"].pos[-1], small_data.dt)
    f = LetterFilter(p, noise=noise, dof=3.0)
    ll = log_student_t(x[None], p.means, p.covs + np.diag(noise.variances), 3.0)  # (L, T, K)
    np.testing.assert_allclose(f.log_likelihoods(x[5]), ll[:, 5], rtol=1e-10)
    want = hsmm.forward_filter(p, ll)
    for t in range(len(x)):
        r = f.update(x[t])
    np.testing.assert_allclose(r.log_likelihood, want.marginal_loglik, rtol=1e-10)
    b = recognize_batch(p, x[None], noise=noise, dof=3.0)
    np.testing.assert_allclose(b.log_likelihood[0, -1], r.log_likelihood, rtol=1e-12)
    with pytest.raises(ValueError, match="dof"):
        LetterFilter(p, dof=-2.0)


def test_heavy_tails_outvote_a_burst_of_stray_samples(small_bank, small_data):
    """Samples far off (a glitch of the operator's sensor) cost a Student-t state the log of
    their distance: the letter's prefix keeps it on top; under a Gaussian the glitch outvotes
    the prefix and the letter is lost for most of the rest of the motion."""
    lab = "C"
    x = features(small_data[lab].pos[-1], small_data.dt).copy()
    x[60:68, :2] += 25.0  # cm, 8 samples
    on_top = {}
    for dof in (np.inf, 3.0):
        top = recognize_batch(small_bank.hsmm, x, dof=dof).posterior.argmax(-1)
        on_top[dof] = np.mean(top[60:] == small_bank.index(lab))
    assert on_top[3.0] == 1.0
    assert on_top[np.inf] < 0.5


def test_calibration_picks_from_its_grids_by_held_out_nll(small_data):
    cfg = TrainConfig(n_states=6, max_iter=15)
    cal = calibrate_temperature(small_data, cfg, dofs=(3.0, np.inf))
    assert cal["temperature"] in TEMPERATURES
    assert cal["dof"] in (3.0, None)
    by = cal["nll_by_dof"]
    assert set(by) == {"3", "inf"}
    chosen = "inf" if cal["dof"] is None else "3"
    assert by[chosen] == min(by.values()) == min(cal["nll"].values())
    assert cal["nll"][f"{cal['temperature']:.4g}"] == min(cal["nll"].values())
    with pytest.raises(ValueError, match="degrees of freedom"):
        calibrate_temperature(small_data, cfg, dofs=(0.0,))
    three = Dataset("three", {L: small_data[L].subset(np.arange(3)) for L in small_data})
    with pytest.raises(ValueError, match="2 demonstrations per label"):
        calibrate_temperature(three, cfg)

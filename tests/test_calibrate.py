"""Student-t emissions against scipy, and the Cloud's cross-validated calibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_t

from teleseg.cloud.bank import Bank
from teleseg.cloud.train import TrainConfig, train_bank
from teleseg.data.dataset import Dataset
from teleseg.data.features import features
from teleseg.models import hsmm
from teleseg.models.gaussian import log_mvn, log_student_t
from teleseg.recognition import LetterFilter, SensorNoise, recognize_batch
from teleseg.recognition.calibrate import (
    TEMPERATURES,
    calibrate_sensors,
    calibrate_temperature,
)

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


def test_a_calibrated_bank_builds_the_filter_it_was_calibrated_for(small_bank, small_data):
    """``LetterFilter.from_bank`` (what the Remote uses) filters the HSMM with the sharpened
    duration pmf, the Student-t emissions and the temperature of the bank's calibration."""
    from teleseg.protocols.remote import Remote

    bank = small_bank.with_calibration({"temperature": 7.0, "dof": 3.0, "duration_scale": 0.25})
    x = features(small_data["P"].pos[-1], small_data.dt)
    sharp = hsmm.HSMMParams(small_bank.hsmm.initial_probs, small_bank.hsmm.transition_matrix,
                            small_bank.hsmm.means, small_bank.hsmm.covs,
                            small_bank.durations.sharpened(0.25).pmf())
    want = hsmm.forward_filter(sharp, log_student_t(x[None], sharp.means, sharp.covs, 3.0))
    for f in (LetterFilter.from_bank(bank), Remote(bank).filter):
        for t in range(len(x)):
            r = f.update(x[t])
        np.testing.assert_allclose(r.log_likelihood, want.marginal_loglik, rtol=1e-10)
        lp = want.marginal_loglik / 7.0
        np.testing.assert_allclose(r.posterior, np.exp(lp - lp.max()) / np.exp(lp - lp.max()).sum(),
                                   atol=1e-12)
    # sharper durations change the numbers: the test above can fail
    plain = LetterFilter.from_bank(small_bank.with_calibration({"dof": 3.0}))
    for t in range(len(x)):
        r0 = plain.update(x[t])
    assert np.max(np.abs(r0.log_likelihood - r.log_likelihood)) > 1.0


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
    cal = calibrate_temperature(small_data, cfg, dofs=(3.0, np.inf), duration_scales=(1.0, 0.3),
                                extend=False)  # the grid as given (test_calibrate_grid: grown)
    assert cal["temperature"] in TEMPERATURES
    assert cal["dof"] in (3.0, None)
    assert cal["duration_scale"] in (1.0, 0.3)
    by = cal["nll_by_dof"]
    assert set(by) == {"3", "inf"}
    chosen = "inf" if cal["dof"] is None else "3"
    assert by[chosen] == min(by.values())
    # the duration scale is chosen with that dof; scale 1 is the run the dof was chosen on
    by_scale = cal["nll_by_duration_scale"]
    assert set(by_scale) == {"1", "0.3"}
    assert by_scale["1"] == by[chosen]
    assert by_scale[f"{cal['duration_scale']:.4g}"] == min(by_scale.values()) \
        == min(cal["nll"].values())
    assert cal["nll"][f"{cal['temperature']:.4g}"] == min(cal["nll"].values())
    bank = train_bank(small_data, cfg).with_calibration(cal)
    assert Bank.from_bytes(bank.to_bytes()).duration_scale == cal["duration_scale"]
    assert cal["tempos"] == [1.0]
    # the NLL is the mean over the tempos: the same tempo twice changes nothing
    one = calibrate_temperature(small_data, cfg, dofs=(3.0,), duration_scales=(1.0,),
                                extend=False)
    twice = calibrate_temperature(small_data, cfg, dofs=(3.0,), duration_scales=(1.0,),
                                  tempos=(1.0, 1.0), extend=False)
    np.testing.assert_allclose(list(twice["nll"].values()), list(one["nll"].values()),
                               rtol=1e-12)
    spread = calibrate_temperature(small_data, cfg, dofs=(3.0,), duration_scales=(1.0,),
                                   tempos=(0.8, 1.25), extend=False)
    assert spread["tempos"] == [0.8, 1.25] and spread["nll"] != one["nll"]
    for bad in ((0.0,), (1.0, 10.0), ()):
        with pytest.raises(ValueError, match="tempos must be speeds from 0.25 to 4"):
            calibrate_temperature(small_data, cfg, tempos=bad)
    with pytest.raises(ValueError, match="degrees of freedom"):
        calibrate_temperature(small_data, cfg, dofs=(0.0,))
    with pytest.raises(ValueError, match="include 1"):
        calibrate_temperature(small_data, cfg, duration_scales=(0.5,))
    with pytest.raises(ValueError, match="duration scales must be positive"):
        calibrate_temperature(small_data, cfg, duration_scales=(1.0, -0.5))
    three = Dataset("three", {L: small_data[L].subset(np.arange(3)) for L in small_data})
    with pytest.raises(ValueError, match="2 demonstrations per label"):
        calibrate_temperature(three, cfg)


def test_both_sensors_calibrated_alike_in_one_or_two_processes(small_data):
    cfg = TrainConfig(n_states=6, max_iter=15)
    sensor = SensorNoise.uniform(("pos", "vel"), 2, pos=2, vel=20)
    grids = {"dofs": (3.0, np.inf), "duration_scales": (1.0, 0.25)}
    one = calibrate_sensors(small_data, cfg, sensor, jobs=1, seed=4, **grids)
    two = calibrate_sensors(small_data, cfg, sensor, jobs=2, seed=4, **grids)
    assert one == two
    assert one["clean"]["noise"] is None
    assert one["noisy"]["noise"] == sensor.variances.tolist()
    alone = calibrate_temperature(small_data, cfg, noise=sensor, rng_seed=4, **grids)
    assert alone == one["noisy"]


@pytest.mark.parametrize("jobs", [1, 2])
def test_both_sensors_refuse_too_few_demonstrations_before_training(small_data, jobs,
                                                                     monkeypatch):
    """Three demonstrations per label leave one per fold for training: the clear error,
    before any fold bank trains (in this process or the pool)."""
    import teleseg.recognition.calibrate as cal

    def no_training(*a, **k):
        raise AssertionError("a fold bank trained before the data were checked")
    monkeypatch.setattr(cal, "train_fold_bank", no_training)
    thin = Dataset(small_data.name, {L: small_data[L].subset(np.arange(3)) for L in small_data})
    sensor = SensorNoise.uniform(("pos", "vel"), 2, pos=2, vel=20)
    with pytest.raises(ValueError, match="needs every fold to leave 2 demonstrations"):
        calibrate_sensors(thin, TrainConfig(n_states=6, max_iter=15), sensor, jobs=jobs)

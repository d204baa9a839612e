"""Identification of a plant the user does not know (fel_mj.lti.identification_plan, issue 17).

Refusals come before any FEL run (input checks before any simulation at all); the tool's own choice
of frequencies, filter and rates identifies the audit's plants to <= 0.1 %; the convergence condition
and the rate bound are what the module says. The whole hidden-style set is docs/identification.md's
table (``python scripts/identification_study.py``); its slow test runs every noise-free case.
"""

import numpy as np
import pytest

from fel_mj.errors import FelValueError
from fel_mj.lti import Plant
from fel_mj.lti import identification_plan as ip
from fel_mj.lti.identification import identify_by_fel, siso_coefficient_errors
from fel_mj.lti.identification_plan import IdentificationRefused


class _Ran(AssertionError):
    pass


@pytest.fixture
def no_fel_run(monkeypatch):
    """Any FEL learning run fails the test: a refusal must come before."""
    def boom(*a, **k):
        raise _Ran("an FEL run was started before the refusal")
    monkeypatch.setattr(ip, "run_frequency", boom)
    import fel_mj.lti.simulate as sim
    monkeypatch.setattr(sim, "simulate_fel", boom)


@pytest.fixture
def no_simulation(no_fel_run, monkeypatch):
    """Not even the probe may run: input and scope refusals need no simulation."""
    def boom(*a, **k):
        raise _Ran("a simulation was started before the refusal")
    monkeypatch.setattr(ip, "_Chunked", boom)


THIRD = ([1.5, 4, 7, 3.0], [1, 3, 5, 2.5])       # the audit's third-order plant, K_fb = 3
NMP = ([1, 2, -3.0], [1, 3, 2.0])                # the audit's non-minimum-phase plant, K_fb = 0.5
LIGHT = ([4.0], [1, 0.2, 4.0])                   # the audit's lightly damped plant, K_fb = 5


@pytest.mark.parametrize("kwargs, condition, words", [
    (dict(plant=Plant.tf([1.0, 0.2], [1.0, 0.3], dt=0.05), k_fb=0.5, mu=1), "scope", "continuous-time"),
    (dict(plant=Plant.ss(-np.eye(2), np.eye(2), np.eye(2), np.eye(2)), k_fb=1.0, mu=1), "scope", "SISO"),
    (dict(plant=Plant.tf(*THIRD), k_fb=3.0, mu=0), "input", "mu must be the plant's order"),
    (dict(plant=Plant.tf(*THIRD), k_fb=3.0, mu=3, band=(5.0, 4.0)), "input", "band must be"),
    (dict(plant=Plant.tf(*THIRD), k_fb=3.0, mu=3, band=(1.0, 500.0)), "input", "needs dt"),
    (dict(plant=Plant.tf(*THIRD), k_fb=3.0, mu=3, band=(0.01, 1.0), max_time=600.0), "time", "8 periods"),
    (dict(plant=Plant.tf(*THIRD), k_fb=3.0, mu=3, tol=0.5), "input", "tol"),
    (dict(plant=Plant.tf(*THIRD), k_fb="x", mu=3), "input", "k_fb"),
])
def test_input_and_scope_refusals_need_no_simulation(no_simulation, kwargs, condition, words):
    with pytest.raises(IdentificationRefused, match=words) as exc:
        identify_by_fel(**kwargs)
    assert exc.value.condition == condition
    assert isinstance(exc.value, FelValueError) and "\n" not in str(exc.value)


@pytest.mark.parametrize("case", [
    # K_fb = 0.1 does not stabilize (s+1)/(s^2-0.5s+2): the probe's output grows
    dict(plant=([1.0, 1.0], [1.0, -0.5, 2.0]), k_fb=0.1, mu=2, condition="closed_loop_unstable"),
    # the NMP plant in a band where Re T(jw) < 0 for every admissible scaling of K_fb
    dict(plant=NMP, k_fb=0.5, mu=2, band=(0.05, 0.4), condition="positive_real"),
    # lightly damped, with max_time too short for the rate its resonance allows
    dict(plant=LIGHT, k_fb=5.0, mu=2, band=(1.0, 10.0), max_time=150.0, condition="time"),
    # a third-order plant given as mu = 2: the probe's response is not of that order
    dict(plant=THIRD, k_fb=3.0, mu=2, condition="order"),
])
def test_refusals_that_need_the_plant_come_after_the_probe_and_before_any_fel_run(no_fel_run, case):
    case = dict(case)
    condition = case.pop("condition")
    num, den = case.pop("plant")
    with pytest.raises(IdentificationRefused) as exc:
        identify_by_fel(Plant.tf(num, den), **case)
    assert exc.value.condition == condition
    assert "\n" not in str(exc.value) and len(str(exc.value)) < 400


def test_given_settings_without_frequencies_are_refused(no_simulation):
    from fel_mj.lti.parameterization import Feedforward

    with pytest.raises(IdentificationRefused, match="without frequencies"):
        identify_by_fel(Plant.tf(*THIRD), Feedforward([1, 2, 1, 1]), k_fb=3.0, mu=3)
    with pytest.raises(FelValueError, match="must be given too"):
        identify_by_fel(Plant.tf(*THIRD), k_fb=3.0, mu=3, frequencies=[1.0, 2.0])


@pytest.mark.parametrize("name, plant, k_fb", [("third order", THIRD, 3.0), ("non-minimum phase", NMP, 0.5),
                                                ("lightly damped", LIGHT, 5.0)])
def test_the_audits_plants_are_identified_with_the_tools_own_settings(name, plant, k_fb):
    # issue 17: with the audit's generic choice and ACCURATE these diverged (third order at 1.5 s, NMP at
    # 11.6 s, lightly damped in all 12 settings). With nothing but the plant, K_fb and the order:
    # measured worst relative coefficient errors 2.5e-8, 2.8e-9, 8.9e-10 (docs/identification.md)
    num, den = plant
    ident = identify_by_fel(Plant.tf(num, den), k_fb=k_fb, mu=len(den) - 1)
    err = siso_coefficient_errors(ident.estimate, num, den)["max_rel"]
    assert err <= 1e-3, (name, err)
    assert all(len(r.attempts) == 1 for r in ident.runs)          # no run diverged: the plan's rates held
    assert ident.experiment_time > ident.plan.probe_time > 0
    # the estimate used no K_fb: the plan scaled it for some runs of the lightly damped plant, and each
    # run's K_fb scaling is recorded, yet eq. (37) takes only the learned Q's
    assert all(r.plan.k_scale in ip.K_SCALES for r in ident.runs)


def test_the_convergence_condition_is_re_t_positive_and_the_rate_is_lambda0_re_t():
    # With Gamma = lambda0 M^-1 (whitened_gain): eta^H Gamma eta = 4 lambda0, eta^T Gamma eta = 0, so the
    # averaged mismatch obeys dc/dt = -lambda0 T(jw) c. On a static loop (T constant) the measured decay
    # of |P Q - 1| matches lambda0 Re T
    w, lam0 = 2.0, 0.2
    eh = np.array([1 / (1j * w + w), 0.0, 1.0])
    G = ip.whitened_gain(w, 1.0, lam0)
    assert np.vdot(eh, G @ eh).real == pytest.approx(4 * lam0) and abs(eh @ G @ eh) < 1e-12
    assert np.all(G[1] == 0) and np.all(G[:, 1] == 0)             # the xi_2 block is not learned
    P = Plant.tf([2.0], [1.0])                                     # a static plant, K_fb = 1: T = 2/3
    T = 2.0 / 3.0
    fp = ip.FrequencyPlan(w=w, k_scale=1.0, T=T, lambda0=lam0, lambda_bound=1.0, rate=lam0 * T, sigma_cl=np.inf,
                          time=60.0, phase1=60.0)
    outcome, t_used, theta, xi, res = ip.run_frequency(P, 1.0, fp, dt=1e-3, tol=1e-14, noisy=False)
    H = 1 / (1j * w + w)
    q = res.theta[:, 0, 2] + res.theta[:, 0, 0] * H
    mis = np.abs(q * 2.0 - 1)
    sel = (res.t > 5) & (res.t < 40)
    rate = -np.polyfit(res.t[sel], np.log(mis[sel]), 1)[0]
    assert rate == pytest.approx(lam0 * T, rel=0.05)


def test_the_rate_bound_is_small_near_a_lightly_damped_resonance():
    # lambda0 sup |T(j(w + W)) - T(jw)| / |jW + lambda0 T(jw)| <= level: for 20/(s^2 + 0.2 s + 24) (the audit's
    # lightly damped plant under K_fb = 5) the bound at 1 rad/s is ~0.1/s, at a well-damped loop ~1e3 w
    light = ip._RationalT(np.array([20.0]), np.array([1.0, 0.2, 24.0]))
    b_light = ip.rate_bound(light.response(), 1.0, light.poles(), level=0.5)
    assert 0.05 < b_light < 0.3
    flat = ip._RationalT(np.array([0.8, 0.8 * 10]), np.array([1.0, 10.0]))
    assert ip.rate_bound(flat.response(), 1.0, flat.poles(), level=0.5) > 100


def test_a_diverging_run_is_stopped_early_and_retried(monkeypatch):
    # a rate far past the bound: the run is stopped within a few periods (not at its budget), and
    # identify_unknown retries at a quarter of the rate
    P = Plant.tf(*LIGHT)
    fp = ip.FrequencyPlan(w=1.0, k_scale=1.0, T=0.87 + 0j, lambda0=5.0, lambda_bound=0.1, rate=4.3, sigma_cl=0.1,
                          time=600.0, phase1=600.0)
    outcome, t_used, *_ = ip.run_frequency(P, 5.0, fp, dt=1e-3, tol=1e-9, noisy=False)
    assert outcome.startswith("diverged") and t_used < 100.0
    calls = []
    real = ip.run_frequency

    def spy(*a, lambda0=None, **k):
        calls.append(lambda0)
        if len(calls) == 1:
            return real(*a, lambda0=lambda0 * 50, **k)      # the first attempt of the first frequency: 50x too fast
        return real(*a, lambda0=lambda0, **k)
    monkeypatch.setattr(ip, "run_frequency", spy)
    ident = ip.identify_unknown(P, k_fb=5.0, mu=2)
    first = ident.runs[0]
    assert first.attempts[0][1].startswith("diverged") and len(first.attempts) == 2
    assert calls[1] == pytest.approx(calls[0] / 4)
    assert siso_coefficient_errors(ident.estimate, *LIGHT)["max_rel"] < 1e-3


def test_the_probe_measures_the_closed_loop_response():
    P = Plant.tf(*THIRD)
    pr = ip.probe_closed_loop(P, 3.0, band=(0.1, 100.0), mu=3, dt=1e-3)
    Pj = P.freqresp(pr.w).reshape(-1)
    T = 3 * Pj / (1 + 3 * Pj)
    np.testing.assert_allclose(pr.T, T, rtol=1e-6)
    poles = np.roots(np.polyadd([1, 3, 5, 2.5], 3 * np.array([1.5, 4, 7, 3.0])))
    assert pr.sigma_cl == pytest.approx(-poles.real.max(), rel=1e-4)
    assert pr.noise_std < 1e-9


def test_fit_sensitivity_is_the_conditioning_of_eq_37():
    # against random perturbations of xi (the old study's estimate): the same order of magnitude
    from fel_mj.lti.experiments.identification_study import coefficient_sensitivity

    for num, den, w in (([1, 3, 2], [1, 7, 12], [1.05, 2.05, 4.0]),
                        ([1.7, -4.72, -10.5, -3.93], [1, 3.06, 6.01, 2.93], [2.5, 5, 10, 20, 39.8])):
        k = ip.fit_sensitivity(num, den, w)
        ref = coefficient_sensitivity(num, den, w, weights="equilibrate", samples=200)
        assert 0.3 < k / ref < 1.5


@pytest.mark.slow
def test_every_noise_free_case_of_the_hidden_set_within_0_1_percent_and_every_refusal_as_expected():
    # docs/identification.md's table, noise-free part: 20 plants (the audit's, 001's, issue 11's and 13
    # drawn in the categories the issue names), and the refusal cases
    from fel_mj.lti.experiments.identification_study import run_unknown_case, unknown_plant_cases

    for case in unknown_plant_cases(noisy=False):
        row = run_unknown_case(case)
        if case.expect == "identify":
            assert row["outcome"] == "identified" and row["max_rel"] <= 1e-3, row
        else:
            assert row["outcome"] == "refused" and row["condition"] == case.expect, row


def test_under_noise_the_probe_estimates_the_sensor_noise_and_the_plan_its_accuracy():
    # y_meas = y + n reaches the probe through the loop's sensitivity 1 - T: the neighbours of the grid
    # bins over |1 - T| give std(n) (measured 0.0090-0.0095 for 0.01); the plan then lengthens the
    # averaging phases for the asked accuracy (within max_time) and states the error it expects
    P = Plant.tf(*THIRD)
    plan = ip.plan_identification(P, k_fb=3.0, mu=3, output_noise_std=0.01, rng=0)
    assert plan.noisy and plan.probe.noise_std == pytest.approx(0.01, rel=0.2)
    assert len(plan.frequencies) == 2 * 3 + 2                      # 2 mu + 2 frequencies under noise
    assert all(f.time - f.phase1 >= 600.0 - 1e-6 for f in plan.frequencies)
    assert 0 < plan.predicted_error < 1e-2 and plan.kappa > 1
    quiet = ip.plan_identification(P, k_fb=3.0, mu=3)
    assert not quiet.noisy and quiet.predicted_error == 0 and len(quiet.frequencies) == 3 + 2
    with pytest.raises(IdentificationRefused, match="accuracy"):
        ip.plan_identification(P, k_fb=3.0, mu=3, accuracy=-1.0)

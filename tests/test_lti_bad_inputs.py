"""One table of bad inputs: each raises its own error class with a message naming the problem."""

import numpy as np
import pytest
from scipy import signal

from fel_mj.errors import ConfigError, FelValueError, ParameterError, PlantError, ReferenceError_
from fel_mj.lti.laws import FelLaw
from fel_mj.lti.parameterization import Feedforward
from fel_mj.lti.plant import Plant, as_plant
from fel_mj.lti.prefilter import prefilter_constraint
from fel_mj.lti.anti_fluctuator import simulate_fel_af
from fel_mj.lti.identification import identify_by_closed_loop_response, identify_by_fel
from fel_mj.lti.simulate import simulate_fel
from fel_mj.lti.spr import spr_test

P = Plant.tf([1, 2, 1], [1, 7, 12])
FF = Feedforward([1, 5, 5])
PD = Plant.tf([1, 0.2], [1, 0.3], dt=0.01)
FFD = Feedforward([1, -0.5], dt=0.01)


def sim(**kw):
    base = dict(plant=P, ff=FF, k_fb=5.0, reference=np.sin, t_final=1.0, dt=1e-2, alpha=1.0)
    base.update(kw)
    plant, ff = base.pop("plant"), base.pop("ff")
    return simulate_fel(plant, ff, **base)


CASES = [
    # plants
    (lambda: Plant.tf([1, 2, 3], [1, 1]), PlantError, "improper"),
    (lambda: Plant.tf([1], [0, 0]), PlantError, "zero polynomial"),
    (lambda: Plant.tf([1, np.nan], [1, 2]), PlantError, "finite"),
    (lambda: Plant.ss([[1, 0]], [[1]], [[1]], [[0]]), PlantError, "square"),
    (lambda: Plant.ss([[1]], [[1, 2], [3, 4]], [[1]], [[0, 0]]), PlantError, r"B must have shape"),
    (lambda: Plant.ss([[-1]], [[1]], [[1, 1]], [[0]]), PlantError, r"C must have shape"),
    (lambda: Plant.ss([[-1]], [[1]], [[1]], [[np.inf]]), PlantError, "finite"),
    (lambda: Plant.tf([1], [1, 1], discrete=True), PlantError, "sample time"),
    (lambda: Plant.from_scipy(signal.dlti([1], [1, 0.5])), PlantError, "dt=True"),
    (lambda: Plant.tf([1], [1, 1], dt=-0.1), PlantError, "positive"),
    (lambda: as_plant("a plant"), PlantError, "cannot make a plant"),
    (lambda: Plant.tf([1], [1, 1]).inverse(), PlantError, "not biproper"),
    (lambda: Plant.tf([[[1], [1]]], [1, 1]).require_square(), PlantError, "square plant"),
    (lambda: Plant.tf([1], [1, 1]) + Plant.tf([1], [1, 1], dt=0.1), PlantError, "time domains"),
    # parameterization and gains
    (lambda: Feedforward([1, -1, 2]), ParameterError, "Hurwitz"),
    (lambda: Feedforward([1, 1.5], dt=0.1), ParameterError, "Schur"),
    (lambda: Feedforward([1, 5, 5], m=0), ParameterError, "positive integer"),
    (lambda: Feedforward("abc"), ParameterError, "real polynomial coefficients"),
    (lambda: Feedforward([0, 1, 5]), ParameterError, "non-zero leading coefficient"),
    (lambda: Feedforward([1, np.inf]), ParameterError, "finite"),
    (lambda: FF.check_theta(np.zeros(4)), ParameterError, r"shape \(m, l\)"),
    (lambda: Feedforward([1, 1]).ideal_theta(P), ParameterError, "not representable"),
    (lambda: FF.ideal_theta(Plant.tf([1], [1, 1])), PlantError, "not biproper"),
    (lambda: FF.ideal_theta(PD), PlantError, "time domain"),
    (lambda: FF.tf_to_theta([1, 2, 3], [1, 1]), ParameterError, "proper"),
    (lambda: FelLaw(-1.0, 1, 5), ParameterError, "positive"),
    (lambda: FelLaw(np.array([[1.0, 2.0], [0.0, 1.0]]), 1, 2), ParameterError, "symmetric"),
    (lambda: FelLaw(np.diag([1.0, -1.0]), 1, 2), ParameterError, "positive definite"),
    (lambda: FelLaw(np.eye(3), 1, 2), ParameterError, r"\(2, 2\)"),
    (lambda: prefilter_constraint(Plant.tf([1, 1], [1, 2]), FF), PlantError, "strictly proper"),
    (lambda: prefilter_constraint(Plant.tf([1], [1, -2]), FF), PlantError, "stable"),
    (lambda: prefilter_constraint(Plant.tf([1], [1, 3, 3, 1]), FF), ParameterError, "exceeds nu"),
    (lambda: spr_test(Plant.tf([[[1], [1]]], [1, 1])), PlantError, "square"),
    # simulation
    (lambda: sim(plant=Plant.tf([[[1], [1]]], [1, 1])), PlantError, "square plant"),
    (lambda: sim(ff=FFD), ConfigError, "continuous Feedforward"),
    (lambda: sim(plant=PD, ff=FFD, dt=0.02), ConfigError, "sample time"),
    (lambda: sim(plant=PD, ff=FF, dt=0.01), ConfigError, "same dt"),
    (lambda: sim(dt=0.0), ConfigError, "dt must be a positive"),
    (lambda: sim(t_final=-1.0), ConfigError, "t_final"),
    (lambda: sim(alpha=0.0), ParameterError, "alpha"),
    (lambda: sim(reference=np.zeros(7)), ReferenceError_, r"shape \(N, m\)"),
    (lambda: sim(reference=lambda t: [1.0, 2.0]), ReferenceError_, "1 value"),
    (lambda: sim(reference="sin"), ReferenceError_, "callable"),
    (lambda: sim(k_fb=np.eye(2)), ConfigError, "k_fb"),
    (lambda: sim(k_fb=Plant.tf([1], [1, 1], dt=0.01)), ConfigError, "time domain"),
    (lambda: sim(output_noise_std=-1.0), ConfigError, "output_noise_std"),
    (lambda: sim(rng="seed"), ConfigError, "rng"),
    (lambda: sim(xi2_input="y"), ConfigError, "xi2_input"),
    (lambda: sim(theta0=np.zeros(3)), ParameterError, "theta0"),
    (lambda: sim(plant=Plant.tf([1, 1], [1, 7, 12]), prefilter=Plant.tf([10], [1, 10]), theta0=np.ones(5)),
     ParameterError, "constraint"),
    (lambda: sim(disturbance=3.0), ConfigError, "disturbance"),
    (lambda: sim(t_final=1.005), ConfigError, "whole number of steps"),   # dt = 0.01: not silently 1.0 or 1.01
    (lambda: sim(t_final=0.004), ConfigError, "at least one step"),
    # identification
    (lambda: identify_by_fel(P, FF, k_fb=5.0, frequencies=[1.0], mu=2, alpha=1.0, budget=1.0, dt=1e-2, rng="x"),
     ConfigError, "rng"),
    (lambda: identify_by_closed_loop_response(P, FF, k_fb=5.0, frequencies=[1.0], mu=2, budget=1.0, dt=1e-2,
                                              rng="x"), ConfigError, "rng"),
    (lambda: identify_by_fel(P, FF, k_fb=5.0, frequencies=[1.0], mu=2, alpha=1.0, budget=1.0, dt=1e-2,
                             criterion="time"), FelValueError, "criterion"),
    # anti-fluctuator
    (lambda: simulate_fel_af(PD, FFD, k_fb=0.5, reference=np.sin, t_final=1.0, alpha=0.2, af_start=np.nan),
     ConfigError, "af_start"),
    (lambda: simulate_fel_af(PD, FFD, k_fb=0.5, reference=np.sin, t_final=1.005, alpha=0.2),
     ConfigError, "whole number of steps"),
    (lambda: sim(k_fb=-1.0, plant=Plant.tf([1, 0], [1, 0.5])), ConfigError, "ill-posed"),
]


@pytest.mark.parametrize("make,error,match", CASES)
def test_bad_input(make, error, match):
    with pytest.raises(error, match=match) as info:
        make()
    assert "\n" not in str(info.value)  # one line
    assert isinstance(info.value, ValueError)

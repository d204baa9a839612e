"""The LTI FEL core: the math of the three papers in ../shared/seeds.

This subpackage never imports mujoco, mcap or rerun.

Public API (the modules hold the details and the equations):

=====================================  ============================================================
plants and parameterization
Plant, as_plant                        CT/DT, SISO/MIMO LTI systems (state space, tf, scipy)
Feedforward, companion, mimo_filter    Q(Theta) of 000 eqs. (6)-(13), 001 eqs. (3)-(6), 002 (10)-(17)
tuning laws and the loop
fel_rate, fel_step, FelLaw             001 eq. (7), 000 eq. (17), 002 eq. (23)
Constraint, prefilter_constraint       the prefilter W and the affine constraint on d (000 Sec. 4)
simulate_fel, FelResult                the closed FEL loop, CT (RK4) and DT (exact)
simulate_fel_periods, PeriodSummary    the same loop over long horizons, summarised per period
(fel_mj.lti.loop) fel_loop, run        that loop as matrices, built once; the compiled step and its
                                       numpy reference (shared with simulate_fel_af)
spr_test, is_spr, fel_spr_check        SPR checks of 000 Theorem 1, 002 Theorem 2
analysis (001, 002)
excitation, correlation_matrix,        001 eqs. (16), (22)-(25): M, eigenvalues, rank, directions
pe_level, Excitation
identify_by_fel,                       001 Section IV: 6-step FEL identification by frequency response;
                                       without frequencies, for a plant the user does not know
identify_unknown, plan_identification  (fel_mj.lti.identification_plan) the probe, the checked plan
IdentificationRefused                  and the runs behind that; the one-line refusal
identify_by_closed_loop_response       001 Section V-B: the conventional 1DOF method (lock-in)
fit_left_factorization, phasor, ...    001 eq. (37) least squares; lock-in measurement
simulate_fel_af, disturbance_gain      002 eqs. (67)-(68): the anti-fluctuator around DTFEL
=====================================  ============================================================

The paper reproductions live in :mod:`fel_mj.lti.experiments` (not imported here).
"""

from fel_mj.lti.anti_fluctuator import AfResult, disturbance_gain, simulate_fel_af
from fel_mj.lti.excitation import DEFAULT_RANK_RTOL, Excitation, correlation_matrix, excitation, pe_level
from fel_mj.lti.identification import (
    ConventionalIdentification,
    FelIdentification,
    FrequencyPoint,
    LeftFactorization,
    detect_convergence,
    detect_q_convergence,
    detect_fel_convergence,
    fit_left_factorization,
    identify_by_closed_loop_response,
    identify_by_fel,
    phasor,
    plant_from_closed_loop,
    points_from_inverse,
    points_from_response,
    siso_coefficient_errors,
    whole_period_window,
)
from fel_mj.lti.identification_plan import IdentificationRefused, identify_unknown, plan_identification
from fel_mj.lti.laws import FelLaw, fel_rate, fel_step
from fel_mj.lti.parameterization import Feedforward, companion, mimo_filter
from fel_mj.lti.plant import Plant, as_plant
from fel_mj.lti.prefilter import Constraint, prefilter_constraint
from fel_mj.lti.simulate import FelResult, PeriodSummary, simulate_fel, simulate_fel_periods
from fel_mj.lti.spr import FelSprReport, SprReport, fel_spr_check, is_spr, spr_test

__all__ = [
    "Plant", "as_plant",
    "Feedforward", "companion", "mimo_filter",
    "FelLaw", "fel_rate", "fel_step",
    "Constraint", "prefilter_constraint",
    "FelResult", "simulate_fel", "PeriodSummary", "simulate_fel_periods",
    "SprReport", "FelSprReport", "spr_test", "is_spr", "fel_spr_check",
    "DEFAULT_RANK_RTOL", "Excitation", "correlation_matrix", "excitation", "pe_level",
    "FrequencyPoint", "LeftFactorization", "fit_left_factorization", "points_from_inverse",
    "points_from_response", "phasor", "whole_period_window", "plant_from_closed_loop",
    "detect_convergence", "detect_q_convergence", "detect_fel_convergence",
    "identify_by_fel", "identify_by_closed_loop_response", "identify_unknown", "plan_identification",
    "IdentificationRefused",
    "FelIdentification", "ConventionalIdentification", "siso_coefficient_errors",
    "AfResult", "simulate_fel_af", "disturbance_gain",
]

"""Feedforward learners of the arm, one interface, found by name.

- :mod:`~fel_mj.arm.learners.base`: the :class:`Learner` protocol, the registry
  (:func:`register_learner`, :func:`learner_class`, :func:`make_learner`).
- :mod:`~fel_mj.arm.learners.baselines`: ``pd`` (no feedforward) and ``oracle``
  (the exact inverse dynamics; the only learner that reads the model).
- :mod:`~fel_mj.arm.learners.fel`: ``mimo-fel`` (001, linear Q) and
  ``regressor-fel`` (Kawato / Slotine-Li structure).
- :mod:`~fel_mj.arm.learners.ilc`: ``ilc`` (PD-type ILC with a zero-phase Q-filter,
  the trajectory-specific baseline).
- :mod:`~fel_mj.arm.learners.nonlinear`: ``nl-mimo-fel`` (the nonlinear MIMO-FEL: features of
  the plan, taught by u_fb, a Gauss-Newton gain through its own model of the loop) and
  ``nl-mimo-fel-online`` (the same regressor, 001's online law).
- :mod:`~fel_mj.arm.learners.inverse`: ``direct-inverse`` (identification, not FEL: the applied
  torque fitted to the measured motion, instrumental variables with the plan as instrument).
- :mod:`~fel_mj.arm.learners.bases`: the feature bases (``revolute``, ``rff``) and what each assumes.

A learner in the user's own file joins with ``--controller path/to/file.py:Class``
or ``RunConfig(controller="package.module:Class")``; see docs/learners.md.
"""

from fel_mj.arm.learners.base import (DELAY_ALPHA_PRODUCT, Learner, TrialSignals, delay_safe_alpha,
                                      learner_class, learner_names, learner_spec, make_learner,
                                      register_learner)
from fel_mj.arm.learners.baselines import NoFeedforward, OracleFeedforward
from fel_mj.arm.learners.fel import (MIMO_VARIANTS, REGRESSOR_PARAM_NAMES, MimoFel, Prefilter, RegressorFel,
                                     two_link_regressor)
from fel_mj.arm.learners.ilc import PdIlc
from fel_mj.arm.learners.nonlinear import NonlinearMimoFel, OnlineNonlinearMimoFel
from fel_mj.arm.learners.inverse import DirectInverse

__all__ = [
    "Learner", "TrialSignals", "register_learner", "learner_class", "learner_names", "learner_spec",
    "make_learner", "DELAY_ALPHA_PRODUCT", "delay_safe_alpha",
    "NoFeedforward", "OracleFeedforward", "MimoFel", "RegressorFel", "Prefilter", "MIMO_VARIANTS",
    "REGRESSOR_PARAM_NAMES", "two_link_regressor", "NonlinearMimoFel", "OnlineNonlinearMimoFel",
    "PdIlc", "DirectInverse",
]

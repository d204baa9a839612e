"""The paper reproductions: one factory per figure, by name.

Every factory takes keyword options only, runs in a few seconds and returns a result
with ``.name``, ``.title``, ``.rows`` (a list of :class:`ClaimRow`: the paper's claim, the
paper's value, the measured value, whether they agree) and ``.plot(path)`` (a PNG
comparable to the paper's figure).

=======================  ===============================================================
name                     reproduces
=======================  ===============================================================
miyamura2002_fig3        000 Fig. 3: P = (s^2+2s+1)/(s^2+7s+12), FEL converges
miyamura2002_fig4        000 Fig. 4: P = (s+1)/(s^2+7s+12) with W = 10/(s+10)
sugimoto_section5        001 Section V, Figs. 4-7: insufficient excitation, identification
wongsura_fig5            002 Fig. 5: DTFEL, P(z) = (z+0.2)/(z+0.3)
wongsura_fig6            002 Fig. 6: DTFEL, P(z) = 1/(z+0.3), W(z) = 1/(z+0.2)
wongsura_fig7            002 Fig. 7: DTFEL with a disturbance, no anti-fluctuator
wongsura_fig8            002 Fig. 8: DTFEL with a disturbance and the anti-fluctuator
=======================  ===============================================================

``fel-mj reproduce`` adds ``sugimoto_arm`` (001 Section V-D on the MuJoCo arm,
:func:`fel_mj.arm.identify.sugimoto_arm`), which lives in the arm room.

Modules are imported when a factory is asked for, so listing names costs nothing and one
experiment's import does not hold up another's.
"""

from __future__ import annotations

import importlib
from typing import Callable

from fel_mj.errors import ConfigError

__all__ = ["EXPERIMENTS", "names", "get", "run"]

#: name -> (module, factory, one-line description)
EXPERIMENTS: dict[str, tuple[str, str, str]] = {
    "miyamura2002_fig3": ("fel_mj.lti.experiments.miyamura2002", "miyamura2002_fig3",
                          "000 Fig. 3: biproper P, FEL converges, Q -> P^-1 with a PE reference"),
    "miyamura2002_fig4": ("fel_mj.lti.experiments.miyamura2002", "miyamura2002_fig4",
                          "000 Fig. 4: relative degree 1, prefilter W = 10/(s+10)"),
    "sugimoto_section5": ("fel_mj.lti.experiments.sugimoto", "sugimoto_section5",
                          "001 Section V: rank-deficient excitation, FEL vs conventional identification"),
    "wongsura_fig5": ("fel_mj.lti.experiments.wongsura", "wongsura_fig5",
                      "002 Fig. 5: DTFEL on P(z) = (z+0.2)/(z+0.3)"),
    "wongsura_fig6": ("fel_mj.lti.experiments.wongsura", "wongsura_fig6",
                      "002 Fig. 6: DTFEL on P(z) = 1/(z+0.3) with W(z) = 1/(z+0.2)"),
    "wongsura_fig7": ("fel_mj.lti.experiments.wongsura", "wongsura_fig7",
                      "002 Fig. 7: DTFEL with a plant-input disturbance"),
    "wongsura_fig8": ("fel_mj.lti.experiments.wongsura", "wongsura_fig8",
                      "002 Fig. 8: the anti-fluctuator halves the disturbance's effect"),
}


def names() -> list[str]:
    """All reproduction names, in the papers' order."""
    return list(EXPERIMENTS)


def get(name: str) -> Callable:
    """The factory of one reproduction.

    Raises
    ------
    ConfigError
        For an unknown name; the message lists the accepted ones.
    """
    if name not in EXPERIMENTS:
        raise ConfigError(f"unknown reproduction {name!r}; accepted: {', '.join(names())}")
    module, factory, _ = EXPERIMENTS[name]
    return getattr(importlib.import_module(module), factory)


def run(name: str, **options):
    """Run one reproduction and return its result."""
    return get(name)(**options)

"""The two fixed baselines: no feedforward (PD alone) and the oracle.

Neither learns. The PD row says what the feedback K_fb does alone; the oracle
says what a perfect inverse model would give. Only :class:`OracleFeedforward`
reads the model, and it says so in its name and with ``needs_model = True``.
"""

from __future__ import annotations

import numpy as np

from fel_mj.arm.learners.base import Learner, register_learner
from fel_mj.errors import ConfigError

__all__ = ["NoFeedforward", "OracleFeedforward"]


@register_learner
class NoFeedforward(Learner):
    """PD feedback alone: u_ff = 0 (the baseline every table is scaled by)."""

    name = "pd"
    learns = False
    online = False

    def prepare(self, reference, *, learn):
        self._plan = np.zeros((reference.n_steps, self.n_arms, 2))
        return super().prepare(reference, learn=learn)

    def static_plan(self):
        return self._plan

    def u_ff(self, k):
        return self._plan[k]


@register_learner
class OracleFeedforward(Learner):
    """ORACLE: the exact inverse dynamics of the sampled plan, plus the same PD.

    .. math::

        u_{ff}(k) = M(q_d) a(k) + c(q_d, v(k)) + B\\,(v(k) + \\Delta t\\, a(k))

    with v(k), a(k) the plan on the control grid (:class:`~fel_mj.arm.types.SampledPlan`),
    computed by ``ArmModel.step_inverse_dynamics`` (MuJoCo's mj_inverse, the damping at the
    step's end as the implicit integrator applies it): the torque sequence that makes the
    simulated arm follow the plan sample by sample. It reads the model, which no real
    controller could: it is the yardstick of what a perfect inverse model achieves, used only
    for comparison. (Before, the oracle took the continuous q_d', q_d'' and the feedback the
    continuous velocity: its floor on the 8 was 0.8 % of the PD error, all of it the half-sample
    lag of the velocity target.)

    Parameters
    ----------
    model : ArmModel
        The arm (given by :func:`~fel_mj.arm.learners.make_learner` because
        ``needs_model`` is set), or one model per arm for a batch.
    """

    name = "oracle"
    learns = False
    online = False
    needs_model = True

    def __init__(self, *, model, **kw) -> None:
        models = list(model) if isinstance(model, (list, tuple)) else [model]
        if not all(hasattr(m, "step_inverse_dynamics") for m in models):
            raise ConfigError("OracleFeedforward needs an ArmModel (with inverse_dynamics)")
        super().__init__(**kw)
        if len(models) not in (1, self.n_arms):
            raise ConfigError(f"the oracle needs one model or one per arm ({self.n_arms}), got {len(models)}")
        self._models = models

    def prepare(self, reference, *, learn):
        s = reference.sampled
        plan = np.empty((reference.n_steps, self.n_arms, 2))
        for j, m in enumerate(self._models):
            plan[:, j] = m.step_inverse_dynamics(reference.q, s.qd, s.qdd)
        if len(self._models) == 1:
            plan[:] = plan[:, :1]
        self._plan = plan
        return super().prepare(reference, learn=learn)

    def static_plan(self):
        return self._plan

    def u_ff(self, k):
        return self._plan[k]

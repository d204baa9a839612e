"""Gymnasium environments of the arm: bring your own agent to the same arm and task.

- :class:`TwoLinkWriteEnv` — the two-link arm writing a character (default "8") or
  drawing an ellipse, one trial per episode, joint torques in, measured q, qd and a
  reference preview out, minus the pen error as the reward (see :mod:`fel_mj.gym.env`).
- :class:`TwoLinkWriteVectorEnv` — N copies in one ``mujoco.batch.Batch`` (a native
  vector env, :mod:`fel_mj.gym.vector`), the registered vector entry point.

Importing this package registers it as :data:`ENV_ID`::

    import gymnasium, fel_mj.gym
    env = gymnasium.make("fel_mj/TwoLinkWrite-v0", task="8", frame_skip=1)
    envs = gymnasium.make_vec("fel_mj/TwoLinkWrite-v0", num_envs=32)     # the batched engine

This room sits beside :mod:`fel_mj.record`: it imports :mod:`fel_mj.arm` (and
gymnasium), never mcap, rerun or :mod:`fel_mj.record`; nothing below imports it.
Needs the optional extra ``gym`` (``pip install fel_mj[gym]``).
"""

import gymnasium

from fel_mj.gym.env import DEFAULT_PREVIEW, TwoLinkWriteEnv
from fel_mj.gym.vector import TwoLinkWriteVectorEnv

__all__ = ["TwoLinkWriteEnv", "TwoLinkWriteVectorEnv", "ENV_ID", "DEFAULT_PREVIEW"]

#: The registered id of :class:`TwoLinkWriteEnv`.
ENV_ID = "fel_mj/TwoLinkWrite-v0"

if ENV_ID not in gymnasium.registry:  # importing twice (or a reload) must not re-register
    # The entry point puts the env under a TimeLimit of its own episode length (it depends on the task
    # and frame_skip, so the registry holds none); the vector entry point is the batched engine's.
    gymnasium.register(id=ENV_ID, entry_point="fel_mj.gym.env:make_env",
                       vector_entry_point="fel_mj.gym.vector:TwoLinkWriteVectorEnv")

"""fel_mj: a testbed for feedback error learning (FEL).

Three rooms, arrows one way (see README, "Architecture"):

- :mod:`fel_mj.lti`    the papers' math; never imports mujoco, mcap or rerun;
- :mod:`fel_mj.arm`    the MuJoCo two-link arm, references, controllers, trial loop;
- :mod:`fel_mj.record` MCAP logs, Rerun live view and replay.
"""

from importlib.metadata import PackageNotFoundError, version as _version

from fel_mj.errors import FelError, FelValueError

try:
    __version__ = _version("fel_mj")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["FelError", "FelValueError", "__version__"]

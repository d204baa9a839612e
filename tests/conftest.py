"""Shared test setup: headless rendering and plotting, never a viewer."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("MPLBACKEND", "Agg")

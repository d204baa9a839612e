"""The LTI FEL core: the math of the three papers in ../shared/seeds.

This subpackage never imports mujoco, mcap or rerun.
"""

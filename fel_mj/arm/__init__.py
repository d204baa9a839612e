"""The MuJoCo two-link arm: model, kinematics, references, controllers, trial loop.

This subpackage never imports mcap or rerun.
"""

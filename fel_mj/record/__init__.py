"""Recording and viewing: MCAP logs, URDF from the MJCF, Rerun live view and replay."""

"""Backends: one interface (``base.Backend``) for the simulator and the real rig."""

"""Application code: the ``qpflip`` command, simulated episodes (Tables I and II), the safety stress
tool, plots, progress and timing tables. Nothing in the library imports it.
"""

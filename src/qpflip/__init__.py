"""qpflip: tactile/visual page flipping and shaping as a per-cycle QP servo.

Implements Guo, Jiang, Liu, "Deformation Control of a Deformable Object Based on Visual and
Tactile Feedback" with the paper's end-effector PID servo replaced by a joint-velocity QP
under joint limits.
"""

__version__ = "0.1.0"

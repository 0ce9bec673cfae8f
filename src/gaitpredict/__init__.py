"""gaitpredict: predictive gait simulation by forward physics and CMA-ES over reference curves."""

import os

# Offscreen rendering needs the GL backend chosen before MuJoCo is first imported; EGL works
# headless (set MUJOCO_GL=osmesa to use OSMesa instead).
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

"""hilgait: evolve legged-robot gaits directly on a supported biped on a hub.

The paper's gait controller (gait/), a PyBullet twin of the rig (sim_twin/),
the AX-18 hardware layer (robot/), hub odometry (robot/, calibration/), the
optimizers (optimizer/) and the trial runner (trials/).
"""

__version__ = "0.1.0"

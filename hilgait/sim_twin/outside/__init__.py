"""The outside rig: a hub rig on another engine (MuJoCo) with models the twin does not have, for benchmarks and dry runs.

The twin (``sim_twin.twin``, ``physics``, ``rig``, ``fit``) never imports it:
it is the "reality" the twin is measured against, outside the twin's model
class (docs/twin.md, "The outside rig"). ``spec`` holds its constants (a
reality file with ``engine = "mujoco"``), ``mjcf`` builds the model from the
morphology's geometry, ``servo`` is its servo law, ``robot`` the
``OutsideRobot`` that the trial loop, ``TwinRig`` (the virtual bus) and the
fast reality evaluator walk. MuJoCo is an optional extra (``hilgait[outside]``),
imported when an ``OutsideRobot`` is built.
"""

"""The MuJoCo twin: a two-arm scene generated from the arm descriptions, servo-like actuators,
the ``mujoco`` backend, offscreen video and stills, and the live viewer.

Importing this package first chooses MuJoCo's OpenGL platform (:mod:`hs_robot.sim.gl`), because
MuJoCo reads ``MUJOCO_GL`` once, when it is imported; every submodule imports ``mujoco`` only
after this package's ``__init__`` has run.
"""

from hs_robot.sim import gl as gl  # must run before any submodule imports mujoco

"""The MuJoCo twin: generated two-arm scene, servo-like actuators, backend, video and viewer.

The scene is generated from the arm descriptions; the ``mujoco`` backend drives it, and it renders
offscreen video and stills or shows in the live viewer.

Importing this package first chooses MuJoCo's OpenGL platform (:mod:`hs_robot.sim.gl`), because
MuJoCo reads ``MUJOCO_GL`` once, when it is imported; every submodule imports ``mujoco`` only
after this package's ``__init__`` has run.
"""

from hs_robot.sim import gl as gl  # must run before any submodule imports mujoco

"""The recorder: measured hand and elbow points computed from the recorded joints."""

from __future__ import annotations

import numpy as np

from hs_robot.handshake.run import HandshakeSettings
from hs_robot.recording import Recorder


def test_hand_and_elbow_points_are_the_forward_kinematics_of_each_measured_frame() -> None:
    """``hand_m`` and ``elbow_m`` equal ArmModel.chain of every frame's measured joints."""
    left, right = HandshakeSettings().characters()
    arms = {left.name: left.arm, right.name: right.arm}
    rec = Recorder(arms)
    rng = np.random.default_rng(3)
    frames = []
    for i in range(25):
        q = {name: rng.uniform(arm.limits[:, 0], arm.limits[:, 1]) for name, arm in arms.items()}
        frames.append(q)
        rec.add(i / 60, q, q, None, None, None, 100.0)
    out = rec.arrays()
    for name, arm in arms.items():
        ei = arm.joint_names.index(arm.description.elbow_joint)
        for i, q in enumerate(frames):
            c = arm.chain(q[name])
            np.testing.assert_allclose(out[f"{name}/hand_m"][i], c.hand, atol=1e-12)
            np.testing.assert_allclose(out[f"{name}/elbow_m"][i], c.positions[ei], atol=1e-12)


def test_an_empty_recording_has_empty_point_series() -> None:
    """A recorder without frames still gives (0, 3) hand and elbow series."""
    left, right = HandshakeSettings().characters()
    out = Recorder({left.name: left.arm, right.name: right.arm}).arrays()
    assert out["left/hand_m"].shape == (0, 3) and out["right/elbow_m"].shape == (0, 3)

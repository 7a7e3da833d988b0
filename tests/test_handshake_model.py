"""The handshake model of section 4.3: contact point, shake vector, hand orientation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hs_robot.controllers import HandTarget
from hs_robot.errors import InteractionError
from hs_robot.handshake.character import Character, facing_pair
from hs_robot.handshake.model import (
    contact_weight,
    grip_target,
    plan_handshake,
    shake_vector,
)


def test_contact_weight_equal_dominance_is_midpoint() -> None:
    """Equal dominance puts the contact halfway between the characters."""
    assert contact_weight(0.3, 0.3, 0.25) == pytest.approx(0.5)


def test_contact_weight_moves_toward_less_dominant() -> None:
    """A more dominant left character pushes the contact toward the right one, monotonically."""
    ws = [contact_weight(d, 0.5, 0.25) for d in np.linspace(0, 1, 11)]
    assert all(b > a for a, b in itertools.pairwise(ws))
    assert contact_weight(0.8, 0.2, 0.25) > 0.5 > contact_weight(0.2, 0.8, 0.25)


def test_default_plan_is_symmetric() -> None:
    """Two equal default arms 0.40 m apart meet on the midpoint at shoulder height."""
    left, right = facing_pair()
    plan = plan_handshake(left, right)
    assert plan.weight == pytest.approx(0.5)
    np.testing.assert_allclose(plan.contact, [0.0, 0.0, left.arm.shoulder[2]], atol=1e-9)


def test_dominance_moves_contact_monotonically() -> None:
    """Raising the left character's dominance moves the contact toward the right character."""
    xs = []
    for d in (0.0, 0.25, 0.5, 0.75, 1.0):
        left, right = facing_pair(dominance=(d, 0.5))
        xs.append(plan_handshake(left, right).contact[0])
    assert all(b > a for a, b in itertools.pairwise(xs)), xs


def test_shake_vector_length_and_direction() -> None:
    """The shake is 35 % of the elbow distance, perpendicular to the elbow line, in the
    vertical plane that contains it."""
    el, er = np.array([-0.15, 0.02, 0.20]), np.array([0.16, -0.01, 0.23])
    s = shake_vector(el, er, 0.35)
    e = er - el
    assert np.linalg.norm(s) == pytest.approx(0.35 * np.linalg.norm(e))
    assert abs(s @ e) < 1e-12
    side = np.cross([0.0, 0.0, 1.0], e)  # normal of the vertical plane containing e
    assert abs(s @ side) < 1e-12
    assert s[2] > 0


def test_shake_vector_vertical_elbow_line_raises() -> None:
    """A vertical elbow line leaves no perpendicular direction in a vertical plane."""
    with pytest.raises(InteractionError):
        shake_vector([0, 0, 0], [0, 0, 1], 0.35)


@pytest.mark.parametrize("yaw", [0.0, 0.4, math.pi])
def test_grip_target_palm_touches_contact(yaw: float) -> None:
    """The palm surface (anchor + half thickness along the normal) lies on the contact; the
    palm is vertical and the fingers horizontal, pointing away from the base."""
    ch = Character.build("a", (0.1, -0.2, 0.0), yaw)
    c = ch.arm.shoulder + 0.2 * ch.arm.forward_dir() + np.array([0.01, 0.02, 0.0])
    t = grip_target(ch.arm, c)
    assert t.normal is not None and t.finger is not None
    np.testing.assert_allclose(t.position + 0.5 * ch.arm.palm_thickness * t.normal, c,
                               atol=1e-9)
    assert abs(t.normal[2]) < 1e-12 and abs(t.finger[2]) < 1e-12
    assert abs(t.normal @ t.finger) < 1e-12
    d = t.position[:2] - ch.arm.base_position[:2]
    np.testing.assert_allclose(t.finger[:2], d / np.linalg.norm(d), atol=1e-9)


def test_facing_palms_are_antiparallel_in_the_default_scene() -> None:
    """In the symmetric scene the two palm normals face each other exactly."""
    left, right = facing_pair()
    plan = plan_handshake(left, right)
    nl, nr = plan.targets["left"].normal, plan.targets["right"].normal
    assert nl is not None and nr is not None
    np.testing.assert_allclose(nl, -nr, atol=1e-9)


def test_no_common_reach_fails_before_moving_with_reason() -> None:
    """Arms too far apart: an InteractionError saying how far apart and how far they reach."""
    left, right = facing_pair(1.0)
    with pytest.raises(InteractionError, match=r"1\.00 m apart.*reaches sum to 0\.70 m"):
        plan_handshake(left, right)


def test_plan_reaches_contact_and_both_shake_ends() -> None:
    """The planned joint angles put both hands on their grip targets, at the contact and at
    both ends of the shake (palm normal and pitched finger as planned), and the shake is 35 %
    of the elbow distance at its lowest point."""
    left, right = facing_pair(0.45, scales=(0.9, 1.1))
    plan = plan_handshake(left, right)
    for ch in (left, right):
        t = plan.targets[ch.name]
        hand = ch.arm.fk(plan.q_contact[ch.name]).hand
        assert np.linalg.norm(hand - t.position) < 1e-3
        assert ch.arm.within_limits(plan.q_contact[ch.name])
        low, high = plan.q_shake[ch.name]
        for q, sign in ((low, -0.5), (high, 0.5)):
            pose = ch.arm.fk(q)
            assert np.linalg.norm(pose.hand - (t.position + sign * plan.shake)) < 1e-3
            assert np.linalg.norm(pose.palm_normal - t.normal) < 0.02
            assert ch.arm.within_limits(q)
        np.testing.assert_allclose(ch.arm.fk(low).elbow, plan.elbows_low[ch.name], atol=1e-9)
    assert plan.shake_ratio == pytest.approx(0.35, rel=1e-3)


def test_grip_target_is_grip_targets_of_one_row() -> None:
    """grip_target (one row in plain floats) gives the vectorised grip_targets' floats, through
    the same HandTarget, for either arm of a turned and scaled pair and random contacts."""
    from hs_robot.handshake.model import grip_targets

    rng = np.random.default_rng(0)
    left, right = facing_pair(0.45, scales=(0.8, 1.3))
    for arm in (left.arm, right.arm):
        for c in rng.normal(0.0, 0.3, (200, 3)):
            anchor, normal, finger = grip_targets(
                arm.base_position[None], arm.forward_dir()[None],
                np.array([0.5 * arm.palm_thickness]), c[None])
            ref = HandTarget(position=anchor[0], normal=normal[0], finger=finger[0])
            got = grip_target(arm, c)
            for f in ("position", "normal", "finger"):
                assert getattr(got, f).tolist() == getattr(ref, f).tolist()

"""Arm model: forward kinematics, Jacobians and arm-description loading."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hs_robot.arm import DEFAULT_ARM_FILE, ArmDescription, ArmModel, load_arm
from hs_robot.errors import ConfigError

ARM = ArmModel.default()
RNG_SEEDS = range(8)


def random_q(arm: ArmModel, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(arm.limits[:, 0], arm.limits[:, 1])


def tilted_arm() -> ArmModel:
    """The default arm with a wrist axis that is no coordinate axis, mounted and scaled."""
    d = ArmDescription.default()
    joints = list(d.joints)
    a = (0.0, 0.6, 0.8)
    joints[3] = replace(joints[3], axis=a)
    d = replace(d, joints=tuple(joints))
    return ArmModel(d.with_mounting((0.3, -0.2, 0.05), 0.7).with_scale(1.3))


ARMS = {"default": ARM, "tilted": tilted_arm()}


# --- forward kinematics --------------------------------------------------------------------------
def test_zero_pose_hand_by_hand() -> None:
    """All zeros: the arm points along +x, hand at 0.115 + 0.12 + 0.035 + 0.08 m, 0.10 m up."""
    pose = ARM.fk(np.zeros(5))
    np.testing.assert_allclose(pose.hand, [0.35, 0.0, 0.10], atol=1e-12)
    np.testing.assert_allclose(pose.elbow, [0.115, 0.0, 0.10], atol=1e-12)
    np.testing.assert_allclose(pose.shoulder, [0.0, 0.0, 0.10], atol=1e-12)
    np.testing.assert_allclose(pose.palm_normal, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.finger, [1.0, 0.0, 0.0], atol=1e-12)


def test_pan_quarter_turn_rotates_hand_to_plus_y() -> None:
    """A +90 degree pan turns the stretched arm from +x to +y (counter-clockwise about z)."""
    pose = ARM.fk([math.pi / 2, 0, 0, 0, 0])
    np.testing.assert_allclose(pose.hand, [0.0, 0.35, 0.10], atol=1e-12)
    np.testing.assert_allclose(pose.finger, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.palm_normal, [-1.0, 0.0, 0.0], atol=1e-12)


def test_lift_quarter_turn_points_arm_up() -> None:
    """shoulder_lift = +90 degrees raises the stretched arm straight up from the shoulder."""
    pose = ARM.fk([0, math.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(pose.hand, [0.0, 0.0, 0.10 + 0.35], atol=1e-12)
    np.testing.assert_allclose(pose.elbow, [0.0, 0.0, 0.10 + 0.115], atol=1e-12)


def test_elbow_flex_folds_forearm_down() -> None:
    """elbow_flex = +90 degrees drops the forearm straight down from the elbow."""
    pose = ARM.fk([0, 0, math.pi / 2, 0, 0])
    np.testing.assert_allclose(pose.elbow, [0.115, 0.0, 0.10], atol=1e-12)
    np.testing.assert_allclose(pose.hand, [0.115, 0.0, 0.10 - 0.235], atol=1e-12)


def test_wrist_roll_turns_palm_not_hand() -> None:
    """A roll about the forearm moves the palm normal (y to z) but not the grip anchor."""
    pose = ARM.fk([0, 0, 0, 0, math.pi / 2])
    np.testing.assert_allclose(pose.hand, [0.35, 0.0, 0.10], atol=1e-12)
    np.testing.assert_allclose(pose.palm_normal, [0.0, 0.0, 1.0], atol=1e-12)


def test_mounting_and_scale() -> None:
    """Scale multiplies every length; the mounting yaw and position move the whole arm."""
    d = ArmDescription.default().with_mounting((1.0, 2.0, 0.0), math.pi / 2).with_scale(2.0)
    arm = ArmModel(d)
    pose = arm.fk(np.zeros(5))
    # Stretched: 0.70 m ahead along the mounted +x (world +y), shoulder 0.20 m up.
    np.testing.assert_allclose(pose.hand, [1.0, 2.7, 0.2], atol=1e-12)
    np.testing.assert_allclose(pose.elbow, [1.0, 2.23, 0.2], atol=1e-12)
    np.testing.assert_allclose(arm.forward_dir(), [0.0, 1.0, 0.0], atol=1e-12)
    assert arm.reach == pytest.approx(0.70)
    assert arm.palm_thickness == pytest.approx(0.04)


def test_reach_and_home() -> None:
    """The default reach is 0.35 m and the home pose rests the hand low in front of the base."""
    assert ARM.reach == pytest.approx(0.35)
    hand = ARM.neutral_hand()
    assert 0.10 < math.hypot(hand[0], hand[1]) < 0.25 and 0.0 < hand[2] < 0.15
    assert ARM.within_limits(ARM.home)


@pytest.mark.parametrize("which", list(ARMS))
@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_float_chain_matches_numpy_fk(which: str, seed: int) -> None:
    """The float hot path (specialised per axis) agrees with the general matrix product."""
    arm = ARMS[which]
    q = random_q(arm, seed)
    c = arm.chain(q.tolist())
    pose = arm.fk(q)
    np.testing.assert_allclose(np.array(c.positions), pose.joint_positions, atol=1e-14)
    np.testing.assert_allclose(np.array(c.axes), pose.joint_axes, atol=1e-14)
    np.testing.assert_allclose(np.array(c.rotation).reshape(3, 3), pose.joint_rotations[-1],
                               atol=1e-14)
    np.testing.assert_allclose(c.hand, pose.hand, atol=1e-14)
    n, f = arm.hand_rotation_axes(c.rotation)
    np.testing.assert_allclose(n, pose.palm_normal, atol=1e-14)
    np.testing.assert_allclose(f, pose.finger, atol=1e-14)


@pytest.mark.parametrize("which", list(ARMS))
@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_rotations_are_orthonormal(which: str, seed: int) -> None:
    """Every joint frame is a proper rotation; the palm normal is perpendicular to the fingers."""
    pose = ARMS[which].fk(random_q(ARMS[which], seed))
    for r in pose.joint_rotations:
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
    assert abs(pose.palm_normal @ pose.finger) < 1e-12


# --- Jacobians -----------------------------------------------------------------------------------
def _fd(f, q: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for i in range(q.size):
        dq = np.zeros_like(q)
        dq[i] = h
        cols.append((f(q + dq) - f(q - dq)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("which", list(ARMS))
@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_position_jacobian_matches_finite_differences(which: str, seed: int) -> None:
    """d hand / d q equals central finite differences of the forward kinematics."""
    arm = ARMS[which]
    q = random_q(arm, seed)
    np.testing.assert_allclose(arm.jacobian(q), _fd(lambda x: arm.fk(x).hand, q), atol=1e-8)


@pytest.mark.parametrize("which", list(ARMS))
@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_palm_normal_jacobian_matches_finite_differences(which: str, seed: int) -> None:
    """d palm_normal / d q equals central finite differences."""
    arm = ARMS[which]
    q = random_q(arm, seed)
    np.testing.assert_allclose(arm.palm_normal_jacobian(q),
                               _fd(lambda x: arm.fk(x).palm_normal, q), atol=1e-8)


@pytest.mark.parametrize("which", list(ARMS))
@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_angular_jacobian_matches_finite_differences(which: str, seed: int) -> None:
    """Column i is the hand frame's angular velocity per unit rate of joint i (from dR R^T)."""
    arm = ARMS[which]
    q = random_q(arm, seed)
    r0 = arm.fk(q).joint_rotations[-1]
    h = 1e-6
    cols = []
    for i in range(arm.n):
        dq = np.zeros(arm.n)
        dq[i] = h
        d = (arm.fk(q + dq).joint_rotations[-1] - arm.fk(q - dq).joint_rotations[-1]) / (2 * h)
        w = d @ r0.T  # skew-symmetric [omega]_x
        cols.append([w[2, 1], w[0, 2], w[1, 0]])
    np.testing.assert_allclose(arm.angular_jacobian(q), np.array(cols).T, atol=1e-8)


def test_roll_does_not_move_the_grip_anchor() -> None:
    """The grip anchor lies on the wrist-roll axis, so its position Jacobian column is zero."""
    for seed in RNG_SEEDS:
        jac = ARM.jacobian(random_q(ARM, seed))
        np.testing.assert_allclose(jac[:, 4], 0.0, atol=1e-15)


# --- loading -------------------------------------------------------------------------------------
def _write(tmp_path: Path, old: str, new: str) -> Path:
    """The default file with the first line matching the regex ``old`` replaced by ``new``."""
    text = DEFAULT_ARM_FILE.read_text()
    bad, count = re.subn(old, new, text, count=1, flags=re.MULTILINE)
    assert count == 1
    p = tmp_path / "bad_arm.toml"
    p.write_text(bad)
    return p


def test_default_file_loads() -> None:
    """The embedded description loads and names the five positioning joints in order."""
    d = load_arm(DEFAULT_ARM_FILE)
    assert d.joint_names == ARM.joint_names
    assert ArmModel(d).limits.shape == (5, 2)


@pytest.mark.parametrize(
    ("old", "new", "field", "problem"),
    [
        (r"^max_speed = .*$", "max_speed = -1.0", "joint[0].max_speed", "(0, 100]"),
        (r"^limits = .*$", "limits = [2.0, -2.0]", "joint[0].limits", "must be <"),
        (r"^limits = \[-0.35, 2.0\].*$", "limits = [-0.35, 9.0]", "joint[1].limits[1]",
         "[-6.28319, 6.28319]"),
        (r"^scale = .*$", "scale = 0.0", "scale", "(0, 10]"),
        (r"^home = .*$", "home = [0.0, 2.5, 2.5, -0.4, 0.0]", "home[shoulder_lift]",
         "[-0.35, 2]"),
        (r"^palm_thickness = .*$", "palm_thickness = 2.0", "hand.palm_thickness", "(0, 1]"),
        (r"^axis = \[1.0, 0.0, 0.0\].*$", "axis = [0.0, 0.0, 0.0]", "joint[4].axis",
         "non-zero"),
        (r'^name = "elbow_flex"$', 'name = "knee"', "joint", "elbow_flex"),
    ],
)
def test_bad_file_error_names_file_field_and_range(tmp_path: Path, old: str, new: str,
                                                   field: str, problem: str) -> None:
    """A bad value is rejected with a ConfigError naming the file, the field and the valid range."""
    path = _write(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_arm(path)
    msg = str(info.value)
    assert str(path) in msg
    assert field in msg
    assert problem in msg


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    """Unparsable and missing files are ConfigErrors that name the file."""
    p = tmp_path / "broken.toml"
    p.write_text("name = [unclosed\n")
    with pytest.raises(ConfigError, match=r"broken\.toml.*TOML"):
        load_arm(p)
    with pytest.raises(ConfigError, match=r"nowhere\.toml.*not found"):
        load_arm(tmp_path / "nowhere.toml")

"""The generated forward kinematics (hs_robot.arm.unrolled) against the joint loop it replaces."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from hs_robot.arm import ArmDescription, ArmModel, Chain
from hs_robot.arm.model import _mul, _rot
from hs_robot.arm.unrolled import _factory, chain_source


def loop_chain(arm: ArmModel, q: list[float]) -> Chain:
    """The joint loop ArmModel.chain was before it was generated (the reference, verbatim)."""
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = arm._base_rot
    px, py, pz = arm._base_pos
    positions = []
    axes = []
    for ((ox, oy, oz), (x, y, z), kind, sg, okind), angle in zip(arm._chain_spec, q):
        if okind == 1:
            px += r0 * ox
            py += r3 * ox
            pz += r6 * ox
        elif okind == 3:
            px += r2 * oz
            py += r5 * oz
            pz += r8 * oz
        else:
            px += r0 * ox + r1 * oy + r2 * oz
            py += r3 * ox + r4 * oy + r5 * oz
            pz += r6 * ox + r7 * oy + r8 * oz
        positions.append((px, py, pz))
        c = math.cos(angle)
        if kind == 1:
            axes.append((sg * r0, sg * r3, sg * r6))
            s = sg * math.sin(angle)
            r1, r2 = r1 * c + r2 * s, r2 * c - r1 * s
            r4, r5 = r4 * c + r5 * s, r5 * c - r4 * s
            r7, r8 = r7 * c + r8 * s, r8 * c - r7 * s
        elif kind == 2:
            axes.append((sg * r1, sg * r4, sg * r7))
            s = sg * math.sin(angle)
            r0, r2 = r0 * c - r2 * s, r0 * s + r2 * c
            r3, r5 = r3 * c - r5 * s, r3 * s + r5 * c
            r6, r8 = r6 * c - r8 * s, r6 * s + r8 * c
        elif kind == 3:
            axes.append((sg * r2, sg * r5, sg * r8))
            s = sg * math.sin(angle)
            r0, r1 = r0 * c + r1 * s, r1 * c - r0 * s
            r3, r4 = r3 * c + r4 * s, r4 * c - r3 * s
            r6, r7 = r6 * c + r7 * s, r7 * c - r6 * s
        else:
            axes.append((r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z,
                         r6 * x + r7 * y + r8 * z))
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = _mul(
                (r0, r1, r2, r3, r4, r5, r6, r7, r8), _rot((x, y, z), float(angle)))
    ax, ay, az = arm._anchor
    hand = (px + r0 * ax + r1 * ay + r2 * az, py + r3 * ax + r4 * ay + r5 * az,
            pz + r6 * ax + r7 * ay + r8 * az)
    return Chain(positions, axes, (r0, r1, r2, r3, r4, r5, r6, r7, r8), hand)


def _variant(axes: dict[int, tuple[float, float, float]] | None = None,
             origins: dict[int, tuple[float, float, float]] | None = None,
             mounting: tuple[tuple[float, float, float], float] | None = None,
             scale: float = 1.0) -> ArmModel:
    d = ArmDescription.default()
    joints = list(d.joints)
    for i, a in (axes or {}).items():
        joints[i] = replace(joints[i], axis=a)
    for i, o in (origins or {}).items():
        joints[i] = replace(joints[i], origin=o)
    d = replace(d, joints=tuple(joints))
    if mounting is not None:
        d = d.with_mounting(*mounting)
    return ArmModel(d.with_scale(scale))


ARMS = {
    "default": ArmModel.default(),
    "mounted_facing": _variant(mounting=((0.4, 0.0, 0.0), math.pi)),
    "mounted_scaled": _variant(mounting=((0.3, -0.2, 0.05), 0.7), scale=1.3),
    "small": _variant(scale=0.6),
    # Every kind of joint: a general axis, negative coordinate axes, a general offset.
    "general": _variant(axes={3: (0.0, 0.6, 0.8), 0: (0.0, 0.0, -1.0), 4: (-1.0, 0.0, 0.0)},
                        origins={2: (0.1, 0.02, -0.03), 4: (0.0, 0.0, 0.04)},
                        mounting=((-0.1, 0.25, 0.1), -2.1), scale=1.7),
}


def _random_q(arm: ArmModel, seed: int, count: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # Beyond the limits too: forward kinematics does not care about them.
    return rng.uniform(-math.pi, math.pi, size=(count, arm.n))


@pytest.mark.parametrize("which", list(ARMS))
def test_generated_chain_is_the_joint_loop_float_for_float(which: str) -> None:
    """At 200 random configurations every output of the generated chain equals the loop's."""
    arm = ARMS[which]
    for q in _random_q(arm, 11, 200):
        assert arm.chain(q.tolist()) == loop_chain(arm, q.tolist())
        assert arm.chain(q) == loop_chain(arm, q.tolist())  # an array gives the same floats


@pytest.mark.parametrize("which", list(ARMS))
def test_generated_hand_is_the_chains_hand(which: str) -> None:
    """hand_at (the chain without the joints' frames) gives the chain's hand float for float."""
    arm = ARMS[which]
    for q in _random_q(arm, 12, 200):
        assert arm.hand_at(q.tolist()) == arm.chain(q.tolist()).hand
        assert arm.hand_at(q) == arm.chain(q).hand


@pytest.mark.parametrize("which", list(ARMS))
def test_generated_chain_agrees_with_fk_batch(which: str) -> None:
    """The generated chain and the vectorised fk_batch agree within 1e-12 on 100 poses."""
    arm = ARMS[which]
    q = _random_q(arm, 5, 100)
    b = arm.fk_batch(q)
    for i, qi in enumerate(q):
        c = arm.chain(qi)
        np.testing.assert_allclose(np.array(c.positions), b.joint_positions[i], atol=1e-12)
        np.testing.assert_allclose(np.array(c.axes), b.joint_axes[i], atol=1e-12)
        np.testing.assert_allclose(np.array(c.rotation).reshape(3, 3), b.rotation[i],
                                   atol=1e-12)
        np.testing.assert_allclose(c.hand, b.hand[i], atol=1e-12)


def test_general_arm_exercises_every_branch() -> None:
    """The 'general' variant's code has a general axis, a negated axis and a general offset."""
    arm = ARMS["general"]
    kinds = {(kind, sg, okind) for _, _, kind, sg, okind in arm._chain_spec}
    assert any(k == 0 for k, _, _ in kinds)
    assert any(sg == -1.0 for _, sg, _ in kinds)
    assert any(o == 0 for _, _, o in kinds)
    source, _ = chain_source([(k, s, o) for _, _, k, s, o in arm._chain_spec])
    assert "_mul(" in source and "= (-r" in source


def test_arms_of_one_structure_share_the_compiled_code() -> None:
    """Arms differing only in size and mounting reuse the compiled factories (chain, hand)."""
    ArmModel(ArmDescription.default())
    before = _factory.cache_info()
    arm = _variant(mounting=((1.5, -0.5, 0.2), 0.3), scale=2.5)
    after = _factory.cache_info()
    assert after.misses == before.misses and after.hits == before.hits + 2  # chain, hand_at
    assert arm.chain([0.0] * arm.n).hand == pytest.approx((1.5 + 2.5 * 0.35 * math.cos(0.3),
                                                           -0.5 + 2.5 * 0.35 * math.sin(0.3),
                                                           0.2 + 2.5 * 0.10))


def test_pickled_arm_gets_its_chain_back() -> None:
    """An arm survives pickling (sweep workers) with a working generated chain."""
    arm = ARMS["general"]
    back = pickle.loads(pickle.dumps(arm))
    q = [0.1, -0.2, 0.3, -0.4, 0.5]
    assert back.chain(q) == arm.chain(q)
    assert back.hand_at(q) == arm.hand_at(q)


def test_wrong_number_of_angles_is_refused() -> None:
    """The generated chain takes exactly n angles (the loop silently dropped the rest)."""
    arm = ARMS["default"]
    with pytest.raises(ValueError):
        arm.chain([0.0] * (arm.n + 1))
    with pytest.raises(ValueError):
        arm.chain([0.0] * (arm.n - 1))

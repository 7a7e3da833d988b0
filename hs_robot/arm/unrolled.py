"""Forward kinematics generated once per arm: the chain unrolled into straight-line float code.

:meth:`hs_robot.arm.model.ArmModel.chain` runs several times in every controller step. Written as a
loop over the joints, most of its time goes to the interpreter (the loop, unpacking each joint's
spec, choosing the branch of its axis) rather than to the arithmetic. An arm's chain is fixed at
load time, so :func:`unrolled_chain` writes the loop out for it: one block per joint, its offset
and axis as literals, the branch chosen once, a sign of -1 as a negation. The operations and their
order are those of the loop (in :mod:`hs_robot.arm.model`), so the results are the same floats.

The source depends only on the chain's structure (each joint's axis kind and sign, and whether its
offset lies along one axis): it is compiled once per structure, and each arm binds its own
constants (offsets, axes, base pose, grip anchor) as closure variables, so building arms of new
sizes or mountings (a sweep builds two per point) costs no compilation.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

#: (offset, axis, axis kind 0-3, axis sign, offset kind 0/1/3) per joint; see model._axis_kind
#: and model._offset_kind.
JointSpec = tuple[tuple[float, float, float], tuple[float, float, float], int, float, int]


def _signed(sg: float, name: str) -> str:
    """``sg * name`` for sg = +-1: the same float as the product (a negation is exact)."""
    return name if sg == 1.0 else f"-{name}"


def chain_source(structure: Sequence[tuple[int, float, int]], hand_only: bool = False
                 ) -> tuple[str, int]:
    """Python source of a factory ``make(k)`` returning ``chain(q)`` for one arm structure.

    ``structure`` is (axis kind, axis sign, offset kind) per joint. The arm's constants (base
    rotation and position, the offsets, general axes and the grip anchor) are the factory's
    tuple ``k``, unpacked into closure variables, so the code depends on the structure only.
    With ``hand_only`` the function returns the hand position alone (the same floats: the
    joints' positions and axes are only left out of the result).

    Returns:
        (the source, how many constants ``k`` holds).
    """
    n = len(structure)
    body: list[str] = []
    add = body.append
    consts: list[str] = []

    def const(name: str) -> str:
        consts.append(name)
        return name

    add("    def chain(q):")
    add("        if type(q) is _ndarray:")
    add("            q = q.tolist()")
    add(f"        {', '.join(f'q{i}' for i in range(n))}{',' if n == 1 else ''} = q")
    add("        r0, r1, r2, r3, r4, r5, r6, r7, r8 = "
        + ", ".join(const(f"B{j}") for j in range(9)))
    add(f"        px, py, pz = {const('BX')}, {const('BY')}, {const('BZ')}")
    pos: list[str] = []
    axes: list[str] = []
    for i, (kind, sg, okind) in enumerate(structure):
        if okind == 1:
            o = const(f"OX{i}")
            add(f"        px += r0 * {o}; py += r3 * {o}; pz += r6 * {o}")
        elif okind == 3:
            o = const(f"OZ{i}")
            add(f"        px += r2 * {o}; py += r5 * {o}; pz += r8 * {o}")
        else:
            a, b, c = const(f"OX{i}"), const(f"OY{i}"), const(f"OZ{i}")
            add(f"        px += r0 * {a} + r1 * {b} + r2 * {c}")
            add(f"        py += r3 * {a} + r4 * {b} + r5 * {c}")
            add(f"        pz += r6 * {a} + r7 * {b} + r8 * {c}")
        if not hand_only:
            add(f"        p{i} = (px, py, pz)")
        pos.append(f"p{i}")
        add(f"        c = _cos(q{i})")
        if kind == 0:
            x, y, z = const(f"WX{i}"), const(f"WY{i}"), const(f"WZ{i}")
            if not hand_only:
                add(f"        a{i} = (r0 * {x} + r1 * {y} + r2 * {z},"
                    f" r3 * {x} + r4 * {y} + r5 * {z}, r6 * {x} + r7 * {y} + r8 * {z})")
            add("        r0, r1, r2, r3, r4, r5, r6, r7, r8 = _mul("
                f"(r0, r1, r2, r3, r4, r5, r6, r7, r8), _rot(({x}, {y}, {z}), float(q{i})))")
        else:
            # The two columns a rotation about this coordinate axis mixes (as in the loop).
            u, v, w = {1: ("r0", "r3", "r6"), 2: ("r1", "r4", "r7"), 3: ("r2", "r5", "r8")}[kind]
            if not hand_only:
                add(f"        a{i} = ({_signed(sg, u)}, {_signed(sg, v)}, {_signed(sg, w)})")
            add(f"        s = {_signed(sg, f'_sin(q{i})')}")
            add({1: "        r1, r2 = r1 * c + r2 * s, r2 * c - r1 * s\n"
                    "        r4, r5 = r4 * c + r5 * s, r5 * c - r4 * s\n"
                    "        r7, r8 = r7 * c + r8 * s, r8 * c - r7 * s",
                 2: "        r0, r2 = r0 * c - r2 * s, r0 * s + r2 * c\n"
                    "        r3, r5 = r3 * c - r5 * s, r3 * s + r5 * c\n"
                    "        r6, r8 = r6 * c - r8 * s, r6 * s + r8 * c",
                 3: "        r0, r1 = r0 * c + r1 * s, r1 * c - r0 * s\n"
                    "        r3, r4 = r3 * c + r4 * s, r4 * c - r3 * s\n"
                    "        r6, r7 = r6 * c + r7 * s, r7 * c - r6 * s"}[kind])
        axes.append(f"a{i}")
    ax, ay, az = const("AX"), const("AY"), const("AZ")
    add(f"        hand = (px + r0 * {ax} + r1 * {ay} + r2 * {az}, py + r3 * {ax} + r4 * {ay}"
        f" + r5 * {az}, pz + r6 * {ax} + r7 * {ay} + r8 * {az})")
    if hand_only:
        add("        return hand")
    else:
        add(f"        return _Chain([{', '.join(pos)}], [{', '.join(axes)}],"
            " (r0, r1, r2, r3, r4, r5, r6, r7, r8), hand)")
    add("    return chain")
    head = ["def make(k):", f"    {', '.join(consts)} = k"]
    return "\n".join(head + body) + "\n", len(consts)


def constants(base_rot: Sequence[float], base_pos: Sequence[float],
              spec: Sequence[JointSpec], anchor: Sequence[float]) -> tuple[float, ...]:
    """The arm's constants in the order :func:`chain_source` names them."""
    out = [*base_rot, *base_pos]
    for (ox, oy, oz), (x, y, z), kind, _, okind in spec:
        out.extend((ox,) if okind == 1 else (oz,) if okind == 3 else (ox, oy, oz))
        if kind == 0:
            out.extend((x, y, z))
    out.extend(anchor)
    return tuple(float(v) for v in out)


@functools.lru_cache(maxsize=64)
def _factory(structure: tuple[tuple[int, float, int], ...], helpers: tuple[tuple[str, Any], ...],
             hand_only: bool = False) -> tuple[Callable[[tuple[float, ...]], Any], int]:
    """The compiled factory of one structure (few distinct ones: the joints' axis kinds)."""
    source, count = chain_source(structure, hand_only)
    namespace: dict[str, Any] = {"_cos": math.cos, "_sin": math.sin,
                                 **dict(helpers)}
    # The source is written above from the structure's small integers and signs only: no text
    # of a description ever reaches it (the constants are bound as values by ``make``).
    exec(compile(source, "<hs_robot.arm.unrolled>", "exec"), namespace)
    return namespace["make"], count


def unrolled_chain(base_rot: Sequence[float], base_pos: Sequence[float],
                   spec: Sequence[JointSpec], anchor: Sequence[float],
                   helpers: Mapping[str, Any], hand_only: bool = False) -> Callable[[Any], Any]:
    """``chain(q)`` for one arm, generated (see the module docstring).

    With ``hand_only``, ``hand(q)``: the chain's hand position alone (a controller's last
    forward kinematics of a step needs no more), the same floats for less.

    Args:
        base_rot: the base's rotation, row-major (9 floats).
        base_pos: the base's position [m].
        spec: per joint (scaled offset [m], unit axis, axis kind 0-3, sign, offset kind 0/1/3).
        anchor: the scaled grip anchor in the last joint's frame [m].
        helpers: the names the code calls: ``_Chain`` (the result type), ``_mul`` and ``_rot``
            (a joint about a general axis), ``_ndarray`` (turned into a list first).
        hand_only: generate ``hand(q)`` instead (see above).

    Returns:
        A function of exactly n joint angles (a sequence or an array) returning a Chain (or,
        with ``hand_only``, the hand position).
    """
    structure = tuple((kind, sg, okind) for _, _, kind, sg, okind in spec)
    make, count = _factory(structure, tuple(sorted(helpers.items())), hand_only)
    k = constants(base_rot, base_pos, spec, anchor)
    if len(k) != count:  # a mismatch of chain_source and constants: a bug, never data
        raise AssertionError(f"unrolled_chain: {len(k)} constants for {count} names")
    fn: Callable[[Any], Any] = make(k)
    return fn

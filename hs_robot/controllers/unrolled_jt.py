"""JT's oriented iteration generated per joint count: the joint loops written out.

An oriented JT step (:meth:`~hs_robot.controllers.task_priority.TaskPrioritySolver.
_oriented_step`: the position step by conjugate transpose steps, then Buss's transpose step for
the hand directions in its null space) runs once per arm per frame. Written as loops over the
joints, a good part of its time goes to the interpreter (the loops, packing and unpacking each
joint's column); as with the forward kinematics (:mod:`hs_robot.arm.unrolled`), an arm's joint
count is fixed, so :func:`jt_step` writes the loops out for it, one block per joint, and
compiles the source once per count.

The generated step covers the common case only, and says so by returning None otherwise: the
position step leaves the frame's box (the clamping loop decides), J1 is near singular or has
no null space, or the direction step pushes a joint resting on a bound. Its operations and
their order are those of the general step (:func:`~hs_robot.controllers.task_priority.
clamped_step` with JT's solve, :func:`~hs_robot.controllers.task_priority.
residual_direction_errors`, :func:`~hs_robot.controllers.task_priority.float_null_step` with
``damping2`` None and :func:`~hs_robot.controllers.frame.clip_step`), so where it answers it
gives the same floats (``tests/test_hot_paths.py`` checks it against the general step).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from hs_robot.arm.floatmath import conjugate_residual3, full_rank3, inverse3_sym

#: The generated function: (chain, q, lo, hi, e, dirs, dir_errs, scale, skip_sq, lam2, steps,
#: min_gain2, sigma2) -> the new iterate, or None where the general step must decide.
JTStep = Callable[..., "list[float] | None"]


def _sum(terms: list[str]) -> str:
    """``0.0 + t0 + t1 ...``: an accumulator from 0.0, added to left to right."""
    return " + ".join(["0.0", *terms])


def jt_step_source(n: int) -> str:
    """Python source of ``step(...)`` for an arm of ``n`` joints (see :data:`JTStep`)."""
    joints = range(n)
    lines: list[str] = []
    add = lines.append

    def unpack(names: list[str], value: str) -> None:
        add(f"    {', '.join(names)}{',' if n == 1 else ''} = {value}")

    add("def step(c, q, lo, hi, e, dirs, dir_errs, scale, skip_sq, lam2, steps, min_gain2,"
        " sigma2):")
    add("    hx, hy, hz = c.hand")
    unpack([f"(px{i}, py{i}, pz{i})" for i in joints], "c.positions")
    unpack([f"(wx{i}, wy{i}, wz{i})" for i in joints], "c.axes")
    unpack([f"q{i}" for i in joints], "q")
    unpack([f"lo{i}" for i in joints], "lo")
    unpack([f"hi{i}" for i in joints], "hi")
    # The position Jacobian's columns (position_columns) and their Gram matrix (gram3).
    for i in joints:
        add(f"    x{i} = wy{i} * (hz - pz{i}) - wz{i} * (hy - py{i})")
        add(f"    y{i} = wz{i} * (hx - px{i}) - wx{i} * (hz - pz{i})")
        add(f"    z{i} = wx{i} * (hy - py{i}) - wy{i} * (hx - px{i})")
    for name, (u, v) in (("a00", "xx"), ("a01", "xy"), ("a02", "xz"), ("a11", "yy"),
                         ("a12", "yz"), ("a22", "zz")):
        add(f"    {name} = {_sum([f'{u}{i} * {v}{i}' for i in joints])}")
    # JT's conjugate transpose steps; the iterate, which must stay in the box.
    add("    k0, k1, k2 = _cr3((a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2), e, steps,"
        " min_gain2)")
    for i in joints:
        add(f"    v{i} = q{i} + (x{i} * k0 + y{i} * k1 + z{i} * k2)")
        add(f"    if not lo{i} <= v{i} <= hi{i}:")
        add("        return None")
    # residual_direction_errors: the turn the position step gave the hand.
    for i in joints:
        add(f"    d{i} = v{i} - q{i}")
    for c in "xyz":
        add(f"    t{c} = {_sum([f'd{i} * w{c}{i}' for i in joints])}")
    add("    errs = []")
    add("    left_sq = 0.0")
    add("    for (dx, dy, dz), (ax, ay, az) in zip(dirs, dir_errs):")
    add("        rx = scale * ax - (ty * dz - tz * dy)")
    add("        ry = scale * ay - (tz * dx - tx * dz)")
    add("        rz = scale * az - (tx * dy - ty * dx)")
    add("        errs.append((rx, ry, rz))")
    add("        left_sq += rx * rx + ry * ry + rz * rz")
    add("    if left_sq <= skip_sq:")
    add(f"        return [{', '.join(f'v{i}' for i in joints)}]")
    if n <= 3:  # no null space: the general step returns the zero step
        add("    return None")
        return "\n".join(lines) + "\n"
    # The transpose step in the null space (float_null_step, damping2 None, every joint free).
    add("    gram = (a00, a01, a02, a11, a12, a22)")
    add("    if not _full_rank3(gram, sigma2):")
    add("        return None")
    add("    mx = my = mz = 0.0")
    add("    for (dx, dy, dz), (ex, ey, ez) in zip(dirs, errs):")
    add("        mx += dy * ez - dz * ey")
    add("        my += dz * ex - dx * ez")
    add("        mz += dx * ey - dy * ex")
    add("    i00, i01, i02, i11, i12, i22 = _inverse3_sym(gram)")
    for i in joints:
        add(f"    r{i} = wx{i} * mx + wy{i} * my + wz{i} * mz")
    for k, c in enumerate("xyz"):
        add(f"    b{k} = {_sum([f'{c}{i} * r{i}' for i in joints])}")
    add("    s0 = i00 * b0 + i01 * b1 + i02 * b2")
    add("    s1 = i01 * b0 + i11 * b1 + i12 * b2")
    add("    s2 = i02 * b0 + i12 * b1 + i22 * b2")
    for i in joints:
        add(f"    g{i} = r{i} - (x{i} * s0 + y{i} * s1 + z{i} * s2)")
    for c in "xyz":
        add(f"    u{c} = {_sum([f'g{i} * w{c}{i}' for i in joints])}")
    add("    vv = ev = 0.0")
    add("    for (dx, dy, dz), (ex, ey, ez) in zip(dirs, errs):")
    add("        px, py, pz = uy * dz - uz * dy, uz * dx - ux * dz, ux * dy - uy * dx")
    add("        vv += px * px + py * py + pz * pz")
    add("        ev += ex * px + ey * py + ez * pz")
    add("    alpha = ev / vv if vv > 1e-300 else 0.0")
    # Fit the whole step into the box (a joint blocked on a bound: the general step).
    add("    fit = 1.0")
    for i in joints:
        add(f"    s{i}_ = alpha * g{i}")
        add(f"    if s{i}_ > 0.0:")
        add(f"        if v{i} >= hi{i}:")
        add("            return None")
        add(f"        if v{i} + s{i}_ > hi{i}:")
        add(f"            fit = min(fit, (hi{i} - v{i}) / s{i}_)")
        add(f"    elif s{i}_ < 0.0:")
        add(f"        if v{i} <= lo{i}:")
        add("            return None")
        add(f"        if v{i} + s{i}_ < lo{i}:")
        add(f"            fit = min(fit, (v{i} - lo{i}) / -s{i}_)")
    # clip_step of the (scaled) step, its scale 1.0.
    add("    out = []")
    for i in joints:
        add(f"    x = v{i} + 1.0 * (s{i}_ if fit == 1.0 else fit * s{i}_)")
        add(f"    out.append(lo{i} if x < lo{i} else hi{i} if x > hi{i} else x)")
    add("    return out")
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=16)
def jt_step(n: int) -> JTStep:
    """The compiled step for ``n`` joints (see :func:`jt_step_source`)."""
    namespace: dict[str, Any] = {"_cr3": conjugate_residual3, "_full_rank3": full_rank3,
                                 "_inverse3_sym": inverse3_sym}
    # The source is written above from the joint count alone: no outside text reaches it.
    exec(compile(jt_step_source(n), f"<hs_robot.controllers.unrolled_jt:{n}>", "exec"),
         namespace)
    fn: JTStep = namespace["step"]
    return fn

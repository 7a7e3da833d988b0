"""The planner's damped null-space solve generated per size: its sums written out.

The float rows of :mod:`hs_robot.arm.batch_ik` (the planner solves one pair's targets a few rows
at a time) spend most of their time in one piece of the orientation step: with J2 the direction
task's k rows (n joints each), N the null-space projector and e the direction error, the damped
step solves (J2 N)^T (J2 N) + mu2 I for (J2 N)^T e, by Cholesky. Written as loops its time goes
to the interpreter; :func:`damped_solve` writes the sums out for one (n, k), compiles the source
once, and keeps the numpy path's operations and their order (each sum first term to last, then
:func:`~hs_robot.arm.batch_ik.cholesky_solve`'s factorisation and substitutions), so the floats are
the same (``tests/test_batch_ik.py`` checks the float rows against the numpy path).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

#: (rows of J2 (k lists of n), N (n lists of n), e (k), mu2) -> the step (n floats).
DampedSolve = Callable[..., list[float]]


def damped_solve_source(n: int, k: int) -> str:
    """Python source of ``solve(rows, nul, err, mu2)`` for n joints and k task rows."""
    lines: list[str] = []
    add = lines.append
    joints = range(n)

    def names(prefix: str, count: int) -> str:
        return ", ".join(f"{prefix}{i}" for i in range(count)) + ("," if count == 1 else "")

    add("def solve(rows, nul, err, mu2):")
    row_names = [f"({names(f'r{a}_', n)})" for a in range(k)]
    nul_names = [f"({names(f'n{m}_', n)})" for m in joints]
    add(f"    {', '.join(row_names)}{',' if k == 1 else ''} = rows")
    add(f"    {', '.join(nul_names)}{',' if n == 1 else ''} = nul")
    add(f"    {names('e', k)} = err")
    # J2 N, row a and column p: sum over m of J2[a][m] N[m][p].
    for a in range(k):
        for p in joints:
            add(f"    t{a}_{p} = {' + '.join(f'r{a}_{m} * n{m}_{p}' for m in joints)}")
    # Its Gram matrix's lower triangle plus mu2 I, and (J2 N)^T e: sums over the rows a.
    for i in joints:
        for j in range(i + 1):
            add(f"    g{i}_{j} = {' + '.join(f't{a}_{i} * t{a}_{j}' for a in range(k))}"
                f" + {'mu2' if i == j else '0.0'}")
        add(f"    b{i} = {' + '.join(f't{a}_{i} * e{a}' for a in range(k))}")
    # Cholesky, then the two substitutions (cholesky_solve's operations).
    for i in joints:
        for j in range(i + 1):
            s = f"g{i}_{j}" + "".join(f" - l{i}_{p} * l{j}_{p}" for p in range(j))
            add(f"    l{i}_{j} = _sqrt({s})" if i == j else f"    l{i}_{j} = ({s}) / l{j}_{j}")
    for i in joints:
        s = f"b{i}" + "".join(f" - l{i}_{p} * z{p}" for p in range(i))
        add(f"    z{i} = ({s}) / l{i}_{i}")
    for i in reversed(joints):
        s = f"z{i}" + "".join(f" - l{p}_{i} * y{p}" for p in range(i + 1, n))
        add(f"    y{i} = ({s}) / l{i}_{i}")
    add(f"    return [{', '.join(f'y{i}' for i in joints)}]")
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=32)
def damped_solve(n: int, k: int) -> DampedSolve:
    """The compiled solve for n joints and k task rows (see :func:`damped_solve_source`)."""
    namespace: dict[str, Any] = {"_sqrt": math.sqrt}
    # The source is written above from the two sizes alone: no outside text reaches it.
    exec(compile(damped_solve_source(n, k), f"<hs_robot.arm.unrolled_ik:{n}x{k}>", "exec"),
         namespace)
    fn: DampedSolve = namespace["solve"]
    return fn

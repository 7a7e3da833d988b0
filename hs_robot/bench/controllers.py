"""Controller benchmark: tracking and shake errors and cost per frame, static-target reach.

Tracking: the hand target oscillates +-35 mm vertically (2 Hz, and 4 Hz as a stress case) about
the point 0.20 m in front of the shoulder at shoulder height, at 60 Hz frames; the arm starts
with the hand on that point, the first second settles and the next three are measured. Error is
the distance from the hand at the returned joint angles to the frame's target; lag is the delay
that maximises the cross-correlation of hand height with target height; cost is the wall time of
one ``solve`` call (one arm, one frame, target passed as a bare (3,) array, so its validation
through ``HandTarget.of`` is included).

Shake: the handshake's shake path for the default pair (the left arm's targets: the planned
contact, the shake vector from the elbows, 3 shakes at 2 Hz, the palm normal of the grip and a
free finger, as :class:`~hs_robot.handshake.HandshakeInteraction` builds them), from the planned
contact posture; the grip before the shake settles, the shake is measured: position error, palm
normal error [deg] and cost.

Timed cases run ``repeats`` times, the controllers interleaved round by round (each round runs
every controller once, in a rotated order), and report the median over rounds of each run's
median and p99, which is robust to a loaded machine; errors are deterministic.

Static: random reachable targets (forward kinematics of seeded random joint angles within the
limits), each approached from the home pose at 60 Hz until the hand is within 1 mm (success) or
``static_s`` pass. Reported: success rate, median iterations, median time to converge (simulated
[ms] and compute [ms]) over the successes; how many targets were ever flagged unreachable (all
are reachable), how many failures ended stalled, how many used a joint-space path to a goal
posture, and the largest joint step as a fraction of its speed cap.

Peers (``peers=True``): mink (:mod:`hs_robot.bench.mink_peer`) runs the same cases in the same
rounds, and each of our figures gets its ratio to mink's; without mink installed the peers are
skipped and the output says why.

These are figures, never assertions; no test depends on them.
"""

from __future__ import annotations

import gc
import math
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hs_robot.config import check_int
from hs_robot.errors import ConfigError

AMPLITUDE_M = 0.035
RATE_HZ = 60.0
AHEAD_M = 0.20
TRACK_RATES_HZ = (2.0, 4.0)
TIMED_CASES = ("track_2hz", "track_4hz", "shake")
SUCCESS_M = 1e-3
PEER = "mink"
#: Issue 13's goals. Per controller: the largest 2 Hz tracking error [mm] (None: at or below
#: mink's, on every timed case), and the least static success rate.
ERROR_GOALS_MM: dict[str, float | None] = {"jt": None, "ccd": 0.5, "fuzzy": 1.0, "dls": None}
STATIC_GOALS: dict[str, float] = {"jt": 0.99, "ccd": 0.97, "fuzzy": 0.97, "dls": 0.99}
#: Issue 13: jt and dls at most this fraction of mink's cost per frame, on every timed case.
COST_GOAL = 0.35
Progress = Callable[[str], None]
SOURCE = "bench controllers"
#: Ranges of the arguments of :func:`measure`.
STATIC_TARGETS_RANGE = (1, 100_000)
REPEATS_RANGE = (1, 50)
SEED_RANGE = (0, 2**31 - 1)


@dataclass(frozen=True)
class Case:
    """One timed case: the targets of every frame, the start angles, the frames measured."""

    name: str
    targets: list[Any]  # per frame: a bare (3,) array or a HandTarget
    q0: list[float]
    first: int  # first measured frame
    last: int  # one past the last measured frame
    heights: bool  # lag from the hand height (the tracking cases)


# --- measurement ---------------------------------------------------------------------------------
def measure(
    names: Sequence[str] = ("jt", "ccd", "fuzzy", "dls"),
    *,
    settle_s: float = 1.0,
    measure_s: float = 3.0,
    static_targets: int = 500,
    static_s: float = 5.0,
    repeats: int = 3,
    seed: int = 0,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    peers: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready figures.

    Args:
        names: controllers to run.
        settle_s: tracking time before measuring starts [s].
        measure_s: measured tracking time [s].
        static_targets: number of random static targets.
        static_s: time allowed per static target [s].
        repeats: timed rounds (timings: median over rounds).
        seed: seed of the static targets.
        params: optional controller parameters per name (defaults otherwise).
        peers: also run mink on the same cases (skipped, saying why, if it is not installed).
        progress: called with each progress line as a case finishes (None: silent).

    Raises:
        ConfigError: before anything runs, for an unknown controller or an argument outside
            its range.
    """
    from hs_robot.arm import ArmModel
    from hs_robot.controllers import Controller, make_controller
    from hs_robot.controllers import controller_names as known
    from hs_robot.outputs import machine_info

    for n in names:
        if n not in known():
            raise ConfigError(SOURCE, "controllers",
                              f"unknown controller {n!r}; valid: {', '.join(known())}")
    check_int(static_targets, SOURCE, "static_targets", lo=STATIC_TARGETS_RANGE[0],
              hi=STATIC_TARGETS_RANGE[1])
    check_int(repeats, SOURCE, "repeats", lo=REPEATS_RANGE[0], hi=REPEATS_RANGE[1])
    check_int(seed, SOURCE, "seed", lo=SEED_RANGE[0], hi=SEED_RANGE[1])

    arm = ArmModel.default()
    factories: dict[str, Callable[[], Controller]] = {
        n: _factory(make_controller, n, arm, dict((params or {}).get(n, {}))) for n in names}
    peer_info: dict[str, Any] | None = None
    if peers:
        from hs_robot.bench import mink_peer

        reason = mink_peer.missing_reason()
        if reason is None:
            factories[PEER] = lambda: mink_peer.MinkController(arm)
            peer_info = {"name": PEER, "version": mink_peer.version(),
                         "qp_solver": mink_peer.QP_SOLVER}
        else:
            peer_info = {"name": PEER, "skipped": reason}
            if progress:
                progress(f"peers skipped: {reason}")
    cases = [*(track_case(arm, hz, settle_s, measure_s) for hz in TRACK_RATES_HZ),
             shake_case(arm)]
    results: dict[str, dict[str, Any]] = {n: {} for n in factories}
    for case in cases:
        runs: dict[str, list[dict[str, Any]]] = {n: [] for n in factories}
        order = list(factories)
        for r in range(repeats):
            k = r % len(order)
            for n in order[k:] + order[:k]:
                runs[n].append(run_case(arm, factories[n], case))
        for n in factories:
            results[n][case.name] = summarise(arm, case, runs[n])
            if progress:
                e = results[n][case.name]
                progress(f"{n} {case.name}: error {e['error_mm']['mean']:.4f} mm, "
                         f"cost {e['cost_us']['median']:.1f} us")
    for n, factory in factories.items():
        results[n]["static"] = static(arm, factory, static_targets, seed=seed, max_s=static_s)
        if progress:
            progress(f"{n} static: success {results[n]['static']['success_rate']:.3f}")
    out: dict[str, Any] = {"controllers": {n: results[n] for n in names}}
    if peer_info is not None:
        if PEER in results:
            peer_info.update(results[PEER])
            for n in names:
                add_ratios(out["controllers"][n], results[PEER])
        out["peers"] = peer_info
    out["machine"] = machine_info()
    return out


def _factory(make: Callable[..., Any], name: str, arm: Any, kw: dict[str, Any]
             ) -> Callable[[], Any]:
    return lambda: make(name, arm, **kw)


def add_ratios(entry: dict[str, Any], peer: Mapping[str, Any]) -> None:
    """Add ``vs_mink`` to each timed case of ``entry``: our error and cost over the peer's."""
    for case in TIMED_CASES:
        ours, theirs = entry[case], peer[case]
        ratios = {
            "error": _ratio(ours["error_mm"]["mean"], theirs["error_mm"]["mean"]),
            "cost": _ratio(ours["cost_us"]["median"], theirs["cost_us"]["median"]),
        }
        if "normal_error_deg" in ours:
            ratios["normal_error"] = _ratio(ours["normal_error_deg"]["mean"],
                                            theirs["normal_error_deg"]["mean"])
        ours[f"vs_{PEER}"] = ratios
    entry["static"][f"{PEER}_success_rate"] = peer["static"]["success_rate"]


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0.0 else None


def _start_pose(arm: Any, target: Any, q0: Any | None = None) -> list[float]:
    """Joint angles with the hand on ``target``, from ``q0`` or home (planning: unbounded time)."""
    from hs_robot.controllers import make_controller

    ctl = make_controller("dls", arm, iterations=20)
    q = arm.home if q0 is None else q0
    for _ in range(50):
        res = ctl.solve(q, target, 10.0)
        q = res.q
        if res.position_error_m < 1e-9:
            break
    out: list[float] = q.tolist()
    return out


def track_case(arm: Any, hz: float, settle_s: float = 1.0, measure_s: float = 3.0) -> Case:
    """The tracking case at ``hz`` (see the module docstring)."""
    import numpy as np

    dt = 1.0 / RATE_HZ
    centre = arm.shoulder + AHEAD_M * arm.forward_dir()
    frames = round((settle_s + measure_s) * RATE_HZ)
    # Targets are built before the run so only solve() is timed.
    targets = [centre + np.array([0.0, 0.0, AMPLITUDE_M * math.sin(2.0 * math.pi * hz * k * dt)])
               for k in range(frames)]
    return Case(f"track_{hz:g}hz", targets, _start_pose(arm, centre.tolist()),
                round(settle_s * RATE_HZ), frames, True)


def shake_case(arm: Any) -> Case:
    """The default handshake's shake path for the left arm (see the module docstring).

    ``arm`` must be the default arm; the pair is the default pair of the handshake.
    """
    from hs_robot.controllers import HandTarget
    from hs_robot.handshake.animation import ShakePath
    from hs_robot.handshake.character import facing_pair
    from hs_robot.handshake.handshake import HandshakeTiming
    from hs_robot.handshake.model import grip_target, plan_handshake

    left, right = facing_pair()
    plan = plan_handshake(left, right)
    tm = HandshakeTiming()
    path = ShakePath(plan.contact, plan.shake, tm.shakes, tm.shake_hz, tm.grip_before, 0.0)
    grip = grip_target(left.arm, plan.contact)
    offset = grip.position - plan.contact
    dt = 1.0 / RATE_HZ
    frames = math.ceil(path.duration * RATE_HZ) + 1
    # The left arm of the default pair stands at (-0.2, 0, 0): move its targets onto ``arm``.
    shift = arm.base_position - left.arm.base_position
    targets = [HandTarget(path.sample(k * dt) + offset + shift, grip.normal)
               for k in range(frames)]
    q0 = _start_pose(arm, targets[0], plan.q_contact[left.name])
    return Case("shake", targets, q0, round(tm.grip_before * RATE_HZ), frames, False)


def run_case(arm: Any, factory: Callable[[], Any], case: Case) -> dict[str, Any]:
    """One timed run of ``case``: per-frame cost [ns], errors [m], the joint path."""
    import numpy as np

    dt = 1.0 / RATE_HZ
    ctl = factory()
    q = np.array(case.q0)
    frames = len(case.targets)
    cost = np.empty(frames)
    err = np.empty(frames)
    path: list[Any] = []
    gc.collect()
    clock = time.perf_counter_ns
    for k, target in enumerate(case.targets):
        t0 = clock()
        res = ctl.solve(q, target, dt)
        cost[k] = clock() - t0
        q = res.q
        err[k] = res.position_error_m
        path.append(q)
    return {"cost": cost, "error": err, "path": path}


def summarise(arm: Any, case: Case, runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The figures of one controller's runs of ``case``."""
    import numpy as np

    a, b = case.first, case.last
    medians = [float(np.median(r["cost"][a:b])) / 1e3 for r in runs]
    p99s = [float(np.percentile(r["cost"][a:b], 99)) / 1e3 for r in runs]
    last = runs[-1]
    e = last["error"][a:b] * 1e3
    out: dict[str, Any] = {
        "error_mm": {"mean": float(e.mean()), "std": float(e.std()), "max": float(e.max())},
    }
    dt = 1.0 / RATE_HZ
    if case.heights:
        # Hand heights from the joint trajectory, outside the timed loop.
        hand_z = np.array([arm.chain(qk.tolist()).hand[2] for qk in last["path"]])
        target_z = np.array([t[2] for t in case.targets])
        hz = float(case.name.removeprefix("track_").removesuffix("hz"))
        out["lag_ms"] = lag_s(target_z[a:b], hand_z[a:b], dt, 1.0 / hz) * 1e3
    else:
        angles = []
        for qk, t in zip(last["path"][a:b], case.targets[a:b]):
            n, _ = arm.hand_rotation_axes(arm.chain(qk.tolist()).rotation)
            c = float(np.dot(n, t.normal))
            angles.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
        out["normal_error_deg"] = {"mean": float(np.mean(angles)), "max": float(np.max(angles))}
    out["cost_us"] = {"median": statistics.median(medians), "p99": statistics.median(p99s)}
    return out


def lag_s(reference: Any, signal: Any, dt: float, period_s: float) -> float:
    """Delay [s] of ``signal`` behind ``reference``: the cross-correlation peak.

    Searched over +-half a period, refined between frames by a parabola through the peak.
    """
    import numpy as np

    a = np.asarray(reference, dtype=np.float64)
    b = np.asarray(signal, dtype=np.float64)
    a = a - a.mean()
    b = b - b.mean()
    span = max(1, int(0.5 * period_s / dt))
    lags = np.arange(-span, span + 1)
    corr = np.array([
        float(a[: a.size - k] @ b[k:]) if k >= 0 else float(a[-k:] @ b[: b.size + k])
        for k in lags
    ])
    i = int(np.argmax(corr))
    shift = 0.0
    if 0 < i < corr.size - 1:
        c0, c1, c2 = corr[i - 1], corr[i], corr[i + 1]
        den = c0 - 2.0 * c1 + c2
        if den < 0.0:
            shift = 0.5 * (c0 - c2) / den
    return float((lags[i] + shift) * dt)


def static(arm: Any, factory: Callable[[], Any], count: int, *, seed: int = 0,
           max_s: float = 5.0) -> dict[str, Any]:
    """Random reachable static targets from the home pose; see the module docstring."""
    import numpy as np

    rng = np.random.default_rng(seed)
    qs = rng.uniform(arm.limits[:, 0], arm.limits[:, 1], size=(count, arm.n))
    dt = 1.0 / RATE_HZ
    max_frames = round(max_s * RATE_HZ)
    cap = arm.max_speed * dt
    ctl = factory()
    its: list[int] = []
    sim_ms: list[float] = []
    cpu_ms: list[float] = []
    flagged = failed_stalled = failed_flagged = paths = 0
    worst_step = 0.0
    for qt in qs:
        target = np.array(arm.chain(qt.tolist()).hand)
        ctl.reset()
        q = arm.home
        total = 0
        unreachable = path = False
        t0 = time.perf_counter()
        for k in range(max_frames):
            res = ctl.solve(q, target, dt)
            worst_step = max(worst_step, float(np.max(np.abs(res.q - q) / cap)))
            q = res.q
            total += res.iterations
            unreachable |= not res.reachable
            path |= res.iterations == 0
            if res.position_error_m < SUCCESS_M:
                cpu_ms.append((time.perf_counter() - t0) * 1e3)
                its.append(total)
                sim_ms.append((k + 1) * dt * 1e3)
                break
        else:
            failed_flagged += not res.reachable
            failed_stalled += bool(res.stalled)
        flagged += unreachable
        paths += path
    return {
        "success_rate": len(its) / count,
        "median_iterations": float(statistics.median(its)) if its else None,
        "median_time_to_converge_ms": float(statistics.median(sim_ms)) if sim_ms else None,
        "median_compute_ms": float(statistics.median(cpu_ms)) if cpu_ms else None,
        "targets": count,
        "failures": count - len(its),
        "failures_flagged_unreachable": failed_flagged,
        "failures_stalled": failed_stalled,
        "flagged_unreachable": flagged,
        "joint_space_paths": paths,
        "max_step_fraction_of_cap": worst_step,
    }


# --- report --------------------------------------------------------------------------------------
def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def table(data: Mapping[str, Any]) -> str:
    """Plain-text table per controller, with mink's figures and ratios and issue 13's goals."""
    lines: list[str] = []
    peer: Mapping[str, Any] = data.get("peers") or {}
    with_peer = bool(peer) and "skipped" not in peer
    sections = list(data["controllers"].items())
    if with_peer:
        sections.append((f"{PEER} {peer['version']} ({peer['qp_solver']}, one QP per frame)",
                         peer))
    for name, entry in sections:
        lines.append(f"== {name} ==")
        head = (f"{'case':<10}{'err mean':>10}{'err std':>10}{'err max':>10}{'lag':>9}"
                f"{'cost med':>10}{'cost p99':>10}")
        unit = (f"{'':<10}{'[mm]':>10}{'[mm]':>10}{'[mm]':>10}{'[ms]':>9}{'[us]':>10}"
                f"{'[us]':>10}")
        if with_peer and name in data["controllers"]:
            head += f"{'err x' + PEER:>11}{'cost x' + PEER:>12}"
            unit += f"{'':>11}{'':>12}"
        lines += [head, unit]
        for case in TIMED_CASES:
            t = entry[case]
            e, c = t["error_mm"], t["cost_us"]
            lag = _fmt(t.get("lag_ms"), ".1f")
            label = case.removeprefix("track_").replace("hz", " Hz")
            row = (f"{label:<10}{e['mean']:>10.4f}{e['std']:>10.4f}{e['max']:>10.4f}{lag:>9}"
                   f"{c['median']:>10.1f}{c['p99']:>10.1f}")
            r = t.get(f"vs_{PEER}")
            if r is not None:
                row += f"{_fmt(r['error'], '.2f'):>11}{_fmt(r['cost'], '.2f'):>12}"
            lines.append(row)
        n = entry["shake"]["normal_error_deg"]
        lines.append(f"shake palm normal error: mean {n['mean']:.4f} deg, max {n['max']:.4f} deg")
        s = entry["static"]
        line = (f"static: {s['targets']} targets, success {100 * s['success_rate']:.1f} %, "
                f"median {_fmt(s['median_iterations'], '.0f')} iterations, "
                f"{_fmt(s['median_time_to_converge_ms'], '.0f')} ms simulated, "
                f"{_fmt(s['median_compute_ms'], '.2f')} ms compute")
        lines.append(line)
        lines.append(f"        ever flagged unreachable {s['flagged_unreachable']}, "
                     f"failures stalled {s['failures_stalled']}, joint-space paths "
                     f"{s['joint_space_paths']}, largest step "
                     f"{s['max_step_fraction_of_cap']:.4f} of the speed cap")
        if name in STATIC_GOALS:
            lines.append(_verdicts(name, entry))
        lines.append("")
    if "skipped" in peer:
        lines.append(f"peers: {peer['name']} skipped: {peer['skipped']}")
    m = data["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, {m['implementation']} {m['python']}, "
                 f"numpy {m['numpy']}")
    return "\n".join(lines)


def _verdicts(name: str, entry: Mapping[str, Any]) -> str:
    """Issue 13's goals for ``name``, each met or MISSED (or unknown without mink)."""
    parts: list[str] = []
    goal = ERROR_GOALS_MM[name]
    if goal is not None:
        ok = entry["track_2hz"]["error_mm"]["mean"] <= goal
        parts.append(f"2 Hz error <= {goal:g} mm {'met' if ok else 'MISSED'}")
    else:
        ratios = [entry[c].get(f"vs_{PEER}") for c in TIMED_CASES]
        if any(r is None for r in ratios):
            parts.append(f"error <= {PEER}, cost <= {COST_GOAL:g}x {PEER}: run with --peers")
        else:
            ok_e = all(r["error"] is not None and r["error"] <= 1.0 for r in ratios)
            ok_c = all(r["cost"] is not None and r["cost"] <= COST_GOAL for r in ratios)
            parts.append(f"error <= {PEER} {'met' if ok_e else 'MISSED'}")
            parts.append(f"cost <= {COST_GOAL:g}x {PEER} {'met' if ok_c else 'MISSED'}")
    s = entry["static"]
    ok_s = s["success_rate"] >= STATIC_GOALS[name]
    parts.append(f"static >= {100 * STATIC_GOALS[name]:g} % {'met' if ok_s else 'MISSED'}")
    return "goals (issue 13): " + ", ".join(parts)

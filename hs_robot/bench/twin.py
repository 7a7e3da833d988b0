"""Twin benchmark: realtime factor, video render time and shake errors with physics.

The default handshake on the MuJoCo twin (60 Hz control, physics steps of at most 2 ms) for the
paper's four controller configurations: Table 3 errors, the grip (force against its target,
contact, slip), closest approach between the arms and speed, next to the same handshake on the
ideal mock servos. Then the time to render
a 5 s, 640×480, 30 fps video of a recorded handshake. Speeds are medians over ``--repeats`` runs
(robust to a loaded machine); the physics is deterministic, so errors are the same every run.
Targets (issue 4, section 4; the grip's: issue 12, section 1) are reported as met or not; they
are figures, not assertions.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hs_robot.bench import median_of
from hs_robot.config import check_int

#: Table 2's four configurations.
BENCH_CONFIGS: tuple[tuple[str, str], ...] = (
    ("jt", "jt"), ("ccd", "ccd"), ("fuzzy", "fuzzy"), ("ccd", "fuzzy"),
)
RATE_HZ = 60.0
SHAKE_HZ = 2.0
#: Issue 4, section 4.
REALTIME_FACTOR_TARGET = 20.0
RENDER_SECONDS_TARGET = 10.0
JT_COMPLETE_MEAN_TARGET_MM = 5.0
CONTACT_FRACTION_TARGET = 0.95
MIN_LINK_DISTANCE_TARGET_MM = 10.0
#: Issue 12: grip force median within this of its target [N], slip at most this [mm].
GRIP_FORCE_TOLERANCE_N = 0.5
SLIP_TARGET_MM = 2.0
VIDEO_SECONDS = 5.0
VIDEO_FPS = 30.0
VIDEO_SIZE = (640, 480)
#: Twin runs per configuration: the default and the range.
REPEATS = 3
REPEATS_RANGE = (1, 20)
#: Called after each step with (steps done, steps in all, a one-line description).
Progress = Callable[[int, int, str], None]


def measure(
    configs: Sequence[tuple[str, str]] = BENCH_CONFIGS,
    *,
    repeats: int = REPEATS,
    shakes: int = 3,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run every configuration on the twin (and once on the mock), then time a video render.

    Raises (before anything runs): ConfigError for ``repeats`` outside :data:`REPEATS_RANGE`
    or settings a handshake refuses (e.g. ``shakes``).
    """
    from hs_robot.experiment import config_key
    from hs_robot.handshake.run import HandshakeSettings, run_handshake
    from hs_robot.outputs import machine_info

    check_int(repeats, "bench twin", "repeats", lo=REPEATS_RANGE[0], hi=REPEATS_RANGE[1])
    HandshakeSettings(shakes=shakes, shake_hz=SHAKE_HZ, rate_hz=RATE_HZ)  # checks them first
    total = len(configs) * (repeats + 1) + 1
    done = 0
    out: dict[str, Any] = {}
    recording: Mapping[str, Any] | None = None
    for pair in configs:
        key = config_key(pair)
        twin = HandshakeSettings(backend="mujoco", controllers=pair, shakes=shakes,
                                 shake_hz=SHAKE_HZ, rate_hz=RATE_HZ)
        reports = []
        for rep in range(repeats):
            run = run_handshake(twin)
            reports.append(run.report)
            if recording is None:
                recording = run.recording
            done += 1
            if progress is not None:
                rtf = run.report["realtime_factor"]
                progress(done, total, f"{key} twin run {rep + 1}/{repeats}: "
                         f"{run.report['outcome']}, realtime ×{rtf:.1f}")
        mock = run_handshake(HandshakeSettings(backend="mock", controllers=pair, shakes=shakes,
                                               shake_hz=SHAKE_HZ, rate_hz=RATE_HZ)).report
        done += 1
        if progress is not None:
            progress(done, total, f"{key} mock run: {mock['outcome']}")
        out[key] = _summarise(key, reports, mock)
    assert recording is not None
    render = _time_render(recording)
    done += 1
    if progress is not None:
        progress(done, total, f"video: {render['frames']} frames in {render['seconds']:.2f} s")
    jt = out.get("jt/jt")
    default_rtf = None if jt is None else jt["realtime_factor"]
    met = {
        "realtime_factor": default_rtf is not None and default_rtf >= REALTIME_FACTOR_TARGET,
        "render_seconds": render["seconds"] <= RENDER_SECONDS_TARGET,
        "jt_complete_mean": jt is not None and jt["twin"]["complete"]["mean"] is not None
        and jt["twin"]["complete"]["mean"] <= JT_COMPLETE_MEAN_TARGET_MM,
        "contact_fraction": all(c["grip"]["contact_fraction"] is not None
                                and c["grip"]["contact_fraction"] >= CONTACT_FRACTION_TARGET
                                for c in out.values()),
        "min_link_distance": all(c["min_link_distance_mm"] is not None
                                 and c["min_link_distance_mm"] > MIN_LINK_DISTANCE_TARGET_MM
                                 for c in out.values()),
        "grip_force": all(_force_met(c["grip"]) for c in out.values()),
        "slip": all(c["grip"]["slip_mm"] is not None
                    and c["grip"]["slip_mm"] <= SLIP_TARGET_MM for c in out.values()),
    }
    return {
        "schema": "hs_robot.bench.twin/1",
        "configs": out,
        "default_handshake_realtime_factor": default_rtf,
        "video": render,
        "targets": {
            "realtime_factor_min": REALTIME_FACTOR_TARGET,
            "render_seconds_max": RENDER_SECONDS_TARGET,
            "jt_complete_mean_mm_max": JT_COMPLETE_MEAN_TARGET_MM,
            "contact_fraction_min": CONTACT_FRACTION_TARGET,
            "min_link_distance_mm_min": MIN_LINK_DISTANCE_TARGET_MM,
            "grip_force_tolerance_n": GRIP_FORCE_TOLERANCE_N,
            "slip_mm_max": SLIP_TARGET_MM,
        },
        "targets_met": met,
        "all_targets_met": all(met.values()),
        "settings": {"rate_hz": RATE_HZ, "shake_hz": SHAKE_HZ, "shakes": shakes,
                     "repeats": repeats, "physics_timestep_max_s": 0.002},
        "machine": machine_info(),
    }


def _force_met(grip: Mapping[str, Any]) -> bool:
    """The grip force's median within the tolerance of its target."""
    median, target = grip["force_n"]["median"], grip["force_target_n"]
    return (median is not None and target is not None
            and abs(median - target) <= GRIP_FORCE_TOLERANCE_N)


def _summarise(key: str, reports: Sequence[Mapping[str, Any]], mock: Mapping[str, Any]
               ) -> dict[str, Any]:
    first = reports[0]
    twin = first["twin"]
    return {
        "controllers": first["controllers"],
        "outcome": first["outcome"],
        "twin": first["shake_errors_mm"],
        "mock": mock["shake_errors_mm"],
        "grip": first["grip"],
        "min_link_distance_mm": first["min_link_distance_mm"],
        "limit_violations": first["limit_violations"],
        "realtime_factor": median_of([r["realtime_factor"] for r in reports]),
        "backend_realtime_factor": median_of([r["twin"]["backend_realtime_factor"]
                                            for r in reports]),
        "physics_realtime_factor": median_of([r["twin"]["physics_realtime_factor"]
                                            for r in reports]),
        "backend_us_per_frame": median_of([r["twin"]["backend_us_per_frame"] for r in reports]),
        "frame_us_median": median_of([r["frame_us"]["median"] for r in reports]),
        "controller_step_us_median": {
            side: median_of([r["controller_step_us"][side]["median"] for r in reports])
            for side in ("left", "right")
        },
        "arm_contact_frames": twin["arm_contact_frames"],
        "self_contact_frames": twin["self_contact_frames"],
        "shake_distance_mm": {"designed": first["shake_distance_mm"],
                              "measured": first["shake_distance_measured_mm"]},
        "gravcomp": twin["gravcomp"],
        "sag_deg": first.get("sag_deg"),
    }


def _time_render(recording: Mapping[str, Any]) -> dict[str, Any]:
    """Render 5 s of a recorded handshake at 640×480, 30 fps, and time it (scene included)."""
    import numpy as np

    from hs_robot.sim.actuators import TwinConfig
    from hs_robot.sim.render import framing, scene_qpos, write_video
    from hs_robot.sim.scene import build_scene, default_arms

    arms = default_arms()
    cfg = TwinConfig.default()
    t = np.asarray(recording["t"])
    n = round(VIDEO_SECONDS * VIDEO_FPS)
    # One state per video frame, sampled from the recording (held at its end if shorter).
    picks = np.minimum(np.searchsorted(t, np.arange(n) / VIDEO_FPS), len(t) - 1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mp4"
        t0 = time.perf_counter()
        model = build_scene(arms, cfg)
        states = [scene_qpos(model, arms, {a: recording[f"{a}/q_meas"][k] for a in arms},
                             cfg.gripper_hold,
                             {a: float(recording[f"{a}/grip_rad"][k]) for a in arms})
                  for k in picks]
        write_video(path, model, states, framing(arms), fps=VIDEO_FPS, size=VIDEO_SIZE,
                    show_progress=False)
        seconds = time.perf_counter() - t0
        size = path.stat().st_size
    return {"frames": n, "fps": VIDEO_FPS, "size_px": list(VIDEO_SIZE), "seconds": seconds,
            "ms_per_frame": seconds / n * 1e3, "file_bytes": size}


def _fmt(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def table(data: Mapping[str, Any]) -> str:
    """The benchmark as a plain-text table."""
    tg = data["targets"]
    met = data["targets_met"]
    mark = {True: "met", False: "NOT met"}
    lines = [
        "twin shake errors [mm] (mean ± std, max; mock mean in brackets), 60 Hz, 2 ms physics",
        f"  {'config':<12}{'complete':>28}{'hand 1':>28}{'hand 2':>28}"
        f"{'grip N':>20}{'contact':>9}{'slip mm':>9}{'min dist':>9}{'realtime':>9}",
    ]
    for key, c in data["configs"].items():
        cells = []
        for part in ("complete", "hand1", "hand2"):
            e, mk = c["twin"][part], c["mock"][part]
            cells.append(f"{_fmt(e['mean'])} ± {_fmt(e['std'])}, {_fmt(e['max'], '.1f')} "
                         f"[{_fmt(mk['mean'])}]")
        g = c["grip"]
        f = g["force_n"]
        force = f"{_fmt(f['median'])} [{_fmt(f['p10'])}, {_fmt(f['p90'])}]"
        lines.append(
            f"  {key:<12}" + "".join(f"{x:>28}" for x in cells)
            + f"{force:>20}{_fmt(g['contact_fraction'], '.2f'):>9}{_fmt(g['slip_mm']):>9}"
            f"{_fmt(c['min_link_distance_mm'], '.1f'):>9}{_fmt(c['realtime_factor'], '.1f'):>9}"
        )
    jt = data["configs"].get("jt/jt")
    if jt is not None:
        cs = jt["controller_step_us_median"]
        lines.append(
            f"  default handshake (jt/jt): realtime ×{_fmt(jt['realtime_factor'], '.1f')} "
            f"(backend alone ×{_fmt(jt['backend_realtime_factor'], '.0f')}, physics alone "
            f"×{_fmt(jt['physics_realtime_factor'], '.0f')}); frame "
            f"{_fmt(jt['frame_us_median'], '.0f')} µs of which backend "
            f"{_fmt(jt['backend_us_per_frame'], '.0f')} µs, controllers "
            f"{_fmt(cs['left'], '.0f')} + {_fmt(cs['right'], '.0f')} µs"
        )
        sag = (jt.get("sag_deg") or {}).get("left")
        if sag:
            lines.append(
                "  gravity sag (jt/jt, left arm; gravity torque / servo gain"
                + (", compensated" if jt.get("gravcomp") else "") + ") mean / max [deg]: "
                + ", ".join(f"{j} {_fmt(v['mean'])} / {_fmt(v['max'])}" for j, v in sag.items()
                            if v["max"] > 0.0))
    v = data["video"]
    lines += [
        f"  video: {v['frames']} frames {v['size_px'][0]}×{v['size_px'][1]} at {v['fps']:g} fps in "
        f"{v['seconds']:.2f} s ({v['ms_per_frame']:.1f} ms/frame)",
        "targets:",
        f"  realtime factor ≥ {tg['realtime_factor_min']:g}: {mark[met['realtime_factor']]}",
        f"  5 s video ≤ {tg['render_seconds_max']:g} s: {mark[met['render_seconds']]}",
        f"  jt/jt complete mean ≤ {tg['jt_complete_mean_mm_max']:g} mm: "
        f"{mark[met['jt_complete_mean']]}",
        f"  contact fraction ≥ {tg['contact_fraction_min']:g} (all): "
        f"{mark[met['contact_fraction']]}",
        f"  min link distance > {tg['min_link_distance_mm_min']:g} mm (all): "
        f"{mark[met['min_link_distance']]}",
        f"  grip force median within ±{tg['grip_force_tolerance_n']:g} N of its target (all): "
        f"{mark[met['grip_force']]}",
        f"  slip ≤ {tg['slip_mm_max']:g} mm (all): {mark[met['slip']]}",
    ]
    return "\n".join(lines)

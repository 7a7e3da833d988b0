"""What one control cycle does on the buses: write goal positions, read present positions.

The write is a sync write, the read a (fast) sync read, every bus at once in the caller's
thread. Each read's instruction goes out on every bus first, then one ``select`` waits for all
the replies (:func:`~hs_robot.dynamixel.bus.wait`): the buses' wire time overlaps as with a
thread per bus, without the thread hand-offs (two per bus per cycle, each a wake-up the
scheduler may delay) or the interpreter-lock contention between bus threads. A bus whose reply
failed is then retried alone (:meth:`~hs_robot.dynamixel.bus.DynamixelBus.finish_read`).

The Bus Watchdog is armed with the first goal write of a session (a leader arm, never written:
with its first read after connect), so the servos stop when the host stops talking but a slow
start-up between connect and the loop does not trip it.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

from hs_robot.dynamixel.bus import PendingRead, wait
from hs_robot.dynamixel.reading import ReadPlan
from hs_robot.dynamixel.worker import BusWorker, gather


def read_all(workers: Mapping[str, BusWorker], plans: Mapping[str, ReadPlan]
             ) -> dict[str, dict[int, dict[str, int]]]:
    """One group read per bus, all in flight together: {bus: {id: {register: value}}}.

    Raises:
        HardwareFaultError: a bus's read still failed after its retries, or an adapter stopped
            answering (every bus is finished first; their errors are raised together).
    """
    pending: dict[str, PendingRead] = {}
    try:
        for name, plan in plans.items():
            pending[name] = workers[name].bus.send_read(plan)
    finally:  # whatever was sent is waited for, so no reply is left to a later exchange
        wait(*pending.values())
    return gather({name: functools.partial(workers[name].bus.finish_read, p)
                   for name, p in pending.items()})


def read_ticks(workers: Mapping[str, BusWorker]) -> dict[str, dict[int, int]]:
    """Present Position of every servo on every bus: {bus: {id: ticks}}.

    Each bus's whole read (a gripper's Present Current too) is kept as its ``last_read``.
    """
    plans = {name: w.plans()[0] for name, w in workers.items()}
    out = read_all(workers, plans)
    for name, values in out.items():
        workers[name].last_read = values
    return {name: {i: v["present_position"] for i, v in values.items()}
            for name, values in out.items()}


def arm_watchdog(w: BusWorker) -> None:
    """Set the Bus Watchdog of every torque-on servo on the bus."""
    wd = {s.servo.id: s.servo.bus_watchdog for s in w.slots
          if s.servo.bus_watchdog and s.servo.torque}
    if wd:
        w.bus.sync_write("bus_watchdog", wd)
    w.watchdog_armed = True


def write_goals(w: BusWorker, goals: Mapping[int, int]) -> None:
    """Goal Position of every servo on the bus [ticks], without waiting (no replies)."""
    w.bus.sync_write("goal_position", goals)
    if not w.watchdog_armed:
        arm_watchdog(w)


def write_all_goals(workers: Mapping[str, BusWorker],
                    goals: Mapping[str, Mapping[int, int]]) -> None:
    """Goal Position on every bus: every packet is built, then all are written back to back.

    Encoding one bus's packet between two writes would delay the later buses; and the first
    write wakes that bus's adapter (on the emulator: its process, maybe on this core), so the
    less there is to do after it, the sooner every bus has its goals.

    Raises:
        BackendError, HardwareFaultError: as :meth:`~hs_robot.dynamixel.bus.DynamixelBus.
            sync_write`; every bus is tried before the errors are raised together.
    """
    packets = gather({name: functools.partial(workers[name].bus.sync_write_packet,
                                              "goal_position", g)
                      for name, g in goals.items() if g})
    gather({name: functools.partial(_send_goals, workers[name], tuple(goals[name]), pkt)
            for name, pkt in packets.items()})


def _send_goals(w: BusWorker, ids: tuple[int, ...], packet: bytes) -> None:
    w.bus.send_sync_write("goal_position", ids, packet)
    if not w.watchdog_armed:
        arm_watchdog(w)


__all__ = ["arm_watchdog", "read_all", "read_ticks", "write_all_goals", "write_goals"]

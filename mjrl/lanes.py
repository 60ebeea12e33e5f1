"""Lanes: blocks of a batch's episodes sampled concurrently, one Python thread each.

A `mjrl.sim.BatchSim` with more than one lane (`BatchSim.lane_sims`) is
sampled lane by lane: `run_lanes` runs one function per lane, lane 0 on the
calling thread and the others on the BatchSim's lane threads, so one lane's
policy forward and bookkeeping overlap the other lanes' physics, with no
per-step barrier. The lanes take turns at running Python (`Turn`). An error in
one lane (or Ctrl-C) stops the others at their next step, and no lane outlives
the call.
"""

from __future__ import annotations

import threading
from collections import deque
from concurrent.futures import wait

import numpy as np

from mjrl.model import State

# Lanes take turns at Python (`Turn`); False lets their Python interleave, which
# bench/throughput.py measures against taking turns.
TAKE_TURNS = True


def run_lanes(sim, run) -> list:
    """``run(lo, hi, lane, stop, turn)`` for every lane ``(lo, hi, lane)`` of ``sim``;
    returns the results in lane order, after `BatchSim.gather_lanes`.

    ``stop`` is set when any lane fails; ``run`` stops at its next step then.
    ``turn`` is the lane's `Turn` (held while ``run`` runs), or None.
    """
    lanes = sim.lane_sims()
    stop = threading.Event()
    turns = Turns() if TAKE_TURNS else None

    def run_lane(lo, hi, lane):
        turn = None if turns is None else Turn(turns, stop)
        try:
            if turn is not None:
                turn.take()
            return run(lo, hi, lane, stop, turn)
        except BaseException:
            stop.set()  # the other lanes stop at their next step
            raise
        finally:
            if turn is not None:
                turn.give()

    futures = [sim.lane_executor().submit(run_lane, *lane) for lane in lanes[1:]]
    try:
        results = [run_lane(*lanes[0])] + [f.result() for f in futures]
    except BaseException:  # an error in a lane, or Ctrl-C: no lane outlives the call
        stop.set()
        wait(futures)
        raise
    sim.gather_lanes()
    return results


def slice_state(state: State, lo: int, hi: int) -> State:
    """Episodes lo..hi of a batch state."""
    return State(qpos=state.qpos[lo:hi], qvel=state.qvel[lo:hi], act=state.act[lo:hi],
                 sensordata=np.asarray(state.sensordata)[lo:hi],
                 time=np.asarray(state.time)[lo:hi], step=state.step,
                 sensor_slices=state.sensor_slices,
                 models=None if state.models is None else state.models[lo:hi],
                 fields={k: v[lo:hi] for k, v in state.fields.items()})


class Turns:
    """The lanes' turns at running Python, first come first served (see `Turn`)."""

    def __init__(self):
        self.mutex = threading.Lock()
        self.taken = False
        self.waiting: deque[Turn] = deque()


class Turn:
    """A lane's turn at running Python: taken while the lane runs its policy, its
    task hooks and its bookkeeping, given up while its native step runs.

    With the GIL only one lane runs Python at a time anyway, but each torch op
    releases the GIL for a moment, and a lane waiting for it gets it: the lanes'
    Python then interleaves op by op, every lane's Python phase stretches to about
    the sum of all of them, and the lanes drift into stepping in lockstep, all in
    Python or all in MuJoCo at once. Taking turns keeps one lane's Python in one
    piece, so that it finishes and starts its physics while the next lane runs its
    Python (its gain is in docs/performance.md). Turns go in
    the order they were asked for, so a lane whose physics is quick cannot take
    them back before the others. Only the schedule changes; the episodes are the
    same bit for bit.
    """

    def __init__(self, turns: Turns, stop: threading.Event):
        self.turns, self.stop, self.held = turns, stop, False
        self.called = threading.Event()

    def take(self) -> None:
        turns = self.turns
        with turns.mutex:
            if not turns.taken:
                turns.taken = self.held = True
                return
            self.called.clear()
            turns.waiting.append(self)
        while not self.called.wait(0.05):
            if self.stop.is_set():  # a lane failed, maybe with the turn: go on to stop
                with turns.mutex:
                    if self in turns.waiting:
                        turns.waiting.remove(self)
                        return
                break  # called meanwhile
        self.held = True

    def give(self) -> None:
        if not self.held:
            return
        self.held = False
        turns = self.turns
        with turns.mutex:
            if turns.waiting:  # handed straight to the first in line: still taken
                turns.waiting.popleft().called.set()
            else:
                turns.taken = False

    def around(self, step):
        """``step`` (the native call) run without the turn."""
        def stepped(*args, **kwargs):
            self.give()
            try:
                return step(*args, **kwargs)
            finally:
                self.take()
        return stepped

"""A hostile user of `raco_py.Runtime` (issue 19): a Python backbone that calls back into a
running Runtime gets a clear error instead of a deadlock, and Ctrl-C during a long call raises
KeyboardInterrupt between chunks of episodes instead of when the call finishes.

Each test runs the call in a daemon thread or under a deadline, so a regression fails the test
instead of hanging the suite.
"""
from __future__ import annotations

import _thread
import signal
import threading
import time

import pytest

raco_py = pytest.importorskip("raco_py")

SPLIT = "val_seen"


class Reentrant:
    """Stage 1 asks its own Runtime to run while that Runtime is running it."""

    name = "reentrant"

    def __init__(self):
        self.runtime = None
        self.error: BaseException | None = None

    def coarse_goal(self, episode, scene):
        try:
            self.runtime.run(SPLIT, "base")
        except raco_py.InputError as e:
            self.error = e
            raise
        return [0.0, 0.0]

    def stage2_action(self, episode, state):
        return None


def test_a_backbone_calling_its_own_runtime_gets_an_error_not_a_deadlock():
    ds = raco_py.Dataset.embedded(scale=0.03)
    b = Reentrant()
    rt = raco_py.Runtime(ds, backbone=b)
    b.runtime = rt
    outcome: dict = {}

    def call():
        try:
            rt.run(SPLIT, "base")
            outcome["result"] = "returned"
        except BaseException as e:  # noqa: BLE001 - the test reports whatever it was
            outcome["result"] = e

    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(60)
    assert not t.is_alive(), "Runtime.run deadlocked on a re-entrant backbone"
    assert isinstance(b.error, raco_py.InputError) and "re-entrant call" in str(b.error)
    # The outer run fails with the backbone's error as its cause.
    assert isinstance(outcome["result"], raco_py.RacoError), outcome
    assert "re-entrant call" in str(outcome["result"])


class Slow:
    """A backbone that takes 2 ms a call: a whole split takes many seconds."""

    name = "slow"

    def coarse_goal(self, episode, scene):
        time.sleep(0.002)
        return [episode["start_xyz"][0] + 50.0, episode["start_xyz"][1]]

    def stage2_action(self, episode, state):
        time.sleep(0.002)
        return None if state["step"] >= 3 else [state["position"][0] + 20.0, state["position"][1]]


def test_ctrl_c_interrupts_a_long_run_between_chunks():
    ds = raco_py.Dataset.embedded(scale=0.1)
    rt = raco_py.Runtime(ds, backbone=Slow())
    n = len(ds.episodes("train_seen"))
    timer = threading.Timer(0.3, _thread.interrupt_main)
    # interrupt_main does nothing unless Python's own SIGINT handler is installed; in the full
    # suite it failed twice (DID NOT RAISE) and passed alone, so the test installs it itself
    # rather than trust what earlier tests and imported packages left.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    t0 = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            rt.run("train_seen", "base")
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    elapsed = time.monotonic() - t0
    # The whole split is n episodes of about 5 calls of 2 ms (over 20 s at scale 0.1); one chunk
    # is 32 episodes. A generous liveness bound, not a speed test.
    assert n > 1000
    assert elapsed < 5.0, f"KeyboardInterrupt came after {elapsed:.1f} s"
    # The Runtime is usable afterwards.
    assert len(rt.run(SPLIT, "base")) == len(ds.episodes(SPLIT))

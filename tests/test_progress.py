"""Progress bars: in place on a terminal, plain lines in a log."""

from __future__ import annotations

import io
import sys

import pytest

from uwloc.progress import progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _run(stream: io.StringIO, interval: float, leave: bool = False, n: int = 50) -> str:
    with progress(total=n, desc="eval", unit="ep", stream=stream, interval=interval,
                  leave=leave) as bar:
        for i in range(n):
            bar.update(1)
            bar.set_postfix(success=f"{i / n:.2f}")  # a refresh on every update
    return stream.getvalue()


@pytest.mark.parametrize("leave", [False, True])
def test_off_a_terminal_a_bar_writes_its_first_and_last_state_as_lines(leave):
    """However often the caller refreshes, a log gets a line at most every ``interval``
    seconds (here never after the first) and the bar's last state when it ends, even for a
    bar that would clear itself on a terminal: newline-ended ASCII, no carriage returns."""
    out = _run(io.StringIO(), interval=1e9, leave=leave)
    assert "\r" not in out and out.endswith("\n") and out.isascii()
    lines = out.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("eval:   0% 0/50 [")
    assert lines[1].startswith("eval: 100% 50/50 [") and lines[1].endswith("success=0.98]")


def test_off_a_terminal_lines_follow_the_interval():
    """With no wait between lines every refresh that changes the bar is a line of its own."""
    lines = _run(io.StringIO(), interval=0.0, n=5).splitlines()
    counts = [line.split()[2] for line in lines]
    # 0/5, each update, and the end (its overall rate may differ from the last update's)
    assert counts[:6] == [f"{k}/5" for k in range(6)] and set(counts[6:]) <= {"5/5"}


def test_on_a_terminal_the_bar_redraws_in_place():
    out = _run(Terminal(), interval=1e9)
    assert "\r" in out and "50/50" in out


def test_a_disabled_bar_writes_nothing():
    stream = io.StringIO()
    with progress(total=3, stream=stream, disable=True) as bar:
        bar.update(3)
    assert stream.getvalue() == ""


def test_a_headless_rollout_logs_lines(monkeypatch):
    """The rollout's bar, off a terminal (stderr a file): lines, the last one complete."""
    from uwloc.eval.rollout import run_episodes
    from uwloc.planners.base import make_planner
    from uwloc.sim.env import LocalizeEnv

    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    env = LocalizeEnv(map="train", max_steps=10)
    run_episodes(env, make_planner("m2xl"), range(3), desc="m2xl")
    out = log.getvalue()
    assert "\r" not in out
    assert "3/3" in out.splitlines()[-1]

"""Progress of a long command on stderr, and the work it is about to start (regsym.work).

The library reports progress by calling ``progress(event)`` with events such as
``{"phase": "simulation", "step": 1200, "of": 3000}`` (the phase, the count done under its unit's
name, the total). :class:`Progress` turns them into lines such as

    regsym grid: simulation: step 1200 of 3000 (40 %), 25 s so far, about 38 s left

the first once the command has run FIRST seconds, then one every EVERY seconds, and one at the
end of a phase that had one: a command that ends within seconds prints nothing, nor does a phase
seen only at its end.
"""

from __future__ import annotations

import sys
import time

from ..work import Work


def say_work(work: Work, stream=None) -> None:
    """The work's estimate on stderr, where it is large enough to take a while (Work.say)."""
    if work.say:
        print(f"regsym {work.command}: {work.text}", file=stream or sys.stderr, flush=True)


class Progress:
    """A ``progress(event)`` callback that prints lines on stderr (module docstring)."""

    FIRST = 5.0  # seconds before the first line
    EVERY = 10.0  # seconds between lines

    def __init__(self, command: str, stream=None, clock=time.monotonic):
        self.command, self.stream, self.clock = command, stream, clock
        self.t0 = clock()
        self.last: float | None = None  # when the last line was printed
        self.phase: str | None = None
        self.phase_t0, self.phase_done = self.t0, 0  # when and where the phase was first seen
        self.spoke = False  # a line was printed in this phase

    def __call__(self, event: dict) -> None:
        now = self.clock()
        phase = str(event.get("phase", "work"))
        unit = next((k for k in event if k not in ("phase", "of")), "item")
        done, total = int(event.get(unit, 0)), int(event.get("of", 0))
        if phase != self.phase:
            self.phase, self.phase_t0, self.phase_done, self.spoke = phase, now, done, False
        if now - self.t0 < self.FIRST:
            return
        finished = total > 0 and done >= total
        if finished and not self.spoke:  # a phase seen only at its end: nothing to wait for
            return
        due = self.last is None or now - self.last >= self.EVERY
        if not (due or finished):
            return
        self.last, self.spoke = now, not finished
        line = f"regsym {self.command}: {phase}: {unit} {done} of {total}"
        if total > 0:
            line += f" ({100 * done / total:.0f} %)"
        line += f", {now - self.t0:.0f} s so far"
        rate_time, rate_done = now - self.phase_t0, done - self.phase_done
        if rate_done > 0 and done < total and rate_time > 0:
            line += f", about {rate_time / rate_done * (total - done):.0f} s left"
        print(line, file=self.stream or sys.stderr, flush=True)

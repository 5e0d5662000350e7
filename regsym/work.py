"""How much work a command is about to start, and the limits past which it needs ``force``.

A grid is its cells times the RK4 steps of each run, ``simulate`` its RK4 steps, ``eval`` its
points. Each estimate says the size in words; one past its limit is refused unless forced (the
CLI's ``--force``), and one large enough to take more than a few seconds is said before the work
starts. The limits and what they cost are in docs/budgets.md. No I/O here: the CLI prints.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import InputError

GRID_MAX_CELLS = 10_000  # cells of one grid (the paper's grid has 264)
GRID_MAX_CELL_STEPS = 20_000_000  # cells x RK4 steps (the paper's grid: 264 x 3000 = 7.9e5)
SIMULATE_MAX_STEPS = 200_000  # RK4 steps of one run (T / dt; the default 30 s / 0.01 s is 3000)
EVAL_MAX_POINTS = 1_000_000  # points of one eval
EVAL_CHUNK = 2048  # points evaluated at a time: eval's memory does not grow with the points
ORBIT_CHECK_SECONDS = 0.008  # a PINN's orbit check of one orbit, about (the helicopter's)

# from these sizes on the estimate is said before the work starts (smaller runs take seconds)
GRID_SAY_CELL_STEPS = 2_000_000
SIMULATE_SAY_STEPS = 50_000
EVAL_SAY_POINTS = 10_000
ORBIT_SAY_COUNT = 500  # orbits a PINN's eval checks (about 5 s)


@dataclass(frozen=True)
class Work:
    """A command's work: ``text`` (its size in words), ``over`` (which limit it exceeds, or None)
    and ``say`` (whether it is large enough to be said before it starts)."""

    command: str
    text: str
    over: str | None
    say: bool

    def check(self, where: str, *, force: bool = False) -> None:
        """InputError (naming ``where``, remedy force) where the work exceeds a limit, unless ``force``."""
        if self.over is not None and not force:
            raise InputError(
                where,
                "work",
                f"{self.text}: {self.over} (docs/budgets.md); force runs it anyway",
                remedy={"force": True},
            )


def grid_work(cells: int, steps: int, unit: str = "RK4 steps") -> Work:
    """A grid of ``cells`` closed-loop runs of ``steps`` RK4 steps (or, ``unit`` "samples", steps
    of a discrete-time plant's map: cheaper, counted the same) each."""
    total = cells * steps
    text = f"{cells} cells x {steps} {unit} = {total:.3g} cell-steps"
    over = None
    if cells > GRID_MAX_CELLS:
        over = f"more than {GRID_MAX_CELLS} cells"
    elif total > GRID_MAX_CELL_STEPS:
        over = f"more than {GRID_MAX_CELL_STEPS:.0e} cell-steps"
    return Work("grid", text, over, total >= GRID_SAY_CELL_STEPS or cells > GRID_MAX_CELLS // 10)


def simulate_work(steps: int) -> Work:
    """One closed-loop run of ``steps`` RK4 steps."""
    over = f"more than {SIMULATE_MAX_STEPS} steps" if steps > SIMULATE_MAX_STEPS else None
    return Work("simulate", f"{steps} RK4 steps", over, steps >= SIMULATE_SAY_STEPS)


def eval_work(points: int, orbits: int | None = None) -> Work:
    """An eval of ``points`` points, in chunks of EVAL_CHUNK; ``orbits``: the distinct orbits among
    them that a PINN's orbit check measures (each once, about ORBIT_CHECK_SECONDS), said from
    ORBIT_SAY_COUNT of them."""
    chunks = -(-points // EVAL_CHUNK)
    text = f"{points} points in {chunks} chunk(s) of at most {EVAL_CHUNK}"
    if orbits:
        text += (
            f", on {orbits} distinct orbit(s), each checked once "
            f"(about {max(1, round(orbits * ORBIT_CHECK_SECONDS))} s; "
            "--estimator map reads the error map instead, microseconds a point)"
        )
    over = f"more than {EVAL_MAX_POINTS} points" if points > EVAL_MAX_POINTS else None
    return Work("eval", text, over, points >= EVAL_SAY_POINTS or (orbits or 0) >= ORBIT_SAY_COUNT)

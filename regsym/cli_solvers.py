"""Solver subcommands (baseline, eval, compare); registered by regsym.cli."""
from __future__ import annotations


def add_solver_commands(sub) -> None:
    return None

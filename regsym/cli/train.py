"""The ``train`` subcommand; registered by regsym.cli.main. Parse, call regsym.solution.pinn.train, report the
phases as they end, say what Ctrl-C left saved."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import NumericalError
from .common import ANCHOR_HELP

DEVICE_HELP = (
    "cpu (default), cuda or auto (cuda where there is one): where the training's tensors live; the "
    "validation runs on the CPU and the Solution is saved as the CPU's (regsym.solution.pinn.train)"
)


def _saved_epochs(folder: Path):
    """(bytes of solution.json, epochs in its history) of a training folder, or (None, 0)."""
    try:
        data = (folder / "solution.json").read_bytes()
        return data, len(json.loads(data).get("stats", {}).get("history", []))
    except (OSError, ValueError, AttributeError):
        return None, 0


def _phase_line(h: dict) -> str:
    """One line for a training phase: 'features: loss 0.56 -> 3.8e-16, 3 iterations (converged), 48 s'."""
    phase = h.get("phase", "?")
    if phase == "validation":
        if "nodes" not in h:
            return f"validation: {h.get('status')}"
        worst = h.get("worst")
        return (
            f"validation: {h.get('status')}; {h.get('nodes_within_tol')} of {h.get('nodes_with_reference')} "
            f"error-map nodes within {h.get('tol'):g}"
            + (f", worst {worst:.2g}" if worst is not None else "")
            + f" ({h.get('seconds', 0):.0f} s)"
        )
    parts = [
        f"loss {h['loss_before']:.3g} -> {h['loss']:.3g}"
        if "loss_before" in h
        else f"loss {h['loss']:.3g}"
        if "loss" in h
        else ""
    ]
    if "iterations" in h:
        parts.append(f"{h['iterations']} iterations" + (f" ({h['stop']})" if h.get("stop") else ""))
    if "seconds" in h:
        parts.append(f"at {h['seconds']:.0f} s")
    return f"{phase}: " + ", ".join(p for p in parts if p)


def _phases(history: list) -> list:
    """Each training phase in order, with its epochs or iterations: the history holds one entry
    per Adam epoch and one per L-BFGS, LM or features run (the Adam epochs' count is
    ``metrics.epochs``)."""
    phases: list = []
    for h in history:
        name = h.get("phase", "?")
        if name == "adam":
            if phases and phases[-1]["phase"] == "adam":
                phases[-1]["epochs"] += 1
            else:
                phases.append({"phase": "adam", "epochs": 1})
        else:
            entry = {"phase": name}
            if "iterations" in h:
                entry["iterations"] = h["iterations"]
            phases.append(entry)
    return phases


def cmd_train(args) -> int:
    """``regsym train MODEL --out DIR``: train and save the PINN, print its metrics; 130 when
    interrupted, NumericalError if it diverged or ends above the validation's tolerance."""
    from ..device import resolve_device
    from ..solution.pinn.config import check_against_model, load_config, torch_settings
    from ..solution.pinn.health import mark_diverged
    from ..solution.pinn.train import train
    from ..symbolic.generated import load_generated

    device = resolve_device(args.device)  # refused (exit 2) before anything is read or written
    cfg = load_config(
        args.config,
        **{
            "optim.epochs": args.epochs,
            "optim.seed": args.seed,
            "validation.tol": args.tol,
            "validation.anchor": args.anchor,
        },
    )
    gen = load_generated(args.model)
    check_against_model(cfg.sampling, gen, args.config or "defaults")
    out = Path(args.out)
    before, _ = _saved_epochs(out)
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional: plain lines instead
        tqdm = None
    bars: list = []  # the epoch bar, opened at the first Adam epoch (the features method has none)

    def close_bar():
        while bars:
            bars.pop().close()

    def progress(h):
        if tqdm is not None and h.get("phase") == "adam":
            if not bars:
                bars.append(tqdm(total=cfg.optim.epochs, initial=h["epoch"] - 1, desc="train", file=sys.stderr))
            bars[0].set_postfix(loss=f"{h['loss']:.3e}", lr=f"{h.get('lr', 0):.1e}")
            bars[0].update(1)
            return
        line = _phase_line(h) if h.get("phase") != "adam" else json.dumps(h)
        if bars:
            bars[0].write(line, file=sys.stderr)
        else:
            print(line, file=sys.stderr, flush=True)

    try:
        with torch_settings(cfg.optim):  # the config's seed and threads, set here: train() sets neither
            sol = train(
                gen, cfg, out=out, resume=Path(args.resume) if args.resume else None, progress=progress, device=device
            )
    except KeyboardInterrupt:
        close_bar()
        after, epochs = _saved_epochs(out)
        if after is None or after == before:  # no epoch ended in this run: nothing was written
            state = "it is as it was" if before is not None else "nothing was written there"
            print(
                f"\ninterrupted before the first epoch ended: nothing was saved in {args.out} ({state})",
                file=sys.stderr,
            )
        else:
            print(
                f"\ninterrupted: the last completed epoch ({epochs}) is saved in {args.out} as a checkpoint, "
                f"which every command but --resume refuses (continue with --resume {args.out})",
                file=sys.stderr,
            )
        return 130
    finally:
        close_bar()
    why = mark_diverged(sol, out)  # marked in the folder: loading it is refused, so it is never used by mistake
    if why is not None:
        raise NumericalError(
            f"the training diverged: {why}; lower optim.lr_init (it is {cfg.optim.lr_init:g}). "
            f"{args.out} holds the diverged network, marked as such: eval and --resume refuse it"
        )
    summary = {k: v for k, v in sol.metrics.items() if k != "error_map"}
    summary["phases"] = _phases(sol.stats.get("history", []))
    print(json.dumps({"out": args.out, "seconds": round(sol.stats["seconds"], 2), **summary}))
    v = sol.metrics.get("validation", {})
    if v.get("status") == "above tolerance":
        worst = ", ".join(f"{n} {e:.2e}" for n, e in v["worst_by_name"].items() if e is not None)
        raise NumericalError(
            f"the trained network is above the tolerance {v['tol']:g} at "
            f"{v['nodes_with_reference'] - v['nodes_within_tol']} of {v['nodes_with_reference']} "
            f"error-map nodes (worst by name: {worst}); the Solution in {args.out} marks "
            "those regions invalid"
        )
    return 0


def add_train_command(sub) -> None:
    """Add the train subcommand to ``sub``."""
    t = sub.add_parser("train", help="train the PINN operator solver")
    t.add_argument("model", help="a derived model's name (generated/NAME/)")
    t.add_argument("--config", default=None, help="TOML file (see configs/)")
    t.add_argument("--epochs", type=int, default=None, help="Adam epochs of the trained network (optim.epochs)")
    t.add_argument("--seed", type=int, default=None, help="the seed of every random draw (optim.seed, default 0)")
    t.add_argument("--resume", default=None, help="continue the training saved in this folder")
    t.add_argument(
        "--tol",
        type=float,
        default=None,
        help="error tolerance of the validation (default 1e-4): exit 3 if the network is above it "
        "over too much of its domain",
    )
    t.add_argument("--anchor", default=None, help=ANCHOR_HELP + " (the config's validation.anchor)")
    t.add_argument("--device", default="cpu", help=DEVICE_HELP)
    t.add_argument("--out", required=True, help="the Solution folder to write (a checkpoint while training)")
    t.set_defaults(func=cmd_train)

"""Where the closed loop's tensors live: ``--device cpu|cuda|auto`` of ``simulate`` and ``grid``.

The RK4 loop, the plant, the stabilizer and the grid's Fourier feedforward run on the chosen
device; a Solution itself is evaluated where it is (numpy and CPU torch) and only while a
feedforward is built or for points outside its Fourier band (:func:`regsym.solution.feedforward.on_device`
moves those values). The plant through the generated C (``sim.c_plant``) is the CPU's; on another device the
plant is the generated torch code.
"""

from __future__ import annotations

DEVICES = ("cpu", "cuda", "auto")


def resolve_device(name: str):
    """cpu, cuda or auto (cuda where torch sees a CUDA device, else cpu) as a torch.device;
    OptionError (the option "device") for another name or cuda without a CUDA device."""
    import torch

    from .errors import OptionError

    if name not in DEVICES:
        raise OptionError("device", name, f"unknown device (choose from {', '.join(DEVICES)})")
    if name == "cpu":
        return torch.device("cpu")
    if torch.cuda.is_available():
        return torch.device("cuda")
    if name == "cuda":
        raise OptionError(
            "device",
            "cuda",
            f"no CUDA device here (torch {torch.__version__}, CUDA build: "
            f"{torch.version.cuda or 'none'}); use cpu or auto",
        )
    return torch.device("cpu")

"""Loading ``generated/<model>/``: the torch module, CasADi Functions, manifest; stale checks."""

from __future__ import annotations

import hashlib
import importlib.util
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from ..errors import InputError
from ..paths import GENERATED_DIR, resolve_model_path


@dataclass
class Generated:
    folder: Path
    manifest: dict

    @property
    def meta(self) -> dict:
        """The manifest's metadata: names, formulations, ranges."""
        return self.manifest["meta"]

    @property
    def name(self) -> str:
        """The model's name."""
        return self.manifest["model"]

    @property
    def code_hash(self) -> str:
        """One hash for all generated files (what a Solution records it was made with)."""
        return hashlib.sha256(json.dumps(self.manifest["files"], sort_keys=True).encode()).hexdigest()

    def _module(self, file: str, suffix: str):
        path = self.folder / file
        spec = importlib.util.spec_from_file_location(f"regsym_generated_{self.name}{suffix}", path)
        if spec is None or spec.loader is None:
            raise InputError(self.folder, file, "cannot be imported as a Python module")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    @cached_property
    def torch(self):
        """residuals_torch.py imported as a module (once per Generated)."""
        return self._module("residuals_torch.py", "")

    @cached_property
    def numpy(self):
        """residuals_numpy.py imported as a module (once per Generated), or None for code generated
        before it was (whose users then evaluate through torch)."""
        if "residuals_numpy.py" not in self.manifest.get("files", {}):
            return None
        return self._module("residuals_numpy.py", "_numpy")

    @property
    def tones(self) -> list[list[int]]:
        """The index pairs of each tone's states in exo_states (one tone, [[0, 1]], where the meta
        records none: every model derived before several tones were)."""
        return [list(t) for t in self.meta.get("exo_tones", [[0, 1]])]

    @property
    def biases(self) -> list[int]:
        """The indices of the constant biases (s = 0) in exo_states."""
        return list(self.meta.get("exo_biases", []))

    @property
    def bias_ranges(self) -> list[tuple[float, float]]:
        """(lo, hi) of each bias, in the order of :attr:`biases` (the model's exo_bias)."""
        names, ranges = self.meta["exo_states"], self.meta.get("exo_bias_ranges", {})
        return [(float(ranges[names[b]][0]), float(ranges[names[b]][1])) for b in self.biases]

    @property
    def family(self) -> dict[str, float]:
        """{name: nominal value} of the model's family parameters (columns of mu after the
        exosystem's parameters; empty for a model without a family)."""
        return {str(k): float(v) for k, v in self.meta.get("family", {}).items()}

    @property
    def discrete(self) -> bool:
        """Whether the model is in discrete time (x+ = f, w+ = s; a formulation's d1 is the unknown
        one step ahead, sigma(s(w)))."""
        return self.meta.get("time") == "discrete"

    def require_continuous(self, what: str) -> None:
        """InputError for a discrete-time model, which ``what`` supports in continuous time only so far."""
        if self.discrete:
            raise InputError(
                self.folder,
                "time",
                f"{what} supports continuous time so far; {self.name} is in discrete time (the orbit and disc "
                "collocation, the Taylor series, eval and simulate solve it)",
            )

    @property
    def one_tone(self) -> bool:
        """Whether the exosystem is one tone of two states (the paper's, every solver's)."""
        return len(self.tones) == 1 and not self.biases and len(self.meta["exo_states"]) == 2

    def require_one_tone(self, what: str) -> None:
        """InputError unless the exosystem is one tone of two states, which ``what`` (a solver, the
        closed loop) supports so far."""
        if self.one_tone:
            return
        raise InputError(
            self.folder,
            "exosystem",
            f"{what} supports one tone of two states so far; {self.name} has {len(self.tones)} tone(s) and "
            f"{len(self.biases)} bias(es): the torus collocation and the Taylor series solve it, eval evaluates it",
        )

    def casadi(self, function: str):
        """The generated CasADi Function ``function``, deserialized; InputError if there is none."""
        import casadi as ca

        path = self.folder / "casadi" / f"{function}.casadi"
        if not path.is_file():
            raise InputError(self.folder, function, "no such generated CasADi function")
        return ca.Function.deserialize(path.read_text())

    def c_source(self) -> Path:
        """The path of the generated C source of every CasADi function."""
        return self.folder / "casadi" / f"{self.name}_regsym.c"

    def formulation(self, name: str | None = None) -> dict:
        """The formulation ``name`` (None: the default) as its metadata dict with its name;
        InputError if it was not generated."""
        name = name or self.meta["default"]
        forms = self.meta["formulations"]
        if name not in forms:
            raise InputError(self.folder, "formulation", f"{name!r} not generated (have {', '.join(forms)})")
        return dict(forms[name], name=name)

    def residual_fn(self, formulation: str | None = None):
        """The torch residual function of the formulation."""
        return getattr(self.torch, f"{self.formulation(formulation)['name']}_residual")

    def reconstruct_fn(self, formulation: str | None = None):
        """The torch function that reconstructs (pi, c) from the formulation's jet."""
        return getattr(self.torch, f"{self.formulation(formulation)['name']}_reconstruct")

    def numpy_reconstruct_fn(self, formulation: str | None = None):
        """The NumPy function that reconstructs (pi, c) from the formulation's jet, or None where the
        code has no NumPy module."""
        module = self.numpy
        return None if module is None else getattr(module, f"{self.formulation(formulation)['name']}_reconstruct")


def load_generated(model: str | Path, root: Path | None = None, check_stale: bool = True) -> Generated:
    """The generated code of a model; InputError if missing, corrupt or stale."""
    model_path = resolve_model_path(model)
    name = model_path.stem
    folder = (Path(root) if root is not None else GENERATED_DIR) / name
    mpath = folder / "manifest.json"
    if not mpath.is_file():
        raise InputError(folder, "manifest.json", f"missing: run `regsym derive {name}`")
    try:
        manifest = json.loads(mpath.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(mpath, "manifest", f"not valid JSON ({exc})") from None
    for rel, digest in manifest.get("files", {}).items():
        p = folder / rel
        if not p.is_file() or hashlib.sha256(p.read_bytes()).hexdigest() != digest:
            raise InputError(folder, rel, f"missing or modified since generation: run `regsym derive {name}`")
    if check_stale and model_path.is_file():
        current = hashlib.sha256(model_path.read_bytes()).hexdigest()
        if current != manifest.get("model_sha256"):
            raise InputError(
                folder,
                "manifest.json",
                f"stale: {model_path.name} changed since generation; run `regsym derive {name}`",
            )
    return Generated(folder=folder, manifest=manifest)


def error_names(meta: dict) -> list[str]:
    """The names of a model's errors (rows of h): its ``error_names``, else e1..ep."""
    return list(meta.get("error_names") or [f"e{k + 1}" for k in range(int(meta["errors"]))])

"""Where regsym finds model files and the code generated from them.

By default the repository's ``models/`` and ``generated/``; the environment variables
``REGSYM_MODELS`` and ``REGSYM_GENERATED`` name other folders (an installation outside the
repository, or a user's own collection of models). This module imports nothing heavy: every
command reads it, and loading a Solution must not pay for sympy or CasADi.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def _folder(variable: str, default: Path) -> Path:
    value = os.environ.get(variable)
    return Path(value).expanduser().resolve() if value else default


MODELS_DIR = _folder("REGSYM_MODELS", REPO_ROOT / "models")
GENERATED_DIR = _folder("REGSYM_GENERATED", REPO_ROOT / "generated")


def resolve_model_path(name_or_path: str | Path) -> Path:
    """A model file's path: as given when it names a ``.py`` file or an existing path, else
    ``MODELS_DIR/<name>.py``."""
    p = Path(name_or_path)
    if p.suffix == ".py" or p.exists():
        return p.resolve()
    return (MODELS_DIR / f"{name_or_path}.py").resolve()

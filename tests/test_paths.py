"""Where models and generated code are found: the repository's folders by default, the
environment's REGSYM_MODELS / REGSYM_GENERATED otherwise; loading generated code needs neither
sympy nor CasADi."""

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str, **env) -> Any:  # the JSON the code prints
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env={**os.environ, **env}, check=True
    )
    return json.loads(out.stdout)


def test_loading_generated_code_imports_neither_sympy_nor_casadi():
    got = _python(
        "import json, sys\nfrom regsym.symbolic.generated import load_generated\ng = load_generated('pendulum')\n"
        "print(json.dumps({'heavy': [m for m in ('sympy', 'casadi') if m in sys.modules],"
        " 'rows': len(g.formulation()['rows'])}))"
    )
    assert got["heavy"] == [] and got["rows"] > 0


def test_model_and_generated_folders_follow_the_environment(tmp_path):
    got = _python(
        "import json\nfrom regsym import paths\n"
        "print(json.dumps([str(paths.resolve_model_path('mine')), str(paths.GENERATED_DIR)]))",
        REGSYM_MODELS=str(tmp_path / "m"),
        REGSYM_GENERATED=str(tmp_path / "g"),
    )
    assert got == [str((tmp_path / "m" / "mine.py").resolve()), str((tmp_path / "g").resolve())]
    default = _python(
        "import json\nfrom regsym import paths\nprint(json.dumps(str(paths.resolve_model_path('pendulum'))))",
        REGSYM_MODELS="",
    )
    assert default == str(ROOT / "models" / "pendulum.py") and Path(default).is_file()

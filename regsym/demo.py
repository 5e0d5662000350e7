"""`make demo`: the end-to-end job on the helicopter with defaults."""
from __future__ import annotations

import sys

from .cli import main as cli


def main() -> int:
    steps = [["derive", "helicopter"], ["trim", "helicopter"]]
    for argv in steps:
        print(f"$ regsym {' '.join(argv)}", flush=True)
        rc = cli(argv)
        if rc != 0:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())

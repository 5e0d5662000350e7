"""A sweep's folder ``DIR``: where each job's output and record live, and the digests that tell
whether a job is finished. Shared by :mod:`regsym.sweep.run` (the driver, which reads the records)
and :mod:`regsym.sweep.jobs` (a worker, which writes its job's record last).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

# the file of a job's output folder whose sha256 its record keeps (the folder is finished when it matches)
SIGNATURE = {"baseline": "solution.json", "train": "solution.json", "grid": "summary.json"}


def file_sha256(path: Path) -> str | None:
    """The sha256 of the file (hex), None where it cannot be read."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def job_folder(out: Path, name: str) -> Path:
    """The job's folder in the sweep folder: OUT/jobs/NAME."""
    return Path(out) / "jobs" / name


def record_path(out: Path, name: str) -> Path:
    """The job's record: OUT/records/NAME.json."""
    return Path(out) / "records" / f"{name}.json"


def read_record(out: Path, name: str) -> dict | None:
    """The job's record, or None if it is missing, unreadable or not a JSON object."""
    try:
        rec = json.loads(record_path(out, name).read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def solution_folder(out: Path, job: dict) -> Path:
    """The Solution a grid job simulates."""
    return job_folder(out, job["from_job"]) if "from_job" in job else Path(job["solution"])


def clean(v):
    """v, or None for a non-finite float (records and the table are strict JSON)."""
    return None if isinstance(v, float) and not math.isfinite(v) else v


def write_record(out, rec: dict) -> None:
    """The job's record ``DIR/records/NAME.json``, written atomically."""
    from ..fsutil import write_bytes_atomically

    def cleaned(x):
        if isinstance(x, dict):
            return {k: cleaned(v) for k, v in x.items()}
        if isinstance(x, list):
            return [cleaned(v) for v in x]
        return clean(x)

    write_bytes_atomically(
        record_path(Path(out), rec["job"]), (json.dumps(cleaned(rec), indent=1, allow_nan=False) + "\n").encode()
    )

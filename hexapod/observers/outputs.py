"""Run outputs: ``scenario.yaml``, ``timeseries.csv`` (streamed) and ``metrics.json``.

The CSV is written chunk by chunk while the run goes, so a run that stops early (divergence,
Ctrl-C) leaves a readable file holding every sample up to that moment.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

CSV_FORMAT = "%.10g"


class CsvSink:
    """Streams the timeseries to ``path`` (header: the column names, SI units)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fh = None

    def start(self, columns, scenario) -> None:
        self._fh = self.path.open("w", newline="")
        self._fh.write(",".join(columns) + "\n")
        self._fh.flush()

    def write(self, rows: np.ndarray) -> None:
        np.savetxt(self._fh, rows, fmt=CSV_FORMAT, delimiter=",")
        self._fh.flush()

    def close(self, metrics) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(_jsonable(metrics), indent=2) + "\n")


def read_timeseries(path: Path) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a ``timeseries.csv`` back: (columns, data)."""
    path = Path(path)
    with path.open() as fh:
        columns = tuple(fh.readline().strip().split(","))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return columns, data

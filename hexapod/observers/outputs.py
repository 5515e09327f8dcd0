"""Run outputs: ``scenario.yaml``, ``timeseries.csv`` (streamed) and ``metrics.json``.

The CSV is written chunk by chunk while the run goes, so a run that stops early (divergence,
Ctrl-C) leaves a readable file holding every sample up to that moment.
"""

from __future__ import annotations

import errno
import json
import math
import os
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

    def abort(self) -> None:
        """After a failed write (disk full): close, and cut the file to its last whole row."""
        if self._fh is not None:
            try:
                self._fh.close()
            except OSError:
                pass
            self._fh = None
        cut_to_last_line(self.path)


def cut_to_last_line(path: Path) -> None:
    """Truncate a text file after its last newline (a torn last row is dropped; truncating
    needs no free space)."""
    path = Path(path)
    if not path.exists():
        return
    with path.open("r+b") as fh:
        size = fh.seek(0, 2)
        pos, block = size, 1 << 16
        while pos > 0:
            start = max(0, pos - block)
            fh.seek(start)
            chunk = fh.read(pos - start)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                if start + nl + 1 < size:
                    fh.truncate(start + nl + 1)
                return
            pos = start
        fh.truncate(0)


#: A run stops (status "io_error", exit 4) when less than this is left free on the disk of
#: its folder, so that every output can still be closed whole: the recordings' last chunks
#: and indices, metrics.json. Checked once per chunk of samples, not per step.
MIN_FREE_BYTES = 8 << 20


class DiskGuard:
    """The first observer of a run: raises ENOSPC before the disk is full (MIN_FREE_BYTES),
    so that no output is torn and the recordings still open."""

    def __init__(self, folder: Path, min_free: int = MIN_FREE_BYTES):
        self.folder = Path(folder)
        self.min_free = min_free

    def _check(self) -> None:
        st = os.statvfs(self.folder)
        free = st.f_bavail * st.f_frsize
        if free < self.min_free:
            raise OSError(errno.ENOSPC, f"the disk is nearly full ({free / 2**20:.2f} MiB free, "
                          f"a run stops below {self.min_free / 2**20:g} MiB)")  # fmt: skip

    def start(self, columns, scenario) -> None:
        self._check()

    def write(self, rows) -> None:
        self._check()

    def close(self, metrics) -> None:
        pass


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
    write_atomic(path, json.dumps(_jsonable(metrics), indent=2) + "\n")


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it over ``path``: a
    failed write (disk full) leaves the old file or none, never a torn one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("w") as fh:
            fh.write(text)
            fh.flush()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_timeseries(path: Path) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a ``timeseries.csv`` back: (columns, data)."""
    path = Path(path)
    with path.open() as fh:
        columns = tuple(fh.readline().strip().split(","))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return columns, data

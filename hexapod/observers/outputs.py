"""Run outputs: ``scenario.yaml``, the time series (streamed) and ``metrics.json``.

The time series (``output.timeseries``) is ``timeseries.parquet`` (default: typed float64
columns, Snappy-compressed, one row group per ``PARQUET_ROW_GROUP`` samples, encoded in a
writer thread while the simulation runs) or ``timeseries.csv`` (10 significant digits,
flushed every chunk of 250 samples). Either is written chunk by chunk while the run goes,
so a run that stops early (divergence, Ctrl-C, SIGTERM, a full disk) leaves a readable file
holding every sample up to that moment. After a hard kill (SIGKILL, power loss) the CSV
still holds every whole row; the Parquet file lacks its footer and cannot be read (choose
``csv`` where that matters). :func:`read_timeseries` reads both.
"""

from __future__ import annotations

import errno
import json
import math
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

CSV_FORMAT = "%.10g"
FLUSH_EVERY_S = 2.0  # rows wait at most this long for their writer [s of wall time]
FLUSH_ROWS = 1000  # ... or are sent once this many wait (Rerun: ~10 ms of CPU per block)
#: A writer thread that falls behind makes :meth:`Buffered.write` wait once this many rows
#: wait for it: the rows in memory stay bounded (about 2.3 kB each for the hexapod) however
#: long the walk, and the run goes at its slowest writer's pace, as it would end anyway.
BACKLOG_ROWS = 8 * FLUSH_ROWS


class Buffered:
    """A sink whose encoding and writing run in a writer thread of its own.

    :meth:`start` only starts the thread: it imports the writer's library and logs the
    static data (:meth:`_open`) while the simulation runs. :meth:`write` queues the rows
    (the caller's blocks are not copied: they are not changed after); the thread hands
    them to :meth:`_send` in blocks of ``block_rows`` (at most ``FLUSH_ROWS``) rows, or
    all that waits once it has waited ``FLUSH_EVERY_S`` of wall time (one call per entity
    per block is what costs, not the number of rows), and the rest at :meth:`close`, which
    waits for the thread and ends the file (:meth:`_finish`). The compiled step loop runs
    without the GIL, so the thread works (on another core, if one is free) while the next
    rows are simulated. A thread that falls behind by ``BACKLOG_ROWS`` rows makes
    :meth:`write` wait for it (bounded memory). An error of the thread (an I/O error) is
    raised in the caller at its next :meth:`write` or at :meth:`close`.
    """

    _thread: threading.Thread | None = None
    #: a block is sent as soon as this many rows wait (or FLUSH_ROWS, if fewer): larger
    #: blocks cost less, smaller ones leave less to do after the last step
    block_rows = FLUSH_ROWS

    def start(self, columns, scenario) -> None:
        self._cv = threading.Condition()
        self._blocks: list[np.ndarray] = []
        self._waiting = 0
        self._closing = False
        self._aborted = False
        self._metrics = None
        self._error: BaseException | None = None
        name = f"hexapod-{type(self).__name__}"
        self._thread = threading.Thread(
            target=self._work, args=(columns, scenario), name=name, daemon=True
        )
        self._thread.start()

    def write(self, rows: np.ndarray) -> None:
        if self._error is not None:
            raise self._error
        with self._cv:
            self._blocks.append(rows)
            self._waiting += rows.shape[0]
            if self._waiting >= self._block():
                self._cv.notify_all()
            while (self._waiting > BACKLOG_ROWS and self._error is None
                   and self._thread is not None and self._thread.is_alive()):  # fmt: skip
                self._cv.wait(timeout=1.0)  # the writer takes the rows and says so

    def close(self, metrics) -> None:
        """Send what waits, end the file (``metrics``: the run's, None if unfinished) and
        wait for the writer thread. Closing twice is harmless."""
        if self._thread is None:
            return
        with self._cv:
            self._closing, self._metrics = True, metrics
            self._cv.notify_all()
        self._thread.join()  # (a Ctrl-C here leaves the thread for a second close)
        self._thread = None
        if self._error is not None:
            raise self._error

    def _stop(self) -> None:
        """Drop what waits and stop the writer thread, waiting for it at most 2 s."""
        if self._thread is None:
            return
        with self._cv:
            self._closing = self._aborted = True
            self._blocks, self._waiting = [], 0
            self._cv.notify_all()
        self._thread.join(timeout=2.0)
        self._thread = None

    def _work(self, columns, scenario) -> None:
        try:
            self._open(columns, scenario)
            closing = False
            while not closing:
                block = self._block()
                with self._cv:
                    due = self._cv.wait_for(lambda: self._closing or self._waiting >= self._block(),
                                            timeout=FLUSH_EVERY_S)  # fmt: skip
                    blocks, self._blocks, self._waiting = self._blocks, [], 0
                    closing = self._closing
                    self._cv.notify_all()  # a write waiting on the backlog goes on
                if not blocks:
                    continue
                rows = np.concatenate(blocks) if len(blocks) > 1 else blocks[0]
                # whole blocks (cut where the run's rows reach multiples of ``block``, however
                # they came); the rest waits for more, unless this is the end or it waited
                # FLUSH_EVERY_S
                end = rows.shape[0] if closing or not due else rows.shape[0] // block * block
                for k in range(0, end, block):
                    if self._aborted:
                        break
                    self._send(rows[k : min(k + block, end)])
                if end < rows.shape[0]:
                    with self._cv:
                        self._blocks.insert(0, rows[end:])
                        self._waiting += rows.shape[0] - end
            if not self._aborted:
                self._finish(self._metrics)
        except BaseException as err:  # handed to the caller (write, close)
            self._error = err

    def _block(self) -> int:
        return min(self.block_rows, FLUSH_ROWS)

    def _open(self, columns, scenario) -> None:
        raise NotImplementedError

    def _send(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _finish(self, metrics) -> None:
        raise NotImplementedError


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


#: The time-series file of each ``output.timeseries`` format.
TIMESERIES_FILES = {"parquet": "timeseries.parquet", "csv": "timeseries.csv"}
#: Samples per Parquet row group: the one buffer the writer holds (290 columns of float64:
#: 38 MB for the hexapod). The footer's metadata, held until the file is closed, grows by
#: about 0.2 MB per group written, twice that while the footer is written (a 600 s walk at
#: 1 kHz: 37 groups; docs/bench.md "end to end", memory by walk length). Larger groups
#: encode faster and grow less, smaller ones hold less.
PARQUET_ROW_GROUP = 16384
#: The Parquet writer's settings (docs/bench.md "end to end"): no dictionary for float
#: columns; Snappy, the codec every Parquet reader has (MATLAB's, Spark's), about as fast as
#: LZ4 and 17 % cheaper in CPU than zstd level 1 for 12 % more bytes.
PARQUET_OPTIONS = {"compression": "snappy", "use_dictionary": False}


def timeseries_file(folder: Path) -> Path | None:
    """The time-series file of a run folder (Parquet or CSV), None if it has none."""
    for name in TIMESERIES_FILES.values():
        if (Path(folder) / name).is_file():
            return Path(folder) / name
    return None


def timeseries_sink(folder: Path, fmt: str):
    """The sink writing ``fmt`` (``output.timeseries``) into ``folder``."""
    path = Path(folder) / TIMESERIES_FILES[fmt]
    return ParquetSink(path) if fmt == "parquet" else CsvSink(path)


class ParquetSink(Buffered):
    """Streams the time series to a Parquet file: one float64 column per channel (the
    names of :func:`hexapod.sim.timeseries_columns`, SI units), the resolved scenario in the
    file's metadata (``hexapod.scenario``, YAML). pyarrow is imported and the rows encoded in
    the writer thread (:class:`Buffered`), while the simulation runs."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows = 0  # written to the file
        self.last_t = 0.0  # t [s] of the last row written
        self._writer = None
        self._buf: np.ndarray | None = None  # (columns, PARQUET_ROW_GROUP): the next group
        self._fill = 0

    def _open(self, columns, scenario) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from hexapod import __version__
        from hexapod import vocabulary as V

        fields, units = [], {}
        for c in columns:  # each column's unit and description, from the vocabulary
            ch = V.channel(c)
            units[c] = V.unit_of(c)
            meta = {"unit": units[c], "description": f"{ch.description} ({ch.sampling})"}
            fields.append(pa.field(c, pa.float64(), metadata=meta))
        meta = {"hexapod.version": __version__, "hexapod.scenario": scenario.resolved().to_yaml(),
                "hexapod.units": json.dumps(units),
                # pandas restores it as DataFrame.attrs: df.attrs["units"][column]
                "PANDAS_ATTRS": json.dumps({"units": units})}  # fmt: skip
        self._schema = pa.schema(fields, metadata=meta)
        self._pa = pa
        # column-major: a row group's columns are contiguous slices of it (zero copy); no
        # longer than the run (a short walk touches no more memory than its samples)
        samples = -(-scenario.steps // scenario.steps_per_sample) + 1
        self._group = min(PARQUET_ROW_GROUP, samples)
        self._buf = np.empty((len(columns), self._group))
        self._writer = pq.ParquetWriter(self.path, self._schema, **PARQUET_OPTIONS)

    def _send(self, rows: np.ndarray) -> None:
        """Rows into the row group being filled (transposed once); a full one is written."""
        done = 0
        while done < rows.shape[0]:
            take = min(rows.shape[0] - done, self._group - self._fill)
            self._buf[:, self._fill : self._fill + take] = rows[done : done + take].T
            self._fill += take
            done += take
            if self._fill == self._group:
                self._write_group()

    def _write_group(self) -> None:
        n, pa = self._fill, self._pa
        if not n:
            return
        # zero-copy views of the columns (pa.array's first numpy conversion alone costs
        # about 0.25 s per process); encoded before write_table returns, so the buffer is
        # free to take the next group
        arrays = [pa.Array.from_buffers(pa.float64(), n, [None, pa.py_buffer(c)])
                  for c in self._buf[:, :n]]  # fmt: skip
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self._schema),
                                 row_group_size=n)  # fmt: skip
        self.rows += n
        self.last_t = float(self._buf[0, n - 1])
        self._fill = 0

    def _finish(self, metrics) -> None:
        self._write_group()
        self._close_writer()

    def _close_writer(self) -> None:
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()  # the footer: from here the file reads

    def abort(self) -> None:
        """After a failed write: stop the thread, then end the file with the row groups
        written (its footer), if the disk still takes it."""
        self._stop()
        try:
            self._close_writer()
        except Exception:
            pass


def read_timeseries(path: Path) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a ``timeseries.parquet`` or ``timeseries.csv`` back: (columns, data), data a
    float64 array (samples, columns)."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except Exception as err:  # pyarrow.ArrowInvalid: no footer (a hard kill), not Parquet
            raise ValueError(
                f"{path} cannot be read as Parquet ({err}); a run killed hard (SIGKILL, power "
                "loss) leaves it without its footer: its rows are lost. Runs whose rows must "
                "survive a hard kill write CSV (output.timeseries: csv)"
            ) from None
        data = np.column_stack([c.to_numpy() for c in table.columns]) if table.num_columns else None
        if data is None or not table.num_rows:
            data = np.zeros((0, table.num_columns))
        return tuple(table.column_names), np.asarray(data, dtype=float)
    with path.open() as fh:
        columns = tuple(fh.readline().strip().split(","))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return columns, data

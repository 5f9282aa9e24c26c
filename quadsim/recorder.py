"""Write Rerun recordings in a background process while the simulation goes on.

Importing rerun and serializing a recording cost about as much as simulating the paper
scenario; on a second core they overlap with it instead of adding to it. This module
does not import rerun itself, so the command line stays light.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from quadsim.errors import QuadsimError
from quadsim.results import RunRecord


class RecordingError(QuadsimError, RuntimeError):
    """A recording could not be written; the message says which and why."""


def _writer_main(jobs, errors) -> None:
    from quadsim.recording import write_recording  # the rerun import happens here, in parallel

    while True:
        job = jobs.get()
        if job is None:
            return
        path, records, compare = job
        try:
            write_recording(Path(path), records, compare=compare)
        except Exception as exc:  # reported to the parent, which raises it
            errors.put(f"{path}: {type(exc).__name__}: {exc}")


class RecordingWriter:
    """A context manager that writes ``.rrd`` files in a worker process.

    ``submit`` returns at once; leaving the ``with`` block waits for every file and
    raises :class:`RecordingError` if one failed.
    """

    def __init__(self) -> None:
        # fork starts at once with this process's imports; the parent holds no threads or GL
        # state at this point. Elsewhere spawn is the only start method.
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        context = multiprocessing.get_context(method)
        self._jobs = context.Queue()
        self._errors = context.Queue()
        self._process = context.Process(target=_writer_main, args=(self._jobs, self._errors), daemon=True)

    def __enter__(self) -> RecordingWriter:
        self._process.start()
        return self

    def submit(self, path: Path, records: Sequence[RunRecord], *, compare: bool) -> None:
        """Queue one recording: ``records`` written to ``path`` (see :func:`quadsim.recording.write_recording`)."""
        self._jobs.put((str(path), list(records), compare))

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None):
        self._jobs.put(None)
        self._process.join()
        failures = []
        while not self._errors.empty():
            failures.append(self._errors.get())
        if self._process.exitcode != 0:
            failures.append(f"the recording process exited with code {self._process.exitcode}")
        if failures and exc is None:
            raise RecordingError("could not write the recording " + failures[0])

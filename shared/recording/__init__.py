"""Run files: every bus publication of a run in one MCAP file (see ``format``)."""

from shared.recording.format import RunFileError, run_parts
from shared.recording.reader import Record, RunFile, RunReader, read_run
from shared.recording.writer import RunWriter

__all__ = ["Record", "RunFile", "RunFileError", "RunReader", "RunWriter", "read_run",
           "run_parts"]

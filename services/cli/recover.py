"""`saguri recover RUN.mcap`: a run cut short by a killed recorder (every part and segment)
-> one finished, indexed MCAP file that any MCAP reader reads, like `mcap recover`.

Every intact record is kept with its original bytes, times and sequence, with the run's
metadata and attached models; the new file's end record says where the sources were cut.
The sources are left as they are. Exit code 0, or 2 when the run cannot be read.
"""

from __future__ import annotations

from shared.recording import RunFileError
from shared.recording.recover import default_output, recover_run


def register(sub) -> None:
    p = sub.add_parser("recover", help="turn a cut-short run (killed recorder) into one "
                       "finished, indexed MCAP file", description=__doc__)
    p.add_argument("run", help="run file (runs/<run-id>.mcap); its later parts and "
                   "segments are read too")
    p.add_argument("--out", "-o", metavar="OUT.mcap",
                   help="output file (default: <run-id>.recovered.mcap beside the run)")
    p.add_argument("--force", action="store_true", help="replace OUT if it exists")
    p.add_argument("--salvage", action="store_true",
                   help="keep each file up to a corrupt record instead of refusing the run")
    p.set_defaults(func=_run)


def _run(args) -> int:
    try:
        out = args.out or default_output(args.run)
        got = recover_run(args.run, out, overwrite=args.force, salvage=args.salvage)
    except OSError as e:  # a RunFileError is already one error line, exit code 2
        raise RunFileError(f"recover: {e}") from None
    segs = ", ".join(f"{s['segment']} ({'finished' if s['finished'] else 'unfinished'})"
                     for s in got.segments)
    print(f"recovered {got.messages} messages from {len(got.sources)} file(s) "
          f"({', '.join(got.sources)}; segments {segs}) into {got.out}")
    if got.models:
        print(f"models attached: {', '.join(got.models)}")
    for note in got.truncated:
        print(f"note: {note}")
    for note in got.corrupt:
        print(f"salvaged: {note}")
    return 0

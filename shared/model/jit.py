"""numba for the statistics core, with an on-disk cache that follows every source edit.

numba's cache (``cache=True``) is invalidated only when a kernel's own file changes, not when a
helper it inlines from a sibling module does (``fastrng.step`` in the samplers, ``gibbs_moves``
in ``gibbs``): a stale kernel would run. The core's kernel modules take ``njit`` / ``prange``
from here, which first points numba's cache at a directory named by a hash of every source file
of this package: an edit anywhere recompiles once, an unchanged tree reuses its cache. The root
is ``NUMBA_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/saguri/numba`` (``~/.cache``), else, where
neither is writable, the temporary directory.

It also sets ``OMP_WAIT_POLICY=passive`` (unless set) before numba loads its OpenMP threading
layer: idle OpenMP threads then sleep instead of spinning, and a spinning thread on a shared
core takes the time of the thread that the parallel region waits for (measured in
``saguri bench model --load 2``; README, Benchmarks).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "passive")  # before numba loads libgomp

import numba  # noqa: E402
from numba import njit, prange  # noqa: E402

__all__ = ["njit", "prange", "source_hash", "cache_dir"]


def source_hash(package_dir: Path | str = Path(__file__).parent) -> str:
    """16 hex digits of SHA-256 over the names and bytes of the package's *.py files."""
    h = hashlib.sha256()
    for f in sorted(Path(package_dir).glob("*.py")):
        h.update(f.name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def cache_dir() -> str:
    """The directory numba caches this package's kernels in (created)."""
    roots = [os.environ.get("NUMBA_CACHE_DIR"),
             os.path.join(os.environ.get("XDG_CACHE_HOME")
                          or os.path.join(os.path.expanduser("~"), ".cache"), "saguri", "numba"),
             os.path.join(tempfile.gettempdir(), f"saguri-numba-{os.getuid()}")]
    digest = source_hash()
    for root in roots:
        if root and _writable(os.path.join(root, digest)):
            return os.path.join(root, digest)
    raise OSError(f"no writable directory for numba's cache among {[r for r in roots if r]}")


numba.config.CACHE_DIR = cache_dir()

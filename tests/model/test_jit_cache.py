"""numba's cache for the statistics core is keyed by the whole package's sources, so an edit to
an inlined helper in another module cannot leave a stale compiled kernel in use."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numba

import shared.model.ig_kernels  # noqa: F401  (a kernel module: sets the cache directory)
from shared.model import jit


def test_kernels_cache_under_the_hash_of_the_package_sources():
    assert numba.config.CACHE_DIR == jit.cache_dir()
    assert os.path.basename(numba.config.CACHE_DIR) == jit.source_hash()
    assert os.access(numba.config.CACHE_DIR, os.W_OK)


def test_the_hash_follows_any_source_edit(tmp_path):
    pkg = tmp_path / "pkg"
    shutil.copytree(Path(jit.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = jit.source_hash(pkg)
    assert before == jit.source_hash()  # the same bytes, the same key
    helper = pkg / "fastrng.py"
    text = helper.read_text()
    helper.write_text(text + "\n# an edit in a helper module\n")
    assert jit.source_hash(pkg) != before
    helper.write_text(text)
    assert jit.source_hash(pkg) == before
    helper.rename(pkg / "fastrng2.py")  # a renamed file counts too
    assert jit.source_hash(pkg) != before


def test_an_unwritable_root_falls_back(tmp_path, monkeypatch):
    blocked = tmp_path / "file-not-dir"
    blocked.write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocked))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit.cache_dir() == str(tmp_path / "xdg" / "saguri" / "numba" / jit.source_hash())


_GAINS = """
import numpy as np
from shared.model.infogain import information_gains
from types import SimpleNamespace
rng = np.random.default_rng(3)
phis = tuple(np.vstack([rng.dirichlet(np.full(25, 0.3), 8), np.full(25, 1 / 25)]) for _ in range(3))
params = SimpleNamespace(modalities=("a", "b", "c"), phi=phis, n_features=np.array([200] * 3))
out = []
for conc in (0.3, 30.0):  # well-separated particles (sparse posteriors) and near-identical ones
    parts = rng.dirichlet(np.full(9, conc), size=600)
    for target in ("category", "particle"):
        g = information_gains(parts, params, ["a", "b", "c"], seed=1, target=target)
        out += [g[m].value for m in "abc"]
print(np.array(out).tobytes().hex())
"""


def test_a_fresh_compile_and_the_cached_kernels_give_the_same_bits(tmp_path):
    """Two processes on one new numba cache: the first compiles the IG kernels, the second
    loads them. Fast-math reassociation in a float32 reduction once made these differ in the
    last bits, so a planner process and an in-process replay disagreed."""
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    root = Path(__file__).resolve().parents[2]
    runs = [subprocess.run([sys.executable, "-c", _GAINS], env=env, cwd=root, check=True,
                           capture_output=True, text=True, timeout=600).stdout.strip()
            for _ in range(2)]
    assert runs[0] and runs[0] == runs[1]

"""Stale numba caches are removed when a compiled module's source changes (aerofit._numba_cache).

Known answer by construction: a temporary package tree with one kernel module and fake cache
files; changing a source that uses njit removes them, a change elsewhere does not.
"""

from __future__ import annotations

from pathlib import Path

from aerofit._numba_cache import invalidate_stale


def _tree(tmp: Path) -> tuple[Path, Path, Path]:
    root = tmp / "pkg"
    (root / "__pycache__").mkdir(parents=True)
    (root / "kern.py").write_text("from numba import njit\n@njit(cache=True)\ndef f(x):\n    return x\n")
    (root / "plain.py").write_text("X = 1\n")
    cache = root / "__pycache__" / "kern.f-3.py311.nbi"
    cache.write_text("index")
    return root, root / "__pycache__" / "stamp", cache


def test_cache_removed_only_when_a_kernel_source_changes(tmp_path: Path) -> None:
    root, stamp, cache = _tree(tmp_path)
    assert invalidate_stale(root, stamp)  # no stamp yet: caches of unknown provenance go
    assert not cache.exists() and stamp.exists()
    cache.write_text("index")
    assert not invalidate_stale(root, stamp) and cache.exists()  # nothing changed
    (root / "plain.py").write_text("X = 2\n")
    assert not invalidate_stale(root, stamp) and cache.exists()  # not a compiled module
    (root / "kern.py").write_text("from numba import njit\n@njit(cache=True)\ndef f(x):\n    return 2 * x\n")
    assert invalidate_stale(root, stamp) and not cache.exists()


def test_a_constants_module_a_kernel_imports_counts_as_compiled(tmp_path: Path) -> None:
    # A kernel freezes the module-level constants it reads from other modules (the packed
    # layouts): a module the kernel imports, directly or through another, invalidates the caches
    # although it has no njit; an unrelated one still does not.
    root, stamp, cache = _tree(tmp_path)
    (root / "sub").mkdir()
    (root / "sub" / "__init__.py").write_text("")
    (root / "sub" / "layout.py").write_text("from ..deeper import N\nM = N + 1\n")
    (root / "deeper.py").write_text("N = 23\n")
    (root / "kern.py").write_text("from numba import njit\nfrom .sub import layout\nfrom .sub.layout import (\n"
                                  "    M,\n)\n@njit(cache=True)\ndef f(x):\n    return x + M\n")
    invalidate_stale(root, stamp)
    cache.write_text("index")
    (root / "deeper.py").write_text("N = 26\n")
    assert invalidate_stale(root, stamp) and not cache.exists()
    cache.write_text("index")
    (root / "plain.py").write_text("X = 3\n")
    assert not invalidate_stale(root, stamp) and cache.exists()

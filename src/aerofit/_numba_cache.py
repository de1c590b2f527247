"""Invalidate aerofit's numba caches when any compiled module's source changes.

numba keys a cached kernel on its own file's timestamp, but many kernels here inline functions
from other modules (``sim._integrate`` inlines ``sim.eom``, ``sim._aero`` and ``sim.sensors``;
``estimate._oe_kernel`` inlines the simulator), and a change there — a new packed layout, say —
leaves the cached machine code silently computing with the old one (a stale cache gave wrong
thrust and failed every trim). A compiled function also freezes the module-level constants it
reads from other modules (the packed layouts of ``sim._layout``, the model variables of
``aero.model``), so those modules count too. At import, a hash of the sources of every module
that uses ``njit`` and of every package module they import (transitively) is compared with the
one stored beside the caches; when they differ, every ``*.nbi``/``*.nbc`` file of the package is
removed and the kernels recompile on first use. Read-only installs (no permission to write the
stamp) are left as they are.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-sources.sha256"


_RELATIVE_IMPORT = re.compile(rb"^\s*from\s+(\.+)([\w.]*)\s+import\s+(\(?[\w\s,]+)", re.MULTILINE)


def _imported(root: Path, path: Path, text: bytes) -> list[Path]:
    """The package modules *path* imports with ``from .x import y`` (y may be a module)."""
    out = []
    for dots, mod, names in _RELATIVE_IMPORT.findall(text):
        base = path.parent
        for _ in range(len(dots) - 1):
            base = base.parent
        target = base.joinpath(*mod.decode().split(".")) if mod else base
        cands = [target.with_suffix(".py"), target / "__init__.py"]
        for name in re.findall(rb"\w+", names):
            cands.append(target / f"{name.decode()}.py")
        out += [c for c in cands if c.is_file() and root in c.parents]
    return out


def sources_hash(root: Path = _ROOT) -> str:
    texts: dict[Path, bytes] = {}
    for p in sorted(root.rglob("*.py")):
        try:
            texts[p] = p.read_bytes()
        except OSError:
            continue
    todo = [p for p, text in texts.items() if b"njit" in text]
    seen = set(todo)
    while todo:
        p = todo.pop()
        for q in _imported(root, p, texts[p]):
            if q not in seen and q in texts:
                seen.add(q)
                todo.append(q)
    h = hashlib.sha256()
    for p in sorted(seen):
        h.update(str(p.relative_to(root)).encode() + b"\0" + texts[p] + b"\0")
    return h.hexdigest()


def invalidate_stale(root: Path = _ROOT, stamp: Path = _STAMP) -> bool:
    """Remove the package's numba cache files if the compiled sources changed since the stamp
    was written; returns whether it did."""
    digest = sources_hash(root)
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    for f in [*root.rglob("__pycache__/*.nbi"), *root.rglob("__pycache__/*.nbc")]:
        try:
            f.unlink()
        except OSError:
            pass
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_suffix(f".{digest[:8]}.tmp")
        tmp.write_text(digest)
        tmp.replace(stamp)
    except OSError:
        pass
    return True

"""Invalidate aerofit's numba caches when any compiled module's source changes.

numba keys a cached kernel on its own file's timestamp, but many kernels here inline
functions from other modules (``sim._integrate`` inlines ``sim.eom``, ``sim._aero`` and
``sim.sensors``; ``estimate._oe_kernel`` inlines the simulator), and a change there — a new
packed layout, say — leaves the cached machine code silently computing with the old one (a
stale cache gave wrong thrust and failed every trim).  So at import, a hash of the sources of
every module that uses ``njit`` is compared with the one stored beside the caches; when they
differ, every ``*.nbi``/``*.nbc`` file of the package is removed and the kernels recompile on
first use.  Read-only installs (no permission to write the stamp) are left as they are.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-sources.sha256"


def sources_hash(root: Path = _ROOT) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        try:
            text = p.read_bytes()
        except OSError:
            continue
        if b"njit" in text:
            h.update(str(p.relative_to(root)).encode() + b"\0" + text + b"\0")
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

import os
import sqlite3
from collections.abc import Callable
from pathlib import Path

import pytest

# Keep numba's cache out of the source tree and make matplotlib headless in CI.
os.environ.setdefault("MPLBACKEND", "Agg")


def _database_is_consistent(path: Path) -> None:
    """SQLite integrity and foreign-key checks pass, and every revision has its file with its hash."""
    from aerofit.store import Database

    con = sqlite3.connect(path / "catalog.sqlite")
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert con.execute("PRAGMA foreign_key_check").fetchall() == []
    finally:
        con.close()
    with Database.open(path) as db:
        assert db.verify() == []


@pytest.fixture
def assert_database_consistent() -> Callable[[Path], None]:
    """The check of a database after a fault (killed worker, killed write, interrupted run)."""
    return _database_is_consistent

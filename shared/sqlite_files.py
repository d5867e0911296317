"""What is wrong with an SQLite file, read without writing a byte: the coordinator's journal and the
learner's trial store check their files with it before they open them for writing.

    from graspling.shared.sqlite_files import sqlite_damage
    problem = sqlite_damage(Path("runs/quick/coordinator.sqlite"))  # None when it looks whole
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

SQLITE_MAGIC = b"SQLite format 3\x00"


def read_only(path: Path) -> sqlite3.Connection:
    """A connection that cannot write to ``path`` (SQLite's ``mode=ro``)."""
    return sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)


def sqlite_damage(path: Path) -> str | None:
    """What is wrong with an existing SQLite file; None if it looks whole.

    Empty, no SQLite header, shorter than the page count its header states (cut short), or what
    SQLite's ``quick_check`` finds.
    """
    size = path.stat().st_size
    if size == 0:
        return "the file is empty (0 bytes)"
    with path.open("rb") as file:
        header = file.read(100)
    if len(header) < 100 or not header.startswith(SQLITE_MAGIC):
        return "not an SQLite database (its header is garbled)"
    page_size = int.from_bytes(header[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(header[28:32], "big")
    if header[24:28] == header[92:96] and size < page_size * pages:  # the header's page count is current
        return f"cut short: {size} bytes of the {page_size * pages} its header states"
    try:
        database = read_only(path)
        try:
            verdict = database.execute("PRAGMA quick_check").fetchone()[0]
        finally:
            database.close()
    except sqlite3.DatabaseError as error:
        return f"damaged ({error})"
    return None if verdict == "ok" else f"damaged (quick_check: {verdict})"

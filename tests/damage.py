"""The three damages a file of a run folder meets (a disk full, a copy cut short, a stray write), for the
tests of the journal and the trial store: each a function of the file's bytes, with the words that the
one-line error names it by."""

from __future__ import annotations

from collections.abc import Callable


def _empty(data: bytes) -> bytes:
    return b""


def _cut_in_half(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _garbled_header(data: bytes) -> bytes:
    return b"\x00garbled\x00" * 10 + data[100:]


DAMAGES: dict[str, tuple[Callable[[bytes], bytes], str]] = {
    "empty": (_empty, "empty"),
    "cut-in-half": (_cut_in_half, "cut short"),
    "garbled-header": (_garbled_header, "garbled"),
}

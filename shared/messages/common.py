"""Messages every service uses: the empty request, the structured error, a pose."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from graspling.shared.codec import array_field


@dataclass(frozen=True)
class Empty:
    """A request that carries nothing (the catalog, the geometry, the truth, the calibration)."""

    SCHEMA: ClassVar[str] = "Empty"
    VERSION: ClassVar[int] = 1


@dataclass(frozen=True)
class ErrorReply:
    """The structured error every rpc answers instead of a result when it cannot do what was asked.

    ``code`` is one of: ``bad_request`` (malformed bytes, wrong schema, shape, dtype, NaN),
    ``unreachable`` (a target outside the workspace or joint limits), ``not_ready`` (the service lacks
    what it needs yet: no frame, no model), ``not_found`` (unknown object, model or id),
    ``timeout`` (the work overran its deadline), ``failed`` (the work ran and went wrong),
    ``busy`` (another owner holds the arm's lease; the message names the holder),
    ``internal`` (a bug: the service stays up and says so).
    """

    SCHEMA: ClassVar[str] = "Error"
    VERSION: ClassVar[int] = 1

    code: str
    message: str
    field: str | None = None


@dataclass(frozen=True)
class Pose:
    """A rigid pose: position (m) and orientation as a unit quaternion (x, y, z, w)."""

    SCHEMA: ClassVar[str] = "Pose"
    VERSION: ClassVar[int] = 1

    position: np.ndarray = array_field("<f8", (3,), doc="m")
    orientation: np.ndarray = array_field("<f8", (4,), doc="unit quaternion x, y, z, w")


@dataclass(frozen=True)
class Echo:
    """A small request answered with itself: the rpc benchmark's and the tests' probe."""

    SCHEMA: ClassVar[str] = "Echo"
    VERSION: ClassVar[int] = 1

    seq: int
    data: bytes = b""  # opaque filler, to size the message

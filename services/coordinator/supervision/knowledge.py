"""Which knowledge the simulated caregiver of a run goes by, made by a scan when the catalog has none.

The person of stage 2 (and of the operator's stage 1) knows where each object grasps: its success regions,
measured (docs/caregiver.md). caregiver-sim ships the knowledge of icub-sim's own catalog. A run on
another catalog (``--catalog``) needs the knowledge of *its* objects before the person can guide the hand:
this module finds it in the cache (``.graspling/knowledge/<catalog digest>.json``, keyed by the catalog's
content, meshes included) or makes it there with ``graspling knowledge --scan`` (a subprocess: the scan is
the CLI's lab, which no service imports), and says which it was, for the report.
"""

from __future__ import annotations

import logging
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from graspling.services.coordinator.supervision.launcher import graspling_command
from graspling.shared.caregiver_knowledge import (
    KNOWLEDGE_FILE,
    Knowledge,
    KnowledgeError,
    catalog_digest,
    load_knowledge,
)

log = logging.getLogger("graspling.coordinator")

CACHE = Path(".graspling") / "knowledge"
SCAN_STEP_M = 0.01  # graspling fidelity's own steps, the shipped knowledge's


@dataclass(frozen=True)
class KnowledgeSource:
    """The knowledge file a run's caregiver goes by and how the run came by it."""

    path: Path
    how: str  # "shipped" (caregiver-sim's own), "cached" (an earlier scan of this catalog), "scanned" (now)
    catalog_sha256: str
    scan_s: float | None = None  # the scan's wall time, when this run made it

    def describe(self) -> dict[str, object]:
        """What metrics.json and the report say of it."""
        return {
            "path": str(self.path),
            "how": self.how,
            "catalog_sha256": self.catalog_sha256,
            "scan_s": self.scan_s,
        }


def shipped_catalog() -> Path:
    """icub-sim's own catalog (the one the shipped knowledge was measured on), without importing icub-sim."""
    return Path(__file__).resolve().parents[2] / "icub_sim" / "catalog" / "objects.yaml"


def ensure_knowledge(
    catalog: Path | None, sims: int, log_folder: Path, cache: Path = CACHE, step_m: float = SCAN_STEP_M
) -> KnowledgeSource:
    """The knowledge for ``catalog`` (None: icub-sim's): caregiver-sim's own when it was measured on this
    catalog's content, else an earlier scan's (in steps of ``step_m``) from ``cache``, else a scan made now
    (its log in ``log_folder/knowledge-scan.log``); RuntimeError when the scan fails."""
    digest = catalog_digest(catalog or shipped_catalog())
    shipped = _readable(KNOWLEDGE_FILE)
    if shipped is not None and shipped.about.get("catalog_sha256") == digest:
        return KnowledgeSource(KNOWLEDGE_FILE, "shipped", digest)
    coarse = "" if abs(step_m - SCAN_STEP_M) < 1e-9 else f"-step{1000 * step_m:g}mm"
    cached = cache / f"{digest[:16]}{coarse}.json"
    if (known := _readable(cached)) is not None and known.about.get("catalog_sha256") == digest:
        return KnowledgeSource(cached, "cached", digest)
    log_folder.mkdir(parents=True, exist_ok=True)
    scan_log = log_folder / "knowledge-scan.log"
    argv = [*graspling_command(), "knowledge", "--scan", "--out", str(cached), "--sims", str(max(1, sims))]
    argv += ["--step-m", f"{step_m:g}"]
    if catalog is not None:
        argv += ["--catalog", str(catalog)]
    log.warning("the caregiver has no scan of this catalog's objects: scanning them now (%s)", scan_log)
    started = time.monotonic()
    with scan_log.open("w") as output:
        done = subprocess.run(argv, stdout=output, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, check=False)
    if done.returncode != 0 or _readable(cached) is None:
        raise RuntimeError(f"the caregiver's scan of the catalog failed (exit {done.returncode}); see {scan_log}")
    return KnowledgeSource(cached, "scanned", digest, round(time.monotonic() - started, 1))


def _readable(path: Path) -> Knowledge | None:
    try:
        return load_knowledge(path)
    except KnowledgeError:
        return None

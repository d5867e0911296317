"""The key table: complete, consistent, and the contract doc generated from it is in step."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from graspling.contract import contract_markdown
from graspling.shared import keys, messages
from graspling.shared.services import SERVICES

REPO = Path(__file__).resolve().parents[2]

# Every key of the design's table (ARCHITECTURE.md), which the contract must carry.
ARCHITECTURE_KEYS = {
    "icub/right_arm/state": "pub",
    "icub/skin/right_hand": "pub",
    "icub/right_arm/reach": "rpc",
    "icub/right_hand/grasp": "rpc",
    "icub/right_arm/lift": "rpc",
    "icub/right_hand/open": "rpc",
    "icub/right_arm/home": "rpc",
    "world/objects": "rpc",
    "world/place": "rpc",
    "world/state": "pub",
    "kinect/points": "pub",
    "kinect/depth": "pub",
    "kinect/snapshot": "rpc",
    "tf/kinect/robot": "rpc",
    "featurizer/features": "rpc",
    "featurizer/object": "pub",
    "learner/trials": "rpc",
    "learner/train": "rpc",
    "learner/predict": "rpc",
    "learner/evaluate": "rpc",
    "caregiver/correct": "rpc",
    "coordinator/status": "pub",
    "alive/{service}": "liveliness",
}


def test_contract_json_lists_every_architecture_key_with_kind_and_types() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "graspling", "bus", "contract", "--json"],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
        timeout=60,
    )
    rows = {row["key"]: row for row in json.loads(out.stdout)["keys"]}
    for path, kind in ARCHITECTURE_KEYS.items():
        assert rows[path]["kind"] == kind, path
        if kind == "pub":
            assert rows[path]["message"], path
        elif kind == "rpc":
            assert rows[path]["request"] and rows[path]["reply"], path


def test_keys_are_unique_and_owned_by_known_services() -> None:
    paths = [key.path for key in keys.ALL]
    assert len(paths) == len(set(paths))
    owners = {entry.name for entry in SERVICES} | {"bench", "every service"}
    assert {key.owner for key in keys.ALL} <= owners


def test_every_message_type_in_the_table_is_exported() -> None:
    exported = {getattr(messages, name) for name in messages.__all__}
    for key in keys.ALL:
        for message_type in (key.message, key.request, key.reply):
            assert message_type is None or message_type in exported, key.path


def test_namespaces_prefix_keys_and_liveliness() -> None:
    assert keys.ARM_REACH.under("graspling/sim2") == "graspling/sim2/icub/right_arm/reach"
    assert keys.alive_key("graspling/sim2", "icub-sim", "0.1.0").startswith("@graspling/sim2/alive/icub-sim/")


def test_contract_doc_is_generated_from_the_table() -> None:
    committed = (REPO / "docs" / "contract.md").read_text()
    assert committed.strip() == contract_markdown().strip(), (
        "docs/contract.md is stale: regenerate it with `graspling bus contract --markdown > docs/contract.md`"
    )

"""The access-control policy against the key table: who may publish, serve, subscribe and query each key.
No bus: the policy is plain data derived from shared/keys.py, and docs/security.md holds its table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

from graspling.security import policy
from graspling.shared import keys
from graspling.shared.keys import Kind
from graspling.shared.services import always_on

REPO = Path(__file__).resolve().parents[2]
RPCS = [key for key in keys.ALL if key.kind is Kind.RPC]
PUBS = [key for key in keys.ALL if key.kind is Kind.PUB]


def grant(path: str) -> policy.Grant:
    return next(g for g in policy.grants() if g.path == path)


def test_one_identity_per_always_on_service_and_the_two_roles() -> None:
    assert (*(entry.name for entry in always_on()), "controller", "observer") == policy.IDENTITIES


@pytest.mark.parametrize("key", PUBS, ids=[key.path for key in PUBS])
def test_a_publication_is_published_by_its_owner_alone_and_read_by_everyone(key: keys.AnyKey) -> None:
    expected = "controller" if key.owner in ("coordinator", "bench") else key.owner
    assert grant(key.path).publish == (expected,)
    assert grant(key.path).subscribe == policy.IDENTITIES


@pytest.mark.parametrize("key", RPCS, ids=[key.path for key in RPCS])
def test_an_rpc_is_served_by_its_owner_alone_and_called_as_its_acts_says(key: keys.AnyKey) -> None:
    expected = "controller" if key.owner == "bench" else key.owner
    assert grant(key.path).serve == (expected,)
    callers = grant(key.path).query
    if not key.acts:
        assert callers == policy.IDENTITIES
    else:
        assert "observer" not in callers and "controller" in callers
        assert set(callers) - {"controller"} == {name for name, called in policy.CALLS.items() if key in called}


def test_the_caregiver_alone_of_the_services_may_move_the_arm() -> None:
    assert grant("icub/right_arm/reach").query == ("caregiver-sim", "controller")
    assert grant("world/place").query == ("controller",)
    assert grant("learner/trials").query == ("controller",)
    assert grant("coordinator/status").publish == ("controller",)


def test_every_service_names_what_it_calls() -> None:
    assert set(policy.CALLS) == set(policy.SERVICE_IDENTITIES)


def test_the_access_control_section_denies_by_default_and_names_every_identity() -> None:
    section = policy.access_control("graspling")
    assert section["enabled"] is True and section["default_permission"] == "deny"
    assert [s["usernames"] for s in section["subjects"]] == [[identity] for identity in policy.IDENTITIES]
    rules = {rule["id"]: rule for rule in section["rules"]}
    assert len(rules) == len(section["rules"]), "rule ids must be unique"
    assert all(rule["key_exprs"] for rule in rules.values())
    assert rules["observer/query"]["key_exprs"] == [f"graspling/**/{key.path}" for key in RPCS if not key.acts]
    assert "observer/publish" not in rules and "observer/serve" not in rules and "observer/alive" not in rules
    assert rules["icub-sim/alive"]["key_exprs"] == ["@graspling/**/alive/icub-sim/**"]
    assert "controller/alive" not in rules


def test_zenoh_takes_the_section_in_a_router_config() -> None:
    config = zenoh.Config()
    config.insert_json5("access_control", json.dumps(policy.access_control("graspling")))
    assert json.loads(config.get_json("access_control/default_permission")) == "deny"


def test_the_patterns_cover_every_robot_namespace() -> None:
    for namespace in ("graspling", "graspling/sim1", "graspling/sim2"):
        key = zenoh.KeyExpr(keys.ARM_REACH.under(namespace))
        assert zenoh.KeyExpr(policy.key_expr("graspling", keys.ARM_REACH.path)).includes(key)
        token = zenoh.KeyExpr(keys.alive_key(namespace, "icub-sim", "0.1.0"))
        assert zenoh.KeyExpr(policy.token_expr("graspling", "icub-sim")).includes(token)
        assert not zenoh.KeyExpr(policy.token_expr("graspling", "learner")).includes(token)


def test_a_root_is_one_chunk() -> None:
    with pytest.raises(ValueError):
        policy.access_control("graspling/sim2")


def test_docs_security_holds_the_policy_table() -> None:
    page = (REPO / "docs" / "security.md").read_text()
    assert policy.markdown_table() in page, "docs/security.md's table drifted: paste policy.markdown_table()"

"""The access-control policy of a secure bus, derived from the key table: no zenoh, no bus.

Every process joins a secure bus as one *identity* (its zenoh username): one per always-on service of the
process table, plus two roles for people and tools:

- ``controller``: the coordinator (`graspling experiment`), a person's terminal, the benches; it may
  command the arm, place objects, append trials and train.
- ``observer``: reads every publication and calls only the rpcs that do not act (``Key.acts`` is False).

Per key (``{root}/**/{path}``, so every robot namespace under the root is covered):

- publish: only the owner's identity (``coordinator/status`` and the bench keys: the controller);
- serve (declare a queryable, reply): only the owner's identity;
- subscribe: every identity;
- query: an rpc that does not act, every identity; one that acts, the controller and the services whose
  logic calls it (:data:`CALLS`, read from their code);
- liveliness: a service declares tokens only under ``@{root}/**/alive/<its name>/**``; every identity
  may subscribe to and query tokens. The router's own token is declared by the router's session itself,
  which the policy does not filter.

    from graspling.security import policy
    policy.access_control("graspling")     # the zenoh `access_control` section
    print(policy.markdown_table())         # the table of docs/security.md
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from graspling.shared import keys
from graspling.shared.keys import AnyKey, Kind
from graspling.shared.services import always_on

CONTROLLER = "controller"
OBSERVER = "observer"
SERVICE_IDENTITIES: tuple[str, ...] = tuple(entry.name for entry in always_on())
IDENTITIES: tuple[str, ...] = (*SERVICE_IDENTITIES, CONTROLLER, OBSERVER)

# Owners in the key table that are not services of the process table: the coordinator is the
# experiment (a controller), the bench keys are `graspling bench bus`'s own (run from a terminal).
ROLE_OF_OWNER = {"coordinator": CONTROLLER, "bench": CONTROLLER}

# The rpcs each service's logic calls, read from its code (its clients of shared/clients.py). Only the
# ones that act change the policy (every identity may call the others); the rest are listed so the
# table says who depends on what. The key table has no field for callers, so this lives here.
CALLS: dict[str, tuple[AnyKey, ...]] = {
    "icub-sim": (),
    "kinect-sim": (keys.WORLD_GEOMETRY,),  # the replica's shapes (kinect_sim/service.py)
    "featurizer": (keys.KINECT_SNAPSHOT, keys.KINECT_TF),  # frames and calibration (featurizer/service.py)
    "learner": (),
    # the true pose, the catalog and the push of the hand (caregiver_sim/service.py)
    "caregiver-sim": (keys.WORLD_TRUTH, keys.WORLD_OBJECTS, keys.ARM_REACH),
}

PUBLISH = ("put", "delete")
SUBSCRIBE = ("declare_subscriber",)
SERVE = ("declare_queryable", "reply")
QUERY = ("query",)
TOKEN = ("liveliness_token",)
WATCH = ("declare_liveliness_subscriber", "liveliness_query")


@dataclass(frozen=True)
class Grant:
    """Who may do what with one key (identities, in the order of :data:`IDENTITIES`)."""

    path: str
    kind: str
    acts: bool
    publish: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    query: tuple[str, ...] = ()


def owner_identity(key: AnyKey) -> str:
    """The identity that publishes or serves ``key``: its owner, or the role standing for that owner."""
    identity = ROLE_OF_OWNER.get(key.owner, key.owner)
    if identity not in IDENTITIES:
        raise ValueError(f"{key.path}: owner {key.owner!r} is no identity of the policy ({', '.join(IDENTITIES)})")
    return identity


def queriers(key: AnyKey) -> tuple[str, ...]:
    """Who may call the rpc ``key``: everyone when it does not act, else the controller and its callers."""
    if not key.acts:
        return IDENTITIES
    callers = {name for name, called in CALLS.items() if key in called} | {CONTROLLER}
    return tuple(identity for identity in IDENTITIES if identity in callers)


def grants() -> list[Grant]:
    """One grant per publication and rpc of the key table, in the table's order."""
    out = []
    for key in keys.ALL:
        if key.kind is Kind.PUB:
            out.append(Grant(key.path, key.kind.value, False, publish=(owner_identity(key),), subscribe=IDENTITIES))
        elif key.kind is Kind.RPC:
            out.append(Grant(key.path, key.kind.value, key.acts, serve=(owner_identity(key),), query=queriers(key)))
    return out


def key_expr(root: str, path: str) -> str:
    """``path`` in every namespace under ``root``: ``graspling/**/icub/right_arm/reach``."""
    return f"{root}/**/{path}"


def token_expr(root: str, identity: str) -> str:
    """The liveliness tokens ``identity`` may declare: ``@graspling/**/alive/icub-sim/**``."""
    return f"@{root}/**/alive/{identity}/**"


def _rule(rule_id: str, messages: tuple[str, ...], flow: str, exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": list(messages), "flows": [flow], "permission": "allow", "key_exprs": exprs}


def _rules_of(identity: str, root: str, table: list[Grant]) -> list[dict[str, Any]]:
    """The allow rules of one identity. A right comes in two halves: what the identity sends the router
    (ingress) and what the router sends it (egress): a subscriber is sent the puts, a publisher the
    subscriber declarations (zenoh's matching status), a querier the queryables and the replies, a
    server the queries."""
    published = [key_expr(root, g.path) for g in table if identity in g.publish]
    subscribed = [key_expr(root, g.path) for g in table if identity in g.subscribe]
    served = [key_expr(root, g.path) for g in table if identity in g.serve]
    queried = [key_expr(root, g.path) for g in table if identity in g.query]
    alive = [f"@{root}/**"]
    rules = [
        _rule(f"{identity}/publish", PUBLISH, "ingress", published),
        _rule(f"{identity}/publish-matching", SUBSCRIBE, "egress", published),
        _rule(f"{identity}/subscribe", SUBSCRIBE, "ingress", subscribed),
        _rule(f"{identity}/subscribe-samples", PUBLISH, "egress", subscribed),
        _rule(f"{identity}/serve", SERVE, "ingress", served),
        _rule(f"{identity}/serve-queries", QUERY, "egress", served),
        _rule(f"{identity}/query", QUERY, "ingress", queried),
        _rule(f"{identity}/query-answers", SERVE, "egress", queried),
        _rule(f"{identity}/watch-alive", WATCH, "ingress", alive),
        _rule(f"{identity}/watch-alive-tokens", (*TOKEN, "reply"), "egress", alive),
    ]
    if identity in SERVICE_IDENTITIES:
        own = [token_expr(root, identity)]
        rules += [
            _rule(f"{identity}/alive", TOKEN, "ingress", own),
            _rule(f"{identity}/alive-watched", WATCH, "egress", own),
        ]
    return [rule for rule in rules if rule["key_exprs"]]  # zenoh refuses a rule without key expressions


def access_control(root: str = keys.DEFAULT_NAMESPACE) -> dict[str, Any]:
    """The zenoh router's ``access_control`` section: deny by default, each identity its allow rules.

    ``root`` is the first chunk of the namespaces the bus carries (``graspling`` covers ``graspling``,
    ``graspling/sim1``, ``graspling/sim2``, ...).
    """
    if not root or "/" in root or "*" in root:
        raise ValueError(f"the policy's root must be one key chunk, such as 'graspling', not {root!r}")
    table = grants()
    rules: list[dict[str, Any]] = []
    policies = []
    for identity in IDENTITIES:
        own = _rules_of(identity, root, table)
        rules += own
        policies.append({"id": identity, "rules": [rule["id"] for rule in own], "subjects": [identity]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": identity, "usernames": [identity]} for identity in IDENTITIES],
        "policies": policies,
    }


def _who(identities: tuple[str, ...]) -> str:
    if identities == IDENTITIES:
        return "everyone"
    return ", ".join(identities) if identities else "—"


def markdown_table() -> str:
    """The policy as the Markdown table of docs/security.md (tests/security checks the page holds it)."""
    lines = [
        "| key | kind | acts | publish | serve | subscribe | query |",
        "|---|---|---|---|---|---|---|",
    ]
    for grant in grants():
        acts = ("yes" if grant.acts else "no") if grant.kind == Kind.RPC.value else ""
        lines.append(
            f"| `{grant.path}` | {grant.kind} | {acts} | {_who(grant.publish)} | {_who(grant.serve)} "
            f"| {_who(grant.subscribe)} | {_who(grant.query)} |"
        )
    lines.append("| `@…/alive/<service>/…` | liveliness | | each service its own tokens only | | everyone | everyone |")
    return "\n".join(lines)

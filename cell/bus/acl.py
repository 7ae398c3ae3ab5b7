"""The router's access control (zenoh ``access_control``) from the grants of `cell.protocol.access`.

Every identity is a subject matched by its certificate's common name (mutual TLS). The
default is ``deny``, in both directions, so a session whose certificate names no identity
of the cell may do nothing, and an identity may do only what `grants` lists:

- ingress (what a session sends to the router): its grants (``put`` to publish,
  ``declare_queryable`` and ``reply`` to serve, ``query`` to query, ``liveliness_token``
  for its token), and reading: ``declare_subscriber``, ``declare_liveliness_subscriber``
  and ``liveliness_query`` on the whole cell;
- egress (what the router passes on to it): anything on the cell's keys, since what
  enters has been checked already; ``sim/**`` is never written outside simulation;
- the controller may query the router's admin space for its sessions and who holds a
  token (``@/<router>/router``, ``.../token/**``, ``.../queryable/**``): that is how it
  binds the tracker's replies to the session holding the tracker's token
  (`cell.clients.provenance`).

A denied put is dropped silently (the sender sees success), so tests check what arrives.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from typing import Any

from cell.protocol import Keys
from cell.protocol.access import CONTROLLER, ROUTER, Action, Grant, identities

__all__ = ["ADMIN_KEYS", "MESSAGES", "access_control"]

MESSAGES: dict[Action, tuple[str, ...]] = {
    Action.PUBLISH: ("put",),
    Action.SERVE: ("declare_queryable", "reply"),
    Action.QUERY: ("query",),
    Action.TOKEN: ("liveliness_token",),
}
"""The zenoh messages (ACL ``messages``) each action takes, sent by the identity."""

READ = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
DELIVER = (
    "put",
    "query",
    "reply",
    "declare_subscriber",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
ADMIN_KEYS = ("@/*/router", "@/*/router/token/**", "@/*/router/queryable/**")
"""The router's admin space that the controller reads: its sessions, which of them hold a
token or serve a key."""


def access_control(
    cell_id: str, grants: Iterable[Grant], identity_names: Iterable[str] | None = None
) -> dict[str, Any]:
    """The ``access_control`` block of the router's config for the grants of one cell.

    ``identity_names`` are every identity that may connect (default: those named in
    ``grants``, with the controller and the dashboard); each one may read the cell. The
    router is no subject: clients connect to it, it connects to nobody.
    """
    keys = Keys(cell_id)
    cell_keys = f"{keys.root}/**"
    grants = list(grants)
    names = [
        name
        for name in dict.fromkeys(
            identity_names or [*identities([]), *(g.identity for g in grants)]
        )
        if name != ROUTER
    ]
    # One rule per (action, key set); a policy per identity lists its rules.
    by_identity: dict[str, dict[Action, list[str]]] = defaultdict(lambda: defaultdict(list))
    for g in grants:
        by_identity[g.identity][g.action].append(g.key)
    rules: dict[str, dict[str, Any]] = {}

    def rule(rule_id: str, messages: tuple[str, ...], key_exprs: tuple[str, ...], flow: str) -> str:
        rules.setdefault(
            rule_id,
            {
                "id": rule_id,
                "permission": "allow",
                "flows": [flow],
                "messages": list(messages),
                "key_exprs": list(key_exprs),
            },
        )
        return rule_id

    read = rule("read the cell", READ, (cell_keys,), "ingress")
    deliver = rule("deliver the cell", DELIVER, (cell_keys,), "egress")
    admin_query = rule("query who holds a key", ("query",), ADMIN_KEYS, "ingress")
    admin_reply = rule("answer who holds a key", ("reply",), ADMIN_KEYS, "egress")
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for name in names:
        subjects.append({"id": name, "cert_common_names": [name]})
        own = [
            rule(f"{name} {action}", MESSAGES[action], tuple(dict.fromkeys(key_list)), "ingress")
            for action, key_list in sorted(by_identity[name].items())
        ]
        extra = [admin_query, admin_reply] if name == CONTROLLER else []
        policies.append({"id": name, "subjects": [name], "rules": [read, deliver, *own, *extra]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": list(rules.values()),
        "subjects": subjects,
        "policies": policies,
    }

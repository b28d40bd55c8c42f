"""Which scenario a dataset holds: its recorded resolved scenario against a requested one (bpy-free).

A dataset records the resolved scenario it was rendered from (``metadata.json``, ``render_manifest.json``;
docs/dataset_identity.md). The renderer refuses to resume into a folder of another scenario, and the
benchmark refuses to score a rendered dataset its suite no longer describes; both compare here.
"""

from __future__ import annotations

import json

__all__ = ["identity_diff", "re_resolved", "scenario_difference"]


def _flatten(d, prefix=""):
    if isinstance(d, dict):
        items = {}
        for k, v in d.items():
            items.update(_flatten(v, f"{prefix}{k}."))
        return items
    return {prefix[:-1]: d}


def identity_diff(recorded: dict, requested: dict, limit: int = 3) -> str:
    """``key: recorded R, this run Q`` for the first ``limit`` (nested, dotted) keys that differ, "" if none.

    ``render.threads`` never counts: Cycles CPU output does not depend on it (SPEC §4)."""
    a, b = _flatten(recorded), _flatten(requested)
    keys = [k for k in sorted(set(a) | set(b)) if k != "render.threads" and a.get(k, "<absent>") != b.get(k, "<absent>")]
    parts = [f"{k}: recorded {a.get(k, '<absent>')!r}, this run {b.get(k, '<absent>')!r}" for k in keys[:limit]]
    if len(keys) > limit:
        parts.append(f"and {len(keys) - limit} more")
    return "; ".join(parts)


def re_resolved(scenario: dict) -> dict:
    """A recorded resolved scenario with today's defaults filled in (fields added since it was written)."""
    from .scenario import ScenarioError, parse_scenario

    try:
        return parse_scenario(scenario, source="metadata.json").resolved()
    except (ScenarioError, TypeError):
        return scenario


def scenario_difference(recorded: dict, resolved: dict, limit: int = 3) -> str:
    """"" when a recorded resolved scenario is the requested one, else the first differing keys.

    Parameters
    ----------
    recorded : dict
        The resolved scenario a dataset records (re-resolved with today's defaults first).
    resolved : dict
        ``Scenario.resolved()`` of the scenario asked for.
    limit : int
        How many differing keys to name.
    """
    mine = json.loads(json.dumps(resolved, default=str))
    rec = json.loads(json.dumps(re_resolved(recorded), default=str))
    for d in (mine, rec):
        d.get("render", {}).pop("threads", None)
    if rec == mine:
        return ""
    return identity_diff({"scenario": rec}, {"scenario": mine}, limit) or "the scenarios differ"

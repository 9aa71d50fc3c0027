"""``csa.evaluate``: a protocol's held-out mixes with a Python policy in every closed loop."""

from __future__ import annotations

import json
import os
from typing import Any, Callable

from csa import _native


def evaluate(
    policy: Callable[[dict], Any],
    config: str | os.PathLike | _native.Protocol,
    arms: list[str] | None = None,
    seeds: int | None = None,
    results: str | os.PathLike = "results",
    quick: bool = False,
) -> dict:
    """Runs the protocol ``config`` with ``policy`` as the controller and returns its summary.

    ``policy(state_dict) -> action`` gets the perceived task state (the ``state_dict``
    observation: float64, exact) and returns an action in the protocol's control mode; its
    ``reset()``, if it has one, is called at the start of every episode. Each arm deploys its
    correction around it; the probes and fits stay the scripted solver's (the frozen-CSA
    rule). ``seeds`` is how many of the config's evaluation seeds (default: all);
    ``quick`` uses ``csa run --quick``'s settings. Writes ``<results>/<protocol>/<main|quick>/``
    as ``csa run`` does (seed files, ``summary.json``, ``table.md``, ``success.png``, ...),
    every seed computed afresh, and returns ``summary.json`` as a dict, with only the
    ``arms`` named when given (every arm is still run: the decisions compare them).
    """
    protocol = config if isinstance(config, _native.Protocol) else _native.load_protocol(os.fspath(config))
    if quick:
        protocol = protocol.quick()
    if seeds is not None:
        protocol = protocol.with_seeds(int(seeds))
    if arms is not None:
        unknown = [a for a in arms if a not in protocol.arms]
        if unknown:
            raise _native.ConfigError(
                f"no arm named {unknown} in {protocol.id}; its arms: {', '.join(protocol.arms)}"
            )
    run = "quick" if quick else "main"
    text = _native.evaluate(policy, protocol, os.fspath(results), run)
    summary = json.loads(text)
    if arms is not None:
        summary["arms"] = {k: v for k, v in summary["arms"].items() if k in arms}
    return summary

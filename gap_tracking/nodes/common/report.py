"""A node process's run report: each node's end-of-run figures, one JSON file a node."""

from __future__ import annotations

import json
import os
from typing import Any, Sequence


def write_reports(nodes: Sequence[Any], folder: str,
                  process: dict[str, Any] | None = None) -> None:
    """Each node's ``report()`` as ``folder/<node>.json`` (written whole, then renamed
    into place, so a reader never sees half a report), with its process's own figures
    under ``process`` (the scheduling tail); nothing without a folder."""
    if not folder:
        return
    for n in nodes:
        if not hasattr(n, "report"):
            continue
        path = os.path.join(folder, f"{n.get_name()}.json")
        with open(path + ".part", "w") as f:
            json.dump({**n.report(), "process": process or {}}, f,
                      default=str)  # a numpy number as its text
        os.replace(path + ".part", path)

"""ROS 2 parameter files as the config reads them: {node key: {flat dotted name: value}}:
where the default file is, how overlays merge, what may stand where."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Collection, Mapping, Sequence, Union

import yaml

from gap_tracking.errors import ConfigError

PACKAGE = "gap_tracking"
DEFAULT_CONFIG_NAME = "gap_tracking.yaml"


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a ROS parameter YAML file into {node: {param: value}} (flat dotted names)."""
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: "
                          f"{str(exc).splitlines()[0]}") from None
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ConfigError(f"config file {path} must map node names to ros__parameters")
    out: dict[str, Any] = {}
    for node, body in doc.items():
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ConfigError(f"config file {path}: node {node!r} has no ros__parameters")
        out.setdefault(node_key(str(node)), {}).update(_flatten(body["ros__parameters"] or {}))
    return out


def node_key(key: str) -> str:
    """A parameter file's node key as the config reads it: ``/**/gap_estimator`` (that node
    in any namespace, as the shipped files write it, so ``-r __ns:=/cell1`` still matches)
    and ``/gap_estimator`` are one node; ``/**`` stays every node."""
    return key[3:] if key.startswith("/**/") else key


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def check_placement(layer: Mapping[str, Mapping[str, Any]], where: str,
                    owners: Mapping[str, str], nodes: Collection[str] = ()) -> None:
    """ConfigError for a section's parameter under a node key that never reads it (a
    ``filter.*`` under ``/**``, a ``camera.*`` under one node): the nodes would take it
    one way, the cores another, or nobody at all. Other nodes' keys than those of
    ``owners`` and ``nodes`` are not judged."""
    owner = owners  # section prefix -> the node key that reads it ("/**": every node)
    graph = set(owner.values()) - {"/**"} | set(nodes)
    for node, params in layer.items():
        if node != "/**" and node not in graph:
            continue
        for key in params:
            prefix = key.split(".", 1)[0]
            if "." in key and prefix in owner and owner[prefix] != node:
                here, home = (n if n == "/**" else "/**" + n for n in (node, owner[prefix]))
                raise ConfigError(f"{where}: {key} under {here} is not read there: "
                                  f"{prefix}.* belongs under {home}")


def default_config_path() -> Path:
    """The installed (share/gap_tracking/config) or in-repo default config file."""
    here = Path(__file__).resolve()
    candidates = [Path(sys.prefix) / "share" / PACKAGE / "config" / DEFAULT_CONFIG_NAME,
                  here.parent.parent / "config" / DEFAULT_CONFIG_NAME]  # the source tree
    if len(here.parents) > 4:  # PREFIX/lib/pythonX.Y/site-packages/gap_tracking/param_files.py
        candidates.append(here.parents[4] / "share" / PACKAGE / "config" / DEFAULT_CONFIG_NAME)
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.insert(0, Path(get_package_share_directory(PACKAGE)) / "config"
                          / DEFAULT_CONFIG_NAME)
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    for path in candidates:
        if path.is_file():
            return path
    raise ConfigError(f"default config {DEFAULT_CONFIG_NAME} not found in "
                      f"{', '.join(str(c) for c in candidates)}")


ConfigPaths = Union[str, Path, Sequence[Union[str, Path]], None]


def overlay_paths(path: ConfigPaths) -> list[Path]:
    """The overlay files, in order (one path, several, or none)."""
    if path is None:
        return []
    if isinstance(path, (str, Path)):
        return [Path(path)]
    return [Path(p) for p in path]


def merged_layers(path: ConfigPaths = None,
                  extra: Mapping[str, Mapping[str, Any]] | None = None,
                  owners: Mapping[str, str] | None = None,
                  nodes: Collection[str] = ()) -> dict[str, dict[str, Any]]:
    """The default config, overlaid by the file(s) ``path`` (each any subset of it, in
    order), then by ``extra``: {node: {flat dotted parameter name: value}}, the later
    layer winning. With ``owners`` ({section prefix: node key}) each file is first
    checked by ``check_placement`` (``nodes``: the further node keys it judges)."""
    default = default_config_path()
    files = [default] + [o for o in overlay_paths(path) if o.resolve() != default.resolve()]
    layers: list[Mapping[str, Mapping[str, Any]]] = []
    for file in files:
        layers.append(read_yaml(file))
        if owners is not None:
            check_placement(layers[-1], str(file), owners, nodes)
    layers.append(extra or {})
    merged: dict[str, dict[str, Any]] = {}
    for layer in layers:
        for node, params in layer.items():
            merged.setdefault(node, {}).update(params)
    return merged

"""The cluster's view of the rig file's ``[cluster]`` table. The table itself (its dataclasses
and validation) lives in :mod:`vrfighter.rig.cluster` and is read with the rest of the rig
(:attr:`vrfighter.rig.model.Rig.cluster`); this module re-exports it and adds
:func:`load_rig_and_cluster` and :func:`quick_cluster` (the node's fast hello, before numpy).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Mapping

from vrfighter.rig.cluster import (DEFAULT_CONTROL_PORT, DEFAULT_STATE_PORT, ClusterConfig, ClusterConfigError,
                                   ClusterKeys, cluster_from_dict)

__all__ = ["DEFAULT_CONTROL_PORT", "DEFAULT_STATE_PORT", "ClusterConfig", "ClusterConfigError", "ClusterKeys",
           "cluster_from_dict", "cluster_of", "load_rig_and_cluster", "quick_cluster", "split_rig_text"]


def split_rig_text(text: str, source: str | None = None) -> tuple[dict, Mapping | None]:
    """A rig file's TOML -> ``(the rest of the document, the cluster table or None)``."""
    doc = tomllib.loads(text)
    cluster = doc.pop("cluster", None)
    return doc, cluster


def load_rig_and_cluster(name_or_path):
    """``(Rig, ClusterConfig)`` from a rig file (a path or a shipped rig's name): the rig's own
    :attr:`~vrfighter.rig.model.Rig.cluster`, or the defaults (127.0.0.1, one node per screen)
    when it has no ``[cluster]`` table. Raises ``RigFileError`` naming every bad field."""
    from vrfighter.rig.rigfile import load_rig

    rig = load_rig(name_or_path)
    return rig, cluster_of(rig)


def cluster_of(rig) -> ClusterConfig:
    """The rig's ``[cluster]`` table, or the defaults for its screens."""
    cluster = getattr(rig, "cluster", None)
    return cluster if cluster is not None else cluster_from_dict(None, [s.name for s in rig.screens])


def quick_cluster(name_or_path) -> tuple[ClusterConfig, list[str]]:
    """``(ClusterConfig, screen names)`` from a rig file with the TOML reader alone (no numpy, no
    rig validation), so a node can say hello to the master before it loads anything heavy. The
    full :func:`load_rig_and_cluster` still follows and reports any error properly."""
    path = Path(name_or_path).expanduser()
    if not path.is_file():
        # the shipped rigs, as rig.rigfile.resolve_rig_path finds them (calibration/rigs)
        path = Path(__file__).resolve().parents[2] / "calibration" / "rigs" / f"{name_or_path}.toml"
    doc, table = split_rig_text(path.read_text(encoding="utf-8"), str(path))
    names = [s.get("name") for s in doc.get("screens", []) if isinstance(s, Mapping)]
    names = [n for n in names if isinstance(n, str)]
    return cluster_from_dict(table, names, path.parent, str(path)), names

"""The rig file's ``[cluster]`` table (issue 22): where the CAVE master is, its ports, which
render node drives which screen, the swap barrier's timing and the optional CURVE keys. Pure
data and validation (no sockets); :func:`vrfighter.rig.validate.rig_from_dict` reads it into
:attr:`vrfighter.rig.model.Rig.cluster`, :mod:`vrfighter.runtime.cluster` runs it.

Example (a four-PC CAVE; every machine has the same rig file)::

    [cluster]
    master = "10.0.0.1"          # the address the nodes connect to
    interface = "10.0.0.1"       # the address the master binds (default: master)
    state_port = 5570            # PUB: frame states and swaps
    control_port = 5571          # ROUTER: the nodes' hello / ready / heartbeat
    barrier = true               # the swap barrier (default on)
    swap_deadline_ms = 8.0       # how long a frame waits for its nodes (default: half the frame period)
    node_wait_ms = 50.0          # how long a node waits for its swap before showing anyway
    heartbeat_ms = 100.0
    lost_after_ms = 400.0

    [cluster.nodes]              # node name -> the screens it drives
    front = ["front"]
    left = ["left"]
    right = ["right"]
    floor = ["floor"]

    [cluster.keys]               # optional: ZeroMQ CURVE (files made by `zmq.auth.create_certificates`)
    master_public = "keys/master.key"
    master_secret = "keys/master.key_secret"   # needed on the master only
    nodes_public = "keys/nodes"                # a folder of the nodes' public .key files (master)
    node_secret = "keys/{node}.key_secret"     # on each node; {node} is the node's name

Relative key paths are taken from the rig file's folder. Without a ``[cluster]`` table the
defaults are a master on 127.0.0.1 and one node per screen, named after the screen.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

DEFAULT_STATE_PORT = 5570
DEFAULT_CONTROL_PORT = 5571


class ClusterConfigError(ValueError):
    """A bad ``[cluster]`` table; ``problems`` lists ``(field, reason)``, ``str()`` one line each."""

    def __init__(self, problems, source: str | None = None):
        self.problems = tuple(problems)
        where = source or "<rig>"
        super().__init__("\n".join(f"{where}: {f}: {r}" for f, r in self.problems))

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(f for f, _ in self.problems)


@dataclass(frozen=True)
class ClusterKeys:
    """CURVE key files (absolute paths); ``node_secret`` may hold ``{node}``."""

    master_public: Path
    master_secret: Path | None = None
    nodes_public: Path | None = None
    node_secret: Path | None = None

    def node_secret_for(self, node: str) -> Path | None:
        return None if self.node_secret is None else Path(str(self.node_secret).replace("{node}", node))


@dataclass(frozen=True)
class ClusterConfig:
    """The ``[cluster]`` table. Times in seconds (the file says ms); ports 0 mean "any free port"
    (tests). ``nodes``: node name -> its screens' names."""

    master: str = "127.0.0.1"
    interface: str | None = None
    state_port: int = DEFAULT_STATE_PORT
    control_port: int = DEFAULT_CONTROL_PORT
    barrier: bool = True
    swap_deadline_s: float = 0.008
    node_wait_s: float = 0.05
    heartbeat_s: float = 0.1
    lost_after_s: float = 0.4
    nodes: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    keys: ClusterKeys | None = None
    #: the file gave ``swap_deadline_ms`` (else the session uses half its frame period)
    swap_deadline_given: bool = field(default=False, compare=False)

    @property
    def bind_host(self) -> str:
        """The interface the master's sockets bind to."""
        return self.interface or self.master

    def state_endpoint(self, port: int | None = None) -> str:
        return f"tcp://{self.master}:{self.state_port if port is None else port}"

    def control_endpoint(self, port: int | None = None) -> str:
        return f"tcp://{self.master}:{self.control_port if port is None else port}"

    def node_of_screen(self, screen: str) -> str | None:
        for name, screens in self.nodes.items():
            if screen in screens:
                return name
        return None


_KNOWN = {"master", "interface", "state_port", "control_port", "barrier", "swap_deadline_ms", "node_wait_ms",
          "heartbeat_ms", "lost_after_ms", "nodes", "keys"}
_KEYS = {"master_public", "master_secret", "nodes_public", "node_secret"}


_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")


def _host_ok(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return bool(_HOST.match(text))


def cluster_from_dict(table: Mapping | None, screen_names, base_dir: Path | None = None,
                      source: str | None = None) -> ClusterConfig:
    """Validate the ``[cluster]`` table against the rig's screen names; raises
    :class:`ClusterConfigError` naming every bad field (``cluster.nodes.front[0]``...)."""
    screen_names = [str(s) for s in screen_names]
    if table is None:
        return ClusterConfig(nodes={s: (s,) for s in screen_names})
    problems: list[tuple[str, str]] = []

    def bad(name, reason):
        problems.append((f"cluster.{name}" if name else "cluster", reason))

    if not isinstance(table, Mapping):
        raise ClusterConfigError([("cluster", "must be a table")], source)
    for key in sorted(set(table) - _KNOWN):
        bad(key, f"unknown field (known: {', '.join(sorted(_KNOWN))})")
    values = {}
    for key in ("master", "interface"):
        v = table.get(key)
        if v is None:
            continue
        if not isinstance(v, str) or not _host_ok(v):
            bad(key, f"expected an IP address or host name, got {v!r}")
        else:
            values[key] = v
    for key in ("state_port", "control_port"):
        v = table.get(key)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 65535:
            bad(key, f"expected a port 0..65535, got {v!r}")
        else:
            values[key] = v
    if values.get("state_port") and values.get("state_port") == values.get("control_port"):
        bad("control_port", "must differ from state_port")
    if "barrier" in table:
        if not isinstance(table["barrier"], bool):
            bad("barrier", "expected true or false")
        else:
            values["barrier"] = table["barrier"]
    for key, attr, lo, hi in (("swap_deadline_ms", "swap_deadline_s", 0.1, 1000.0),
                              ("node_wait_ms", "node_wait_s", 1.0, 10000.0),
                              ("heartbeat_ms", "heartbeat_s", 5.0, 10000.0),
                              ("lost_after_ms", "lost_after_s", 20.0, 60000.0)):
        v = table.get(key)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
            bad(key, f"expected milliseconds in {lo:g}..{hi:g}, got {v!r}")
        else:
            values[attr] = float(v) / 1000.0
            if attr == "swap_deadline_s":
                values["swap_deadline_given"] = True
    if "heartbeat_s" in values or "lost_after_s" in values:
        hb = values.get("heartbeat_s", ClusterConfig.heartbeat_s)
        lost = values.get("lost_after_s", ClusterConfig.lost_after_s)
        if lost < 2.0 * hb:
            bad("lost_after_ms", f"must be at least twice heartbeat_ms ({hb * 1e3:g})")
    nodes_table = table.get("nodes")
    nodes: dict[str, tuple[str, ...]] = {}
    if nodes_table is None:
        nodes = {s: (s,) for s in screen_names}
    elif not isinstance(nodes_table, Mapping) or not nodes_table:
        bad("nodes", "expected a table: node name -> list of screen names")
    else:
        owner: dict[str, str] = {}
        for name, screens in nodes_table.items():
            if not isinstance(screens, list) or not screens or not all(isinstance(s, str) for s in screens):
                bad(f"nodes.{name}", "expected a non-empty list of screen names")
                continue
            for i, s in enumerate(screens):
                if s not in screen_names:
                    bad(f"nodes.{name}[{i}]", f"no screen {s!r} in the rig (screens: {', '.join(screen_names)})")
                elif s in owner:
                    bad(f"nodes.{name}[{i}]", f"screen {s!r} is already driven by node {owner[s]!r}")
                else:
                    owner[s] = name
            nodes[name] = tuple(screens)
    keys = None
    keys_table = table.get("keys")
    if keys_table is not None:
        if not isinstance(keys_table, Mapping):
            bad("keys", "expected a table of key file paths")
        else:
            for key in sorted(set(keys_table) - _KEYS):
                bad(f"keys.{key}", f"unknown field (known: {', '.join(sorted(_KEYS))})")
            paths = {}
            for key in _KEYS:
                v = keys_table.get(key)
                if v is None:
                    continue
                if not isinstance(v, str) or not v:
                    bad(f"keys.{key}", "expected a file path")
                    continue
                p = Path(v).expanduser()
                paths[key] = p if p.is_absolute() or base_dir is None else Path(base_dir) / p
            if "master_public" not in paths:
                bad("keys.master_public", "required when [cluster.keys] is given")
            else:
                keys = ClusterKeys(paths["master_public"], paths.get("master_secret"), paths.get("nodes_public"),
                                   paths.get("node_secret"))
    if problems:
        raise ClusterConfigError(problems, source)
    return ClusterConfig(nodes=nodes, keys=keys, **values)

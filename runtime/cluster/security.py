"""ZeroMQ CURVE for the cluster: the master's sockets are CURVE servers and accept only the nodes
whose public keys are in ``nodes_public``; each node is a CURVE client that knows the master's
public key, so it talks to the real master only. Without keys the sockets are plain (a closed
rig network; bind them to the cluster interface only).

Key files are pyzmq's certificate format (``zmq.auth.create_certificates``: ``NAME.key`` holds
the public key, ``NAME.key_secret`` both); :func:`make_keys` writes a set for a rig.
"""

from __future__ import annotations

from pathlib import Path

from .config import ClusterKeys


class ClusterKeyError(ValueError):
    """A key file is missing or unreadable; the message names the file and the field."""


def _load(path: Path | None, what: str, secret: bool):
    import zmq.auth

    if path is None:
        raise ClusterKeyError(f"cluster.keys.{what}: not given")
    try:
        public, secret_key = zmq.auth.load_certificate(str(path))
    except (OSError, ValueError) as err:
        raise ClusterKeyError(f"cluster.keys.{what}: cannot read {path}: {err}") from None
    if secret and secret_key is None:
        raise ClusterKeyError(f"cluster.keys.{what}: {path} holds no secret key")
    return public, secret_key


def secure_server(socket, keys: ClusterKeys) -> None:
    """Make a master socket a CURVE server (before it binds)."""
    public, secret = _load(keys.master_secret, "master_secret", True)
    socket.curve_secretkey = secret
    socket.curve_publickey = public
    socket.curve_server = True


def secure_client(socket, keys: ClusterKeys, node: str) -> None:
    """Make a node socket a CURVE client of the master (before it connects)."""
    server_public, _ = _load(keys.master_public, "master_public", False)
    public, secret = _load(keys.node_secret_for(node), "node_secret", True)
    socket.curve_secretkey = secret
    socket.curve_publickey = public
    socket.curve_serverkey = server_public


def start_authenticator(context, keys: ClusterKeys):
    """A started ``ThreadAuthenticator`` on ``context`` allowing the keys in ``nodes_public``.
    Stop it with ``.stop()`` after the sockets are closed."""
    from zmq.auth.thread import ThreadAuthenticator

    if keys.nodes_public is None or not Path(keys.nodes_public).is_dir():
        raise ClusterKeyError(f"cluster.keys.nodes_public: {keys.nodes_public} is not a folder of public keys")
    auth = ThreadAuthenticator(context)
    auth.start()
    auth.configure_curve(domain="*", location=str(keys.nodes_public))
    return auth


def make_keys(folder: str | Path, nodes) -> ClusterKeys:
    """Write a master key pair and one pair per node under ``folder`` (``nodes/`` gets the nodes'
    public keys, which the master allows). Returns the matching :class:`ClusterKeys`."""
    import zmq.auth

    folder = Path(folder)
    (folder / "nodes").mkdir(parents=True, exist_ok=True)
    public, secret = zmq.auth.create_certificates(str(folder), "master")
    for node in nodes:
        node_public, _ = zmq.auth.create_certificates(str(folder), node)
        Path(node_public).replace(folder / "nodes" / Path(node_public).name)
    return ClusterKeys(Path(public), Path(secret), folder / "nodes", folder / "{node}.key_secret")

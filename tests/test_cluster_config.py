"""The rig file's ``[cluster]`` table: defaults, validation naming the field, and loading a rig
file that has one (the rig reads it into ``Rig.cluster``; the shipped cave has one)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from vrfighter.rig.rigfile import shipped_dir
from vrfighter.runtime.cluster import MISSING_MESSAGE
from vrfighter.runtime.cluster.config import ClusterConfigError, cluster_from_dict, load_rig_and_cluster

SCREENS = ["front", "left", "right", "floor"]


def test_defaults_one_node_per_screen_on_loopback():
    c = cluster_from_dict(None, SCREENS)
    assert c.master == "127.0.0.1" and c.bind_host == "127.0.0.1"
    assert dict(c.nodes) == {s: (s,) for s in SCREENS}
    assert c.barrier and c.keys is None
    assert c.state_endpoint() == "tcp://127.0.0.1:5570" and c.control_endpoint() == "tcp://127.0.0.1:5571"


def test_a_full_table(tmp_path):
    c = cluster_from_dict({"master": "10.0.0.1", "interface": "10.0.0.1", "state_port": 6000, "control_port": 6001,
                           "swap_deadline_ms": 6, "heartbeat_ms": 50, "lost_after_ms": 300,
                           "nodes": {"walls": ["front", "left"], "rest": ["right", "floor"]},
                           "keys": {"master_public": "keys/master.key", "node_secret": "keys/{node}.key_secret"}},
                          SCREENS, tmp_path)
    assert c.swap_deadline_s == pytest.approx(0.006) and c.lost_after_s == pytest.approx(0.3)
    assert c.node_of_screen("left") == "walls" and c.node_of_screen("floor") == "rest"
    assert c.keys.master_public == tmp_path / "keys/master.key"
    assert c.keys.node_secret_for("walls") == tmp_path / "keys/walls.key_secret"


@pytest.mark.parametrize("table, field", [
    ({"master": "not a host!"}, "cluster.master"),
    ({"state_port": 70000}, "cluster.state_port"),
    ({"state_port": 6000, "control_port": 6000}, "cluster.control_port"),
    ({"barrier": "yes"}, "cluster.barrier"),
    ({"swap_deadline_ms": 0}, "cluster.swap_deadline_ms"),
    ({"heartbeat_ms": 200, "lost_after_ms": 300}, "cluster.lost_after_ms"),
    ({"nodes": {"a": ["front", "frnt"]}}, "cluster.nodes.a[1]"),
    ({"nodes": {"a": ["front"], "b": ["front"]}}, "cluster.nodes.b[0]"),
    ({"nodes": {"a": []}}, "cluster.nodes.a"),
    ({"keys": {"node_secret": "x"}}, "cluster.keys.master_public"),
    ({"keys": {"master_public": "x", "pin": 1}}, "cluster.keys.pin"),
    ({"port": 1}, "cluster.port"),
])
def test_errors_name_the_field(table, field):
    with pytest.raises(ClusterConfigError) as err:
        cluster_from_dict(table, SCREENS, source="cave.toml")
    assert field in err.value.fields
    assert str(err.value).startswith(f"cave.toml: {field}")


def cave_without_cluster() -> str:
    text = (shipped_dir() / "cave.toml").read_text()
    return text[:text.index("\n[cluster]")] + "\n"


def test_a_rig_file_with_a_cluster_table_loads(tmp_path):
    path = tmp_path / "cave-cluster.toml"
    path.write_text(cave_without_cluster() + '\n[cluster]\nmaster = "10.1.2.3"\n\n[cluster.nodes]\n'
                    'front = ["front"]\nsides = ["left", "right"]\n')
    rig, cluster = load_rig_and_cluster(path)
    assert [s.name for s in rig.screens] == SCREENS
    assert cluster.master == "10.1.2.3" and dict(cluster.nodes) == {"front": ("front",), "sides": ("left", "right")}
    assert rig.cluster == cluster
    plain = tmp_path / "plain.toml"
    plain.write_text(cave_without_cluster())
    rig, cluster = load_rig_and_cluster(plain)           # no table: the defaults
    assert rig.cluster is None and cluster.node_of_screen("floor") == "floor"


def test_the_shipped_cave_has_a_loopback_cluster_one_node_per_screen():
    rig, cluster = load_rig_and_cluster("cave")
    assert cluster.master == "127.0.0.1" and cluster.barrier
    assert dict(cluster.nodes) == {s: (s,) for s in SCREENS}
    assert not cluster.swap_deadline_given              # the session takes half its frame period


def test_a_bad_cluster_table_is_a_rig_file_error_naming_the_field(tmp_path):
    from vrfighter.rig.rigfile import RigFileError, load_rig

    path = tmp_path / "bad.toml"
    path.write_text(cave_without_cluster() + '\n[cluster]\nstate_port = 99999\nbogus = 1\n\n[cluster.nodes]\n'
                    'front = ["frnt"]\n')
    with pytest.raises(RigFileError) as err:
        load_rig(path)
    assert {"cluster.state_port", "cluster.bogus", "cluster.nodes.front[0]"} <= set(err.value.fields)
    assert f"{path}: cluster.state_port" in str(err.value)


def test_rig_may_not_import_the_cluster_package():
    import vrfighter.rig.cluster as module

    text = open(module.__file__).read()
    assert "runtime" not in text.split('"""', 2)[2]


def test_without_pyzmq_the_node_command_says_so_in_one_line(tmp_path):
    # a sitecustomize that hides zmq, as an install without the [cluster] extra would be
    (tmp_path / "sitecustomize.py").write_text(
        "import sys\nclass _Hide:\n    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'zmq' or name.startswith('zmq.'):\n            raise ImportError('hidden')\n"
        "sys.meta_path.insert(0, _Hide())\n")
    import os

    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.run([sys.executable, "-m", "vrfighter.runtime.cluster", "node", "--rig", "cave", "--screen",
                           "front", "--headless", "--duration", "1"], capture_output=True, text=True, env=env,
                          timeout=60, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {MISSING_MESSAGE}"

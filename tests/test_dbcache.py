"""The database cache: warm loads, incremental rebuilds, bad caches and bad sidecars."""

from __future__ import annotations

import json
import shutil
import warnings
import zipfile

import numpy as np
import pytest

from vrfighter.motion.database import DatabaseError
from vrfighter.motion.dbcache import CACHE_FORMAT, CacheError, CacheWarning, open_database, read_cache, save_cache

BANDAI = "bandai-namco-research-motiondataset"
FILES = ([f"hdm05/asf_amc/HDM_bd_kickLFront1Reps_00{i}_120.amc" for i in range(1, 5)]
         + ["hdm05/asf_amc/HDM_bd.asf", "hdm05/asf_amc/HDM_mm.asf",
            "hdm05/asf_amc/HDM_mm_kickLFront1Reps_019_120.amc", "hdm05/asf_amc/HDM_mm_kickLFront1Reps_020_120.amc",
            f"{BANDAI}/dataset-1_kick_normal_001.bvh", f"{BANDAI}/dataset-1_punch_normal_001.bvh",
            "cmu-mocap/bvh/135_04.bvh"])
N_TAKES = 9


@pytest.fixture(scope="module")
def template(mocap_dir, tmp_path_factory):
    """A small data directory (4 + 2 HDM05 kicks of two actors, 2 Bandai takes, CMU 135_04) and
    its cache, built once (cold)."""
    base = tmp_path_factory.mktemp("dbcache")
    root = base / "data"
    for rel in FILES:
        target = root / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(mocap_dir / rel, target)
    cache = base / "cache" / "db.npz"
    return root, cache, open_database(root, cache)


@pytest.fixture
def built(template, tmp_path):
    """A writable copy of the template's data and cache, and the cold-built database."""
    root, cache, db = template
    data = tmp_path / "data"
    shutil.copytree(root, data)
    (tmp_path / "cache").mkdir()
    shutil.copyfile(cache, tmp_path / "cache" / "db.npz")
    return data, tmp_path / "cache" / "db.npz", db


def no_warnings(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fn()


def same_database(a, b):
    assert [c.name for c in a.clips] == [c.name for c in b.clips]
    assert [x.name for x in a.actors] == [x.name for x in b.actors]
    for x, y in zip(a.clips, b.clips):
        np.testing.assert_array_equal(x.trajectory, y.trajectory)
        np.testing.assert_array_equal(x.mi.limb_n, y.mi.limb_n)
        np.testing.assert_array_equal(x.box, y.box)
    np.testing.assert_array_equal(a.pose_features, b.pose_features)
    np.testing.assert_array_equal(a.pose_points, b.pose_points)
    np.testing.assert_array_equal(a.clustering.labels, b.clustering.labels)
    np.testing.assert_array_equal(a.clustering.links, b.clustering.links)


def test_cold_then_warm(built):
    data, cache, db = built
    assert db.cache_status == "built" and db.rebuilt_takes == N_TAKES and cache.is_file()
    assert len({a.name for a in db.actors}) == 4
    warm = no_warnings(lambda: open_database(data, cache))
    assert warm.cache_status == "loaded" and warm.rebuilt_takes == 0 and not warm.reclustered
    assert warm.build_seconds == pytest.approx(db.build_seconds)
    assert warm.info() == db.info()
    same_database(db, warm)
    # the warm load did not rewrite the file
    mtime = cache.stat().st_mtime_ns
    open_database(data, cache)
    assert cache.stat().st_mtime_ns == mtime


def test_the_cache_holds_plain_arrays_only(built):
    _, cache, _ = built
    with np.load(cache, allow_pickle=False) as z:
        for name in z.files:
            assert z[name].dtype != object, name
        meta = json.loads(str(z["meta"]))
    assert meta["format"] == CACHE_FORMAT and len(meta["takes"]) == N_TAKES
    previous, _ = read_cache(cache)
    assert len(previous.takes) == N_TAKES and previous.clustering is not None


def test_a_changed_take_rebuilds_only_that_take(built):
    data, cache, db = built
    path = data / "hdm05/asf_amc/HDM_bd_kickLFront1Reps_002_120.amc"
    lines = path.read_bytes().split(b"\n")
    i = next(k for k, line in enumerate(lines) if line.startswith(b"root "))
    values = lines[i].split()
    values[1] = b"%.5f" % (float(values[1]) + 0.5)  # move the root half a unit in one frame
    lines[i] = b" ".join(values) + b"\r"
    path.write_bytes(b"\n".join(lines))
    updated = open_database(data, cache)
    assert updated.cache_status == "updated" and updated.rebuilt_takes == 1 and updated.reclustered
    again = open_database(data, cache)
    assert again.cache_status == "loaded" and again.rebuilt_takes == 0


def test_an_added_take_rebuilds_only_that_take(built, mocap_dir):
    data, cache, db = built
    rel = "hdm05/asf_amc/HDM_bd_kickLFront1Reps_005_120.amc"
    shutil.copyfile(mocap_dir / rel, data / rel)
    updated = open_database(data, cache)
    assert updated.rebuilt_takes == 1 and len(updated.take_data) == N_TAKES + 1
    assert len(updated.clips) == len(db.clips) + len([c for c in updated.clips if c.take == rel])
    assert any(c.take == rel for c in updated.clips)


def test_a_removed_take_rebuilds_nothing(built):
    data, cache, db = built
    (data / "hdm05/asf_amc/HDM_mm_kickLFront1Reps_020_120.amc").unlink()
    updated = open_database(data, cache)
    assert updated.rebuilt_takes == 0 and updated.cache_status == "updated" and updated.reclustered
    assert len(updated.take_data) == N_TAKES - 1
    assert not any(c.take.endswith("_020_120.amc") for c in updated.clips)


def test_a_changed_skeleton_rebuilds_its_actors_takes(built):
    data, cache, db = built
    asf = data / "hdm05/asf_amc/HDM_mm.asf"
    asf.write_bytes(asf.read_bytes() + b"\r\n")  # same skeleton, other bytes
    updated = open_database(data, cache)
    assert updated.rebuilt_takes == 2  # the two mm takes


def test_a_new_reference_take_rebuilds_the_actors_other_takes(built, mocap_dir):
    """Bandai's rest pose is not upright: its frames are aligned on its first take. A take that
    sorts first changes that reference, so the actor's other takes are encoded again."""
    data, cache, db = built
    bandai = db.actors[db.actor_index("bandai:dataset-1")]
    assert bandai.reference_key != "rest"
    shutil.copyfile(mocap_dir / BANDAI / "dataset-1_punch_normal_002.bvh",
                    data / BANDAI / "dataset-1_aaa_punch_normal_002.bvh")
    updated = open_database(data, cache)
    assert updated.rebuilt_takes == 3
    assert updated.actors[updated.actor_index("bandai:dataset-1")].reference_key != bandai.reference_key


def test_rebuild_ignores_the_cache(built):
    data, cache, db = built
    cold = open_database(data, cache, rebuild=True)
    assert cold.cache_status == "built" and cold.rebuilt_takes == N_TAKES
    same_database(db, cold)


def test_other_settings_rebuild(built):
    data, cache, db = built
    fewer = open_database(data, cache, k=7)
    assert fewer.rebuilt_takes == 0 and fewer.base_clustering.k == 7 and fewer.cache_status == "updated"
    assert open_database(data, cache, k=7).cache_status == "loaded"
    slower = open_database(data, cache, k=7, pose_rate=10.0)
    assert slower.rebuilt_takes == N_TAKES and slower.n_poses < db.n_poses


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty"])
def test_a_damaged_cache_is_rebuilt_with_a_warning(built, damage):
    data, cache, db = built
    raw = bytearray(cache.read_bytes())
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "flip":
        for k in range(len(raw) // 3, len(raw) // 3 + 64):
            raw[k] ^= 0x5A
    elif damage == "garbage":
        raw = bytearray(b"this is not a zip file" * 100)
    else:
        raw = bytearray()
    cache.write_bytes(bytes(raw))
    with pytest.raises(CacheError):
        read_cache(cache)
    with pytest.warns(CacheWarning, match="rebuilding"):
        rebuilt = open_database(data, cache)
    assert rebuilt.cache_status == "built" and rebuilt.rebuilt_takes == N_TAKES
    same_database(db, rebuilt)
    assert no_warnings(lambda: open_database(data, cache)).cache_status == "loaded"


def test_a_cache_with_a_wrong_digest_or_format_is_not_used(built, tmp_path):
    data, cache, db = built
    with np.load(cache, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    tampered = dict(arrays)
    tampered["take.trajectory"] = arrays["take.trajectory"] + 1.0  # valid zip, wrong content
    np.savez(tmp_path / "tampered.npz", **tampered)
    with pytest.raises(CacheError, match="digest"):
        read_cache(tmp_path / "tampered.npz")

    from vrfighter.motion.dbcache import _digest
    meta = json.loads(str(arrays["meta"]))
    meta["format"] = CACHE_FORMAT + 1
    other = {k: v for k, v in arrays.items() if k != "digest"}
    other["meta"] = np.array(json.dumps(meta))
    other["digest"] = np.array(_digest(other))
    np.savez(tmp_path / "other.npz", **other)
    with pytest.raises(CacheError, match="format"):
        read_cache(tmp_path / "other.npz")

    short = {k: v for k, v in arrays.items() if k not in ("digest", "take.pose_points")}
    short["take.pose_points"] = arrays["take.pose_points"][:-30]
    short["digest"] = np.array(_digest(short))
    np.savez(tmp_path / "short.npz", **short)
    with pytest.raises(CacheError, match="pose_points"):
        read_cache(tmp_path / "short.npz")


def test_a_zip_member_with_a_bad_crc_is_detected(built, tmp_path):
    _, cache, _ = built
    # rewrite one member's bytes in place, keeping sizes (so only the CRC/digest can tell)
    raw = bytearray(cache.read_bytes())
    with zipfile.ZipFile(cache) as z:
        info = z.getinfo("take.root_yaw.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    raw[start:start + 8] = b"\x00" * 8
    bad = tmp_path / "crc.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(CacheError):
        read_cache(bad)


def test_save_is_atomic(built, monkeypatch):
    data, cache, db = built
    before = cache.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(RuntimeError):
        save_cache(db, cache)
    assert cache.read_bytes() == before
    assert list(cache.parent.glob("*.tmp")) == []


# ----------------------------------------------------------------------------- sidecars

SIDECAR = """format = 1
take = "cmu-mocap/bvh/135_04.bvh"
mode = "replace"

[[strike]]
kind = "left_kick"
hit_time = 4.85
start_time = 4.2
stop_time = 5.6
"""


def test_a_sidecar_replaces_the_takes_clips_and_rebuilds_only_it(built, tmp_path):
    data, cache, db = built
    annotations = tmp_path / "annotations"
    sidecar = annotations / "cmu-mocap/bvh/135_04.bvh.strikes.toml"
    sidecar.parent.mkdir(parents=True)
    sidecar.write_text(SIDECAR)
    # the annotation directory is a setting: every take's key changes once, then only 135_04
    open_database(data, cache, annotation_dir=annotations)
    sidecar.write_text(SIDECAR.replace("hit_time = 4.85", "hit_time = 4.80"))
    updated = open_database(data, cache, annotation_dir=annotations)
    assert updated.rebuilt_takes == 1
    clips = [c for c in updated.clips if c.take == "cmu-mocap/bvh/135_04.bvh" and not c.mirrored]
    assert [(c.kind, c.hit_frame, c.start, c.stop, c.source) for c in clips] == \
        [("left_kick", 576, 504, 672, "annotation")]


def test_a_sidecar_beside_the_take_is_used(built):
    data, cache, db = built
    (data / "cmu-mocap/bvh/135_04.bvh.strikes.toml").write_text(SIDECAR)
    updated = open_database(data, cache)
    assert updated.rebuilt_takes == 1
    assert [c.kind for c in updated.clips if c.take.endswith("135_04.bvh") and not c.mirrored] == ["left_kick"]


@pytest.mark.parametrize("text, field", [
    (SIDECAR.replace('kind = "left_kick"', 'kind = "left_kik"'), "strike[0].kind"),
    (SIDECAR.replace("hit_time = 4.85", "hit_time = 40.85"), "strike[0].hit_time"),
    (SIDECAR + "colour = 3\n", "colour"),
    ("format = 1\n[[strike\n", None),
])
def test_a_bad_sidecar_is_a_clear_error_and_leaves_the_cache(built, text, field):
    data, cache, db = built
    sidecar = data / "cmu-mocap/bvh/135_04.bvh.strikes.toml"
    sidecar.write_text(text)
    before = cache.read_bytes()
    with pytest.raises(DatabaseError) as err:
        open_database(data, cache)
    message = str(err.value)
    assert "135_04.bvh.strikes.toml" in message
    if field:
        assert field in message
    assert cache.read_bytes() == before
    sidecar.unlink()
    assert open_database(data, cache).cache_status == "loaded"


def test_an_unreadable_take_is_skipped_and_remembered(built):
    data, cache, db = built
    bad = data / "cmu-mocap/bvh/broken.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n")
    updated = open_database(data, cache)
    assert [rel for rel, _ in updated.skipped] == ["cmu-mocap/bvh/broken.bvh"]
    assert "broken.bvh" in updated.skipped[0][1]
    again = open_database(data, cache)
    assert again.cache_status == "loaded" and again.skipped == updated.skipped


def test_an_unwritable_cache_can_warn_instead(built, tmp_path):
    data, _, _ = built
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError):
        open_database(data, blocker / "db.npz")
    with pytest.warns(CacheWarning, match="cannot write"):
        db = open_database(data, blocker / "db.npz", write_errors="warn")
    assert db.cache_status == "not cached" and len(db.clips) > 0


def test_a_subset_cannot_be_saved(built, tmp_path):
    _, _, db = built
    with pytest.raises(ValueError, match="subset"):
        save_cache(db.select([0, 1]), tmp_path / "subset.npz")

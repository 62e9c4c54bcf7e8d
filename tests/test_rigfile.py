"""Rig files: shipped ones load, round-trip and agree with the drivers; bad ones name the field."""

from __future__ import annotations

import dataclasses
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vrfighter.geom.atomic import write_text_atomic
from vrfighter.rig.geometry import RigidTransform
from vrfighter.rig.rigfile import (DEFAULT_SUPERVISOR_KEYS, RigFileError, dump_rig, load_rig, parse_rig, rig_from_dict,
                         save_rig, shipped_dir, shipped_rigs)

WALL = (shipped_dir() / "wall.toml").read_text(encoding="utf-8")


def doc(text: str = WALL) -> dict:
    return tomllib.loads(text)


def problems(d: dict) -> dict[str, str]:
    with pytest.raises(RigFileError) as info:
        rig_from_dict(d, "test.toml")
    return {p.field: p.reason for p in info.value.problems}


# ---------------------------------------------------------------------------------------------
# shipped rigs

def test_shipped_rigs_load_cleanly():
    assert set(shipped_rigs()) >= {"laptop", "wall", "cave"}
    for name in shipped_rigs():
        rig = load_rig(name)
        assert rig.name == name
        assert rig.warnings == ()
        assert rig.source.endswith(f"{name}.toml")


def test_shipped_rig_contents_match_the_issue():
    laptop, wall, cave = load_rig("laptop"), load_rig("wall"), load_rig("cave")
    s = laptop.screens[0]
    assert (s.width_m, s.height_m) == pytest.approx((0.34, 0.19))
    assert laptop.head.rest_position_m[2] == pytest.approx(0.6)        # seated 0.6 m away
    w = wall.screens[0]
    assert (w.width_m, w.height_m) == pytest.approx((3.0, 2.25))
    assert wall.head.rest_position_m[2] == pytest.approx(1.5)          # standing 1.5 m away
    assert [s.name for s in cave.screens] == ["front", "left", "right", "floor"]
    rest = np.array(cave.head.rest_position_m)
    for s in cave.screens:                                            # every screen faces the user
        assert (rest - np.array(s.lower_left)) @ s.normal > 0.5
    assert cave.tracker.calibration == "normal"
    assert np.allclose(cave.tracker.to_room.rotation @ [0, 0, 1], [0, 1, 0])   # tracker Z up -> room Y


def test_shipped_glasses_are_the_simulators_layout():
    from vrfighter.rig.model import DEFAULT_GLASSES_MM
    for name in shipped_rigs():
        assert np.array_equal(load_rig(name).glasses.markers_mm, np.array(DEFAULT_GLASSES_MM))


@pytest.mark.parametrize("name", ["laptop", "wall", "cave"])
def test_dump_parse_round_trip(name):
    rig = load_rig(name)
    text = dump_rig(rig, header="a header\nsecond line")
    assert text.startswith("# a header\n# second line\n")
    again = parse_rig(text, "again.toml")
    assert again == rig
    assert dump_rig(again, header="a header\nsecond line") == text


def test_round_trip_with_calibrated_values():
    rig = load_rig("wall")
    r = np.array([[0.8660254037844387, 0.0, 0.5], [0.0, 1.0, 0.0], [-0.5, 0.0, 0.8660254037844387]])
    rig = dataclasses.replace(
        rig, tracker=dataclasses.replace(rig.tracker, to_room=RigidTransform(r, [0.1234567, 0.0, 1.5])),
        glasses=dataclasses.replace(rig.glasses, in_body=RigidTransform(r.T, [0.001, 0.002, -0.003])))
    again = parse_rig(dump_rig(rig))
    assert np.allclose(again.tracker.to_room.rotation, r, atol=1e-12)
    assert np.allclose(again.tracker.to_room.translation, [0.1234567, 0.0, 1.5])
    assert np.allclose(again.glasses.in_body.translation, [0.001, 0.002, -0.003])
    assert "0x0955" in dump_rig(rig)


def test_supervisor_and_keypad_tables_parse_with_the_drivers():
    keypad = pytest.importorskip("vrfighter.drivers.keypad")
    trigger = pytest.importorskip("vrfighter.drivers.trigger")
    for name in shipped_rigs():
        rig = load_rig(name)
        keypad.parse_key_map(rig.supervisor.keys, "supervisor.keys")
        if rig.devices.keypad.options.get("keys"):
            keypad.parse_key_map(rig.devices.keypad.options["keys"])
        if rig.devices.trigger.options.get("codes"):
            trigger.parse_codes(rig.devices.trigger.options["codes"])
    keypad.parse_key_map(DEFAULT_SUPERVISOR_KEYS)


def test_device_options_are_the_driver_fields():
    rig = load_rig("wall")
    e = rig.devices.emitter
    assert not e.enabled
    assert e.options["kind"] == "nvstusb" and e.options["vendor_id"] == 0x0955
    assert rig.devices.trigger.options["codes"]["hit"] == 3
    assert rig.devices.trigger.options["port"] == "/dev/ttyUSB0"
    assert not load_rig("laptop").devices.trigger.enabled


# ---------------------------------------------------------------------------------------------
# the judged bad files

def test_missing_field_is_named():
    d = doc()
    del d["tracker"]["port"]
    assert problems(d) == {"tracker.port": "missing field"}
    d = doc()
    del d["glasses"]
    assert problems(d)["glasses"] == "missing table"
    d = doc()
    del d["screens"][0]["upper_left"]
    assert problems(d) == {"screens[0].upper_left": "missing field"}


def test_wrong_type_is_named():
    d = doc()
    d["tracker"]["port"] = "5000"
    assert problems(d) == {"tracker.port": "expected an integer, got a string '5000'"}
    d = doc()
    d["screens"][0]["lower_left"] = [0, "a", 0]
    assert "expected a number" in problems(d)["screens[0].lower_left"]
    d = doc()
    d["display"]["swap_eyes"] = 1
    assert problems(d)["display.swap_eyes"].startswith("expected true or false")


def test_corners_not_forming_a_rectangle():
    d = doc()
    d["screens"][0]["upper_left"] = [-1.2, 2.25, 0.0]        # leans right: 82.4° at lower-left
    reason = problems(d)["screens[0].upper_left"]
    assert "do not form a rectangle" in reason and "82.41°" in reason
    d = doc()
    d["screens"][0]["upper_right"] = [1.5, 2.25, 0.2]          # 200 mm out of the plane
    reason = problems(d)["screens[0].upper_right"]
    assert "do not form a rectangle" in reason and "out of the plane" in reason
    d = doc()
    d["screens"][0]["upper_right"] = [1.501, 2.251, 0.0]       # 1.4 mm: fine
    rig_from_dict(d)


def test_ipd_of_two_metres():
    d = doc()
    d["glasses"]["ipd_mm"] = 2000.0
    assert problems(d) == {"glasses.ipd_mm": "2000 mm is outside the human range 40..85 mm"}
    d["glasses"]["ipd_mm"] = 0.063
    assert "did you give metres?" in problems(d)["glasses.ipd_mm"]


def test_every_problem_is_reported_at_once_with_the_file_name():
    d = doc()
    d["tracker"]["port"] = 70000
    d["glasses"]["ipd_mm"] = 2000
    d["display"]["stereo"] = "3d"
    with pytest.raises(RigFileError) as info:
        rig_from_dict(d, "lab.toml")
    assert set(info.value.fields) == {"tracker.port", "glasses.ipd_mm", "display.stereo"}
    lines = str(info.value).splitlines()
    assert len(lines) == 3 and all(line.startswith("lab.toml: ") for line in lines)
    assert "lab.toml: tracker.port: must be a UDP port 1..65535, got 70000" in lines


def test_typo_suggests_the_field():
    d = doc()
    d["glasses"]["ipd"] = d["glasses"].pop("ipd_mm")
    p = problems(d)
    assert p["glasses.ipd"].startswith("unknown field (did you mean 'ipd_mm'?)")
    assert p["glasses.ipd_mm"] == "missing field"


def test_toml_syntax_error_has_the_line():
    with pytest.raises(RigFileError) as info:
        parse_rig(WALL.replace("port = 5000", "port = = 5000"), "bad.toml")
    assert info.value.line == WALL.splitlines().index("port = 5000") + 1
    assert str(info.value).startswith(f"bad.toml:{info.value.line}: not valid TOML")


@pytest.mark.parametrize("path, value, field, words", [
    (("tracker", "calibration"), "zup", "tracker.calibration", "normal"),
    (("tracker", "multicast_group"), "192.168.0.1", "tracker.multicast_group", "not a multicast"),
    (("tracker", "allowed_hosts"), ["bad host!"], "tracker.allowed_hosts[0]", "not an IP address"),
    (("tracker", "glasses_body_id"), -1, "tracker.glasses_body_id", ">= 0"),
    (("tracker", "to_room", "rotation"), [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "tracker.to_room.rotation", "orthonormal"),
    (("tracker", "to_room", "rotation"), [[-1, 0, 0], [0, 1, 0], [0, 0, 1]], "tracker.to_room.rotation", "reflection"),
    (("tracker", "to_room", "translation_m"), [0, 1500, 0], "tracker.to_room.translation_m", "not mm"),
    (("glasses", "markers_mm"), [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], "glasses.markers_mm", "did you give metres"),
    (("glasses", "markers_mm"), [[0, 0, 0], [50, 0, 0], [100, 0, 0]], "glasses.markers_mm", "collinear"),
    (("glasses", "markers_mm"), [[0, 0, 0], [50, 0, 0]], "glasses.markers_mm", "at least 3"),
    (("glasses", "eye_centre_mm"), [0, -300, 0], "glasses.eye_centre_mm", "within 200 mm"),
    (("head", "min_markers"), 2, "head.min_markers", "at least 3"),
    (("head", "source"), "optical", "head.source", "auto, 6d, 3d"),
    (("head", "prediction_s"), 1.0, "head.prediction_s", "0..0.2"),
    (("head", "filter", "min_cutoff_hz"), 0.0, "head.filter.min_cutoff_hz", "> 0"),
    (("display", "near_m"), 200.0, "display.near_m", "near_m < far_m"),
    (("display", "refresh_hz"), 5, "display.refresh_hz", "20..480"),
    (("fighter", "distance_band_m"), [1.6, 0.8], "fighter.distance_band_m", "0 < near < far"),
    (("fighter", "head_radius_m"), 120, "fighter.head_radius_m", "0.01 to 0.5 m"),
    (("supervisor", "keys", "A"), "left_punhc", "supervisor.keys.A", "did you mean 'left_punch'"),
    (("supervisor", "keys", "1"), "select_character", "supervisor.keys.1", "needs a number"),
    (("supervisor", "keys", "a"), "mark", "supervisor.keys.a", "same key as 'A'"),
    (("devices", "trigger", "codes", "hit"), 300, "devices.trigger.codes.hit", "0..255"),
    (("devices", "emitter", "kind"), "xpand", "devices.emitter.kind", "nvstusb"),
    (("devices", "emitter", "firmwear"), "x.fw", "devices.emitter.firmwear", "did you mean 'firmware'"),
    (("rig", "schema"), 2, "rig.schema", "schema 1"),
])
def test_bad_values_name_their_field(path, value, field, words):
    d = doc()
    table = d
    for key in path[:-1]:
        table = table.setdefault(key, {})
    table[path[-1]] = value
    p = problems(d)
    assert field in p, p
    assert words in p[field], p[field]


def test_screen_facing_away_from_the_user():
    d = doc()
    s = d["screens"][0]
    s["lower_left"], s["lower_right"] = s["lower_right"], s["lower_left"]
    s["upper_left"] = [1.5, 2.25, 0.0]
    assert "behind this screen" in problems(d)["screens[0].lower_right"]


def test_duplicate_screen_names_and_bad_pixels():
    d = doc((shipped_dir() / "cave.toml").read_text())
    d["screens"][1]["name"] = "front"
    d["screens"][2]["pixels"] = [0, 1200]
    p = problems(d)
    assert "also the name of screens[0]" in p["screens[1].name"]
    assert "1..16384" in p["screens[2].pixels"]


def test_enabled_devices_need_their_address():
    d = doc()
    d["devices"]["keypad"]["enabled"] = True
    d["devices"]["trigger"]["enabled"] = True
    del d["devices"]["trigger"]["port"]
    p = problems(d)
    assert "vendor_id and product_id" in p["devices.keypad.path"]
    assert p["devices.trigger.port"].startswith("missing field")
    d = doc()
    d["devices"]["emitter"]["enabled"] = True
    rig = rig_from_dict(d)
    assert any("nvstusb.fw" in w for w in rig.warnings)


def test_warnings_do_not_stop_loading():
    d = doc()
    d["tracker"]["calibration"] = "normal"              # but to_room is the identity (Y up)
    d["display"]["stereo"] = "frame-sequential"
    d["display"]["refresh_hz"] = 60.0
    d["screens"][0]["pixels"] = [1920, 1080]            # 16:9 pixels on a 4:3 wall
    rig = rig_from_dict(d)
    text = "\n".join(rig.warnings)
    assert "tracker.to_room.rotation" in text and "display.refresh_hz" in text and "screens[0].pixels" in text


def test_minimal_rig_gets_defaults():
    text = """
[tracker]
port = 5000
calibration = "normal"
glasses_body_id = 1
[glasses]
markers_mm = [[-92.2, -33.8, 12.8], [76.8, -35.8, 16.8], [-40.2, 26.2, -6.2], [53.8, 0.2, -21.2], [1.8, 43.2, -2.2]]
eye_centre_mm = [0, -32, -12]
ipd_mm = 64
[display]
stereo = "mono"
refresh_hz = 60
[[screens]]
name = "desk"
lower_left = [-0.3, 0.8, 0]
lower_right = [0.3, 0.8, 0]
upper_left = [-0.3, 1.15, 0]
pixels = [1920, 1080]
"""
    rig = parse_rig(text, "min.toml")
    assert rig.name == "min"
    assert np.allclose(rig.tracker.to_room.rotation, [[1, 0, 0], [0, 0, 1], [0, -1, 0]])   # Normal mode default
    assert rig.head.source == "auto" and rig.fighter.distance_band_m == (0.8, 1.6)
    assert rig.fighter.head_radius_m == 0.12
    assert rig.supervisor.keys == DEFAULT_SUPERVISOR_KEYS
    assert not rig.devices.emitter.enabled
    assert parse_rig(dump_rig(rig)) == rig


# ---------------------------------------------------------------------------------------------
# loading and writing files

def test_load_by_name_path_and_missing(tmp_path):
    assert load_rig("wall") == load_rig(shipped_dir() / "wall.toml")
    with pytest.raises(RigFileError, match="no such rig file"):
        load_rig(tmp_path / "nope.toml")
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("[rig]\nname = \"caf\xe9\"\n".encode("latin-1"))
    with pytest.raises(RigFileError, match="not UTF-8"):
        load_rig(bad)


def test_save_is_atomic_and_keeps_a_backup(tmp_path, monkeypatch):
    path = tmp_path / "lab.toml"
    rig = load_rig("wall")
    assert save_rig(rig, path) is None
    first = path.read_text()
    moved = dataclasses.replace(rig, name="lab2")
    bak = save_rig(moved, path)
    assert bak == tmp_path / "lab.toml.bak" and bak.read_text() == first
    assert load_rig(path).name == "lab2"
    # a failure before the rename leaves the file as it was and no temporary behind
    def boom(src, dst):
        raise OSError("disk full")
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_text_atomic(path, "garbage")
    assert load_rig(path).name == "lab2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lab.toml", "lab.toml.bak"]


def test_save_refuses_an_invalid_rig(tmp_path):
    rig = load_rig("wall")
    bad = dataclasses.replace(rig, glasses=dataclasses.replace(rig.glasses, ipd_mm=2000.0))
    with pytest.raises(RigFileError, match="glasses.ipd_mm"):
        save_rig(bad, tmp_path / "x.toml")
    assert not (tmp_path / "x.toml").exists()

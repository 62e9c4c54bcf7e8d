"""Data-directory resolution: --data, then $VRFIGHTER_DATA, then ../shared/mocap, then the cache."""

from __future__ import annotations

from pathlib import Path

import pytest

from vrfighter.runtime.data import datadir
from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir


@pytest.fixture
def layout(tmp_path):
    """A fake checkout (<tmp>/main with a vrfighter pyproject) beside <tmp>/shared/mocap."""
    root = tmp_path / "main"
    root.mkdir()
    (root / "pyproject.toml").write_text('[project]\nname = "vrfighter"\n')
    beside = tmp_path / "shared" / "mocap"
    beside.mkdir(parents=True)
    explicit = tmp_path / "explicit"
    explicit.mkdir()
    from_env = tmp_path / "from_env"
    from_env.mkdir()
    home = tmp_path / "home"
    home.mkdir()
    return {"root": root, "beside": beside, "explicit": explicit, "env": from_env, "home": home}


def test_explicit_wins_over_everything(layout):
    env = {"VRFIGHTER_DATA": str(layout["env"])}
    r = resolve_data_dir(str(layout["explicit"]), env=env, root=layout["root"], home=layout["home"])
    assert r.path == layout["explicit"].resolve()
    assert r.rule == "--data" and r.exists
    assert r.describe() == f"data: {layout['explicit'].resolve()} (from --data)"


def test_env_wins_over_checkout_and_cache(layout):
    env = {"VRFIGHTER_DATA": str(layout["env"])}
    r = resolve_data_dir(None, env=env, root=layout["root"], home=layout["home"])
    assert (r.path, r.rule) == (layout["env"].resolve(), "VRFIGHTER_DATA")
    assert "(from VRFIGHTER_DATA)" in r.describe()


def test_empty_env_is_ignored(layout):
    r = resolve_data_dir("", env={"VRFIGHTER_DATA": ""}, root=layout["root"], home=layout["home"])
    assert r.rule == "checkout"


def test_checkout_beside_repository(layout):
    r = resolve_data_dir(None, env={}, root=layout["root"], home=layout["home"])
    assert (r.path, r.rule) == (layout["beside"].resolve(), "checkout")
    assert "../shared/mocap beside the checkout" in r.describe()


def test_cache_when_nothing_else(layout):
    layout["beside"].rmdir()
    r = resolve_data_dir(None, env={}, root=layout["root"], home=layout["home"])
    assert r.path == layout["home"] / ".cache" / "vrfighter" / "mocap"
    assert r.rule == "user cache" and not r.exists
    assert "vrfighter data fetch" in r.describe()
    r.path.mkdir(parents=True)
    again = resolve_data_dir(None, env={}, root=None, home=layout["home"])
    assert again.rule == "user cache" and again.exists


def test_no_root_skips_checkout_rule(layout):
    r = resolve_data_dir(None, env={}, root=None, home=layout["home"])
    assert r.rule == "user cache"


@pytest.mark.parametrize("which", ["explicit", "env"])
def test_missing_explicit_dir_is_an_error(layout, which):
    missing = layout["root"].parent / "nope"
    with pytest.raises(DataDirError) as info:
        if which == "explicit":
            resolve_data_dir(str(missing), env={}, root=layout["root"], home=layout["home"])
        else:
            resolve_data_dir(None, env={"VRFIGHTER_DATA": str(missing)}, root=layout["root"],
                             home=layout["home"])
    text = str(info.value)
    assert str(missing) in text and "does not exist" in text
    assert ("--data" if which == "explicit" else "VRFIGHTER_DATA") in text


def test_file_instead_of_dir_is_an_error(layout):
    f = layout["root"] / "pyproject.toml"
    with pytest.raises(DataDirError, match="not a folder"):
        resolve_data_dir(str(f), env={}, root=layout["root"], home=layout["home"])


def test_user_cache_dir_rules(tmp_path):
    home = tmp_path / "h"
    assert datadir.user_cache_dir({}, home, "posix") == home / ".cache" / "vrfighter" / "mocap"
    xdg = tmp_path / "xdg"
    assert datadir.user_cache_dir({"XDG_CACHE_HOME": str(xdg)}, home, "posix") == \
        xdg / "vrfighter" / "mocap"
    # the XDG spec says a relative XDG_CACHE_HOME is to be ignored
    assert datadir.user_cache_dir({"XDG_CACHE_HOME": "rel/x"}, home, "posix") == \
        home / ".cache" / "vrfighter" / "mocap"
    local = tmp_path / "AppData" / "Local"
    assert datadir.user_cache_dir({"LOCALAPPDATA": str(local)}, home, "nt") == \
        local / "vrfighter" / "cache" / "mocap"


def test_repo_root_finds_only_vrfighter(tmp_path):
    other = tmp_path / "other"
    (other / "src" / "pkg").mkdir(parents=True)
    (other / "pyproject.toml").write_text('[project]\nname = "something-else"\n')
    assert datadir.repo_root(other / "src" / "pkg") is None
    ours = tmp_path / "ours"
    (ours / "runtime").mkdir(parents=True)
    (ours / "pyproject.toml").write_text('[project]\nname = "vrfighter"\n')
    assert datadir.repo_root(ours / "runtime") == ours


def test_real_repo_root_is_this_checkout():
    here = Path(__file__).resolve().parents[1]
    assert datadir.repo_root() == here
    assert datadir.checkout_data_dir(here) == (here.parent / "shared" / "mocap").resolve()

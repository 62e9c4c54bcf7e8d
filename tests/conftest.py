"""Shared fixtures: where the real motion-capture files are."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def find_mocap_dir() -> Path | None:
    """The real data: $VRFIGHTER_DATA, else ../shared/mocap beside the checkout, else None."""
    env = os.environ.get("VRFIGHTER_DATA")
    if env and Path(env).is_dir():
        return Path(env)
    beside = REPO.parent / "shared" / "mocap"
    return beside if beside.is_dir() else None


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    """Directory holding cmu-mocap/, hdm05/, bandai-.../, assimp-boxing-toes/ (skips if absent)."""
    found = find_mocap_dir()
    if found is None:
        pytest.skip("no motion-capture data: set VRFIGHTER_DATA or place ../shared/mocap beside the checkout")
    return found


@pytest.fixture(scope="module")
def ctx():
    """A headless (EGL) moderngl context for the render tests, one per module (skips without GL)."""
    from vrfighter.runtime.render.context import RenderContextError, create_headless_context

    try:
        context = create_headless_context()
    except RenderContextError as err:
        pytest.skip(f"no headless OpenGL: {err}")
    yield context
    context.release()

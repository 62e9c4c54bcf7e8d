"""The renderer: a moderngl scene of the fighter, the rig's screens and the user, drawn through
per-eye views (the wall's off-axis projection, or an operator camera) by a stereo presenter.

- :mod:`.context`: GL contexts (headless EGL, X11 fallback) and the stereo-mode fallback chain;
- :mod:`.window`: a glfw window under X11 whose keys, resizes and close requests come back as events;
- :mod:`.scene`: GPU resources made once; a frame writes instance data and uniforms, then draws;
- :mod:`.views`: the wall view (eyes through the rig's screens) and the operator camera;
- :mod:`.presenters`: quad-buffer, frame-sequential, side-by-side, top-bottom, anaglyph, mono
  (their names in :mod:`.modes`, importable without GL);
- :mod:`.hud`: the operator's text overlay; :mod:`.still`: one frame to a PNG, headless.

Matrices follow :mod:`vrfighter.rig.projection`: row-major float64 ``(4, 4)``, column vectors,
``clip = projection @ view @ [x, y, z, 1]`` in the room frame.
"""

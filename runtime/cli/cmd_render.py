"""`vrfighter render-still`: one frame of the renderer to a PNG, headless (EGL, no display needed).

    vrfighter render-still [--rig FILE|NAME] [--character NAME] [--pose FILE:FRAME]
                           [--view wall|operator] [--stereo MODE] [--screen NAME]
                           [--size WxH] [--supersample N] [--json] --out frame.png
    vrfighter render-still --rig cave --all-screens [--ppm N] --out cave.png

The wall view is what the user sees on one screen of the rig (off-axis, from the eyes of a viewer
at the rig's head rest position); the operator view is the supervisor's third-person camera with
the user's head, the strike target and the HUD. ``--pose`` takes a frame of a BVH or AMC file
(relative paths are looked up in the data directory too), placed on the rig's fighter start
position facing the user; without it a built-in mannequin stands there. ``--character`` picks
the fighter's colour from the character library (``calibration/characters.toml``) or a palette
name. ``--all-screens`` draws one frame on every screen (mono, from the eyes' midpoint) and lays
them out unfolded around the main screen, as the CAVE's render nodes show it: the edges must meet
(:func:`vrfighter.runtime.cluster.unfold.render_unfolded`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(sub) -> None:
    """Add ``render-still`` to the subcommand parser ``sub``."""
    from . import args as A  # stdlib only (the parser must stay light)
    from vrfighter.runtime.render.modes import DISPLAY_ONLY_MODES, MODES  # names only, no GL

    still_modes = [m for m in MODES if m not in DISPLAY_ONLY_MODES]
    parser = sub.add_parser("render-still", help="render one frame of the wall or operator view to a PNG")
    parser.add_argument("--rig", default="wall", metavar="FILE",
                        help="rig file, or a shipped rig's name (wall, laptop, cave; default: wall)")
    parser.add_argument("--character", metavar="NAME",
                        help="fighter colour: a character of the library, or red/green/purple/...")
    parser.add_argument("--pose", metavar="FILE:FRAME",
                        help="a frame of a BVH/AMC file, e.g. cmu-mocap/bvh/135_09.bvh:504 "
                             "(default: the built-in mannequin)")
    parser.add_argument("--view", choices=("wall", "operator"), default="wall",
                        help="the user's view through a screen, or the operator camera (default: wall)")
    parser.add_argument("--stereo", choices=MODES, default="mono", metavar="MODE",
                        help=f"presenter: {', '.join(still_modes)} (default: mono); quad and "
                             "frame-sequential need a display")
    parser.add_argument("--screen", metavar="NAME", help="which screen of the rig (default: the first)")
    parser.add_argument("--size", metavar="WxH", help="each eye's image in pixels (default: 1280 wide "
                        "at the screen's aspect; 1280x720 for the operator view)")
    parser.add_argument("--supersample", type=A.int_range(1, 8), default=2, metavar="N",
                        help="render N times larger and average down (default: 2; 1 = exact pixels)")
    parser.add_argument("--all-screens", action="store_true",
                        help="every screen of the rig, laid out unfolded around the main one (a CAVE)")
    parser.add_argument("--ppm", type=A.number_range(10, 2000), default=200.0, metavar="N",
                        help="--all-screens: pixels per metre of screen, 10..2000 (default: 200)")
    parser.add_argument("--out", required=True, metavar="PNG", help="output image")
    parser.add_argument("--json", action="store_true", help="print what was rendered as one JSON object")
    parser.set_defaults(func=run)


def _parse_size(text) -> tuple[int, int] | None:
    """``--size`` checked by :func:`vrfighter.runtime.cli.args.size` (the message says the limit);
    ValueError for a bad one (the handler's one error line)."""
    from . import args as A  # stdlib only (the parser must stay light)
    if text is None or isinstance(text, tuple):
        return text
    import argparse

    try:
        return A.size(text)
    except argparse.ArgumentTypeError as err:
        raise ValueError(f"--size: {err}") from None


def _resolve_pose_path(path: str, data_arg: str | None) -> Path:
    p = Path(path).expanduser()
    if p.is_file() or p.is_absolute():
        return p
    from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir

    try:
        data = resolve_data_dir(data_arg)
    except DataDirError:
        return p
    candidate = data.path / p
    return candidate if candidate.is_file() else p


def character_colour(name: str | None) -> tuple[tuple[float, float, float], str]:
    """``(colour, where it came from)`` for ``--character``: the library's character, else a
    palette name; ValueError listing both for anything else."""
    from vrfighter.runtime.render.scene import CHARACTER_COLOURS

    if name is None:
        return CHARACTER_COLOURS["default"], "default"
    known: list[str] = []
    try:
        from vrfighter.calibration.library import CHARACTERS_FILE
        from vrfighter.motion.characters import load_characters

        characters = load_characters(CHARACTERS_FILE)
        if name in characters:
            return tuple(characters[name].colour), f"character library ({CHARACTERS_FILE.name})"
        known = list(characters)
    except Exception as err:  # the library is optional for a still: fall back to the palette
        print(f"warning: character library not read ({err}); using the palette", file=sys.stderr)
    key = name.strip().lower()
    if key in CHARACTER_COLOURS:
        return CHARACTER_COLOURS[key], "palette"
    raise ValueError(f"--character {name!r}: not in the character library ({', '.join(known) or 'none'}) "
                     f"nor a palette colour ({', '.join(CHARACTER_COLOURS)})")


def run(args) -> int:
    """Render and write the PNG; exit 0, or 2 with one ``error:`` line for any bad input."""
    from vrfighter.motion.errors import MotionFormatError
    from vrfighter.rig.projection import ProjectionError
    from vrfighter.rig.rigfile import RigFileError

    from vrfighter.runtime.render.context import RenderContextError
    from vrfighter.runtime.render.still import (StillError, load_still_rig, mannequin, parse_pose_spec, pick_screen,
                               pose_from_file, render_still, save_png, still_state)

    try:
        size = _parse_size(args.size)
        rig = load_still_rig(args.rig)
        colour, colour_source = character_colour(args.character)
        if args.pose:
            file, frame = parse_pose_spec(args.pose)
            path = _resolve_pose_path(file, getattr(args, "data", None))
            positions, parents = pose_from_file(path, frame, at=rig.fighter_position)
            pose = f"{path}:{frame}"
        else:
            positions, parents = mannequin(rig.fighter_position)
            pose = "built-in mannequin"
        if args.all_screens:
            return _all_screens(args, rig, positions, parents, colour, pose)
        screen = pick_screen(rig, args.screen) if args.view == "wall" else None
        state = still_state(positions, parents, rig, character=args.character, colour=colour)
        image = render_still(rig, state, view=args.view, stereo=args.stereo, size=size,
                             screen=args.screen, supersample=args.supersample)
        out = save_png(image, args.out)
    except (ValueError, StillError, RigFileError, MotionFormatError, ProjectionError,
            RenderContextError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"error: {getattr(err, 'filename', None) or args.out}: {err.strerror or err}", file=sys.stderr)
        return 2
    info = {
        "out": str(out), "width": int(image.shape[1]), "height": int(image.shape[0]),
        "view": args.view, "stereo": args.stereo, "rig": rig.name,
        "screen": getattr(screen, "name", None), "pose": pose,
        "character": args.character or "default", "colour": [round(c, 3) for c in colour],
        "colour_source": colour_source,
    }
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        where = f" of screen {info['screen']!r}" if info["screen"] else ""
        print(f"wrote {out} ({info['width']}x{info['height']}, {args.view} view{where}, "
              f"{args.stereo}, rig {rig.name!r}, pose {pose})")
    return 0


def _all_screens(args, rig, positions, parents, colour, pose) -> int:
    """``--all-screens``: one frame on every screen, unfolded, to one PNG."""
    from vrfighter.runtime.cluster.state import from_session
    from vrfighter.runtime.cluster.unfold import render_unfolded
    from vrfighter.runtime.render.still import save_png

    if not 10.0 <= args.ppm <= 2000.0:
        raise ValueError(f"--ppm {args.ppm:g}: expected 10..2000 pixels per metre")
    name = args.character or "default"
    state = from_session(0, 0.0, (rig.left_eye, rig.right_eye), positions, parents, name, colour=colour,
                         head_target=rig.target)
    image, placements = render_unfolded(rig.screens, state, ppm=args.ppm)
    out = save_png(image, args.out)
    info = {"out": str(out), "width": int(image.shape[1]), "height": int(image.shape[0]), "rig": rig.name,
            "view": "unfolded", "pose": pose, "ppm": args.ppm,
            "screens": [{"name": p.name, "x": p.x, "y": p.y, "width": p.width, "height": p.height} for p in placements]}
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"wrote {out} ({info['width']}x{info['height']}, {len(placements)} screens unfolded: "
              f"{', '.join(p.name for p in placements)}, rig {rig.name!r}, pose {pose})")
    return 0

"""`vrfighter characters`: list the character library with heights and segment lengths."""

from __future__ import annotations

import json
import sys


def register(sub) -> None:
    """Add ``characters`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("characters", help="list the character library (heights, segment lengths)")
    parser.add_argument("--json", action="store_true",
                        help="print a JSON list of {name, height_m, segments, spine_joints, colour, ...}")
    parser.add_argument("--file", metavar="TOML", default=None,
                        help="character library file (default: the shipped one)")
    parser.add_argument("--actor", metavar="FILE", action="append", default=[],
                        help="also list the skeleton of a .bvh/.amc/.asf file as a character "
                             "(repeatable)")
    parser.set_defaults(func=run_characters)


def collect(file: str | None = None, actors: list[str] | tuple[str, ...] = ()) -> list:
    """The library's characters (``Character``, in file order), then one per actor file."""
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import character_from_skeleton, load_characters
    from vrfighter.motion.io import load_motion

    characters = list(load_characters(file or CHARACTERS_FILE).values())
    for path in actors:
        characters.append(character_from_skeleton(load_motion(path).skeleton))
    return characters


def format_table(characters: list) -> str:
    """Rows = height, spine joints and segments (metres); columns = characters."""
    from vrfighter.motion.characters import SEGMENTS

    names = [c.name for c in characters]
    width = max([len(n) for n in names] + [7]) + 2
    lines = ["".ljust(16) + "".join(n.rjust(width) for n in names),
             "height_m".ljust(16) + "".join(f"{c.height_m:.3f}".rjust(width) for c in characters),
             "spine_joints".ljust(16) + "".join(str(c.spine_joints).rjust(width) for c in characters)]
    for key in SEGMENTS:
        lines.append(key.ljust(16) + "".join(f"{c.segments[key]:.3f}".rjust(width) for c in characters))
    lines.append("")
    lines += [f"{c.name}: {c.description}" for c in characters if c.description]
    return "\n".join(lines)


def run_characters(args) -> int:
    """``vrfighter characters``: exit 0, or 2 when the library (or an actor file) is unusable."""
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import CharacterError
    from vrfighter.motion.errors import BodyMapError, MotionFormatError

    try:
        characters = collect(args.file, args.actor)
    except (CharacterError, MotionFormatError, BodyMapError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        json.dump([c.as_dict() for c in characters], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"characters of {args.file or CHARACTERS_FILE} (lengths in metres; height = "
              "ankle_height + shank + thigh + hip_drop + spine + neck + head)")
        print(format_table(characters))
    return 0

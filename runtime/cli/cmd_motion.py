"""`vrfighter motion info|export|retarget|strike`: look inside a motion-capture file, export joint
positions, replay a take on a character, or retrieve and adapt one strike (``strike`` is
:mod:`vrfighter.runtime.cli.cmd_strike`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(sub, members=()) -> None:
    """Add ``motion info``, ``motion export`` and ``motion retarget`` to the subcommand parser
    ``sub``, then call each of ``members`` (``register(motion_subparsers)`` of another module, e.g.
    ``motion strike``) on the group's sub-parsers."""
    parser = sub.add_parser("motion", help="inspect or export a BVH / ASF-AMC file")
    msub = parser.add_subparsers(dest="motion_command", metavar="ACTION")
    msub.required = True

    info = msub.add_parser("info", help="format, frames, units, morphology and body map of a file")
    _common(info)
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=run_info)

    export = msub.add_parser("export", help="world positions of every joint on every frame as CSV")
    _common(export)
    export.add_argument("--csv", required=True, metavar="OUT", help="output CSV file ('-' for stdout)")
    export.add_argument("--units", choices=("native", "m"), default="m",
                        help="length unit of the positions (default: metres)")
    export.set_defaults(func=run_export)

    retarget = msub.add_parser("retarget", help="replay a take on a character of the library, feet corrected")
    _common(retarget)
    retarget.add_argument("--character", required=True, metavar="NAME",
                          help="a character of the library (see `vrfighter characters`), or a motion file "
                               "whose skeleton is used as the character")
    retarget.add_argument("--characters-file", metavar="TOML", help="character library (default: the shipped one)")
    retarget.add_argument("--out", required=True, metavar="OUT.bvh", help="BVH file to write (metres)")
    retarget.add_argument("--no-feet", action="store_true", help="skip the feet correction")
    retarget.add_argument("--json", action="store_true", help="print the result summary as JSON")
    retarget.set_defaults(func=run_retarget)

    for add in members:
        add(msub)


def _common(parser) -> None:
    from . import args as A  # stdlib only (the parser must stay light)
    parser.add_argument("file", metavar="FILE", help="a .bvh, .amc or .asf file")
    parser.add_argument("--asf", metavar="SKELETON.asf", help="ASF skeleton of an AMC file "
                        "(default: the .asf beside it whose name prefixes the AMC's)")
    parser.add_argument("--scale", type=A.positive, metavar="M_PER_UNIT",
                        help="metres per file unit, overriding the file or the size-based guess")
    parser.add_argument("--body-map", metavar="TOML", help="TOML file overriding canonical body points")


def _load(args):
    from vrfighter.motion.io import load_motion

    return load_motion(args.file, asf=args.asf, scale_to_m=args.scale)


def describe(motion, path: str, body_map_override: str | None = None) -> dict:
    """Everything ``motion info`` reports, as a JSON-ready dict (lengths in metres)."""
    from vrfighter.motion.bodymap import find_body_map, load_body_map_override
    from vrfighter.motion.errors import BodyMapError
    from vrfighter.motion.io import motion_format
    from vrfighter.motion.morphology import measure

    skeleton = motion.skeleton
    result = {
        "file": path,
        "format": motion_format(path),
        "frames": motion.n_frames,
        "fps": float(motion.fps),
        "duration_s": float(motion.duration),
        "joints": len(skeleton.channel_joints),
        "joints_with_end_sites": skeleton.n_joints,
        "channels": skeleton.n_channels,
        "units": skeleton.units,
        "scale_to_m": float(skeleton.scale_to_m),
        "morphology": None,
        "height_m": None,
        "chain_lengths_m": None,
        "body_map": None,
        "notes": list(motion.notes),
    }
    # a --body-map the user gave that cannot be read or used is an error (BodyMapError), not a note
    override = load_body_map_override(body_map_override) if body_map_override else None
    try:
        body_map = find_body_map(skeleton, override=override)
    except BodyMapError as err:
        if override is not None:
            raise BodyMapError(f"--body-map {body_map_override}: {err}", getattr(err, "missing", ())) from None
        result["body_map_error"] = str(err)
        result["body_map_missing"] = list(err.missing)
        return result
    morphology = measure(skeleton, body_map)
    result["body_map"] = body_map.as_dict()
    result["morphology"] = morphology.as_dict()
    result["height_m"] = float(morphology.height_m)
    result["chain_lengths_m"] = {k: float(v) for k, v in morphology.chain_lengths.items()}
    return result


def _print_info(info: dict, out) -> None:
    print(f"file:       {info['file']}", file=out)
    print(f"format:     {info['format']}", file=out)
    print(f"frames:     {info['frames']} at {info['fps']:.6g} fps ({info['duration_s']:.2f} s)", file=out)
    print(f"joints:     {info['joints']} with channels ({info['joints_with_end_sites']} with end sites), "
          f"{info['channels']} channels", file=out)
    print(f"units:      {info['units']}, x {info['scale_to_m']:.6g} to metres", file=out)
    for note in info["notes"]:
        print(f"note:       {note}", file=out)
    if info["body_map"] is None:
        print(f"body map:   not found: {info.get('body_map_error')}", file=out)
        return
    print(f"height:     {info['height_m']:.3f} m (estimated standing height)", file=out)
    print("morphology (m):", file=out)
    for name, value in info["morphology"].items():
        print(f"  {name:<22} {value:.4f}", file=out)
    print("chain lengths from the pelvis (m):", file=out)
    for name, value in info["chain_lengths_m"].items():
        print(f"  {name:<22} {value:.4f}", file=out)
    print("body map:", file=out)
    for point, joint in info["body_map"].items():
        print(f"  {point:<22} {joint}", file=out)


def run_info(args) -> int:
    """``vrfighter motion info``: exit 0, or 2 when the file cannot be read."""
    from vrfighter.motion.errors import BodyMapError, MotionFormatError

    try:
        motion = _load(args)
        info = describe(motion, args.file, args.body_map)
    except (MotionFormatError, BodyMapError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _print_info(info, sys.stdout)
    return 0


def export_csv(motion, out, units: str = "m") -> None:
    """Write ``frame,time,<joint>_x,<joint>_y,<joint>_z,...`` rows of world positions to ``out``.

    Joint names are as written in the file (End Sites as ``<parent>_end``); positions in metres
    (``units="m"``) or the file's native unit (``"native"``); time in seconds from frame 0.
    """
    import csv

    import numpy as np

    from vrfighter.motion.fk import forward_kinematics

    positions, _ = forward_kinematics(motion, metres=(units == "m"))
    names = motion.skeleton.names
    header = ["frame", "time"] + [f"{n}_{axis}" for n in names for axis in "xyz"]
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    table = np.column_stack([np.arange(motion.n_frames), motion.times(),
                             positions.reshape(motion.n_frames, -1)])
    fmt = ["%d"] + ["%.6f"] * (table.shape[1] - 1)
    np.savetxt(out, table, fmt=fmt, delimiter=",")


def character_skeleton(name: str, library: str | None = None):
    """The skeleton of a library character, or of an actor given as a motion file (canonical
    topology with that actor's segment lengths). Raises CharacterError / MotionFormatError."""
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import build_skeleton, character_from_skeleton, find_character, load_characters
    from vrfighter.motion.io import load_motion

    if Path(name).suffix.lower() in (".bvh", ".amc", ".asf") and Path(name).exists():
        actor = load_motion(name)
        return build_skeleton(character_from_skeleton(actor.skeleton, name=Path(name).stem))
    return build_skeleton(find_character(load_characters(library or CHARACTERS_FILE), name))


def run_retarget(args) -> int:
    """``vrfighter motion retarget``: exit 0, or 2 for unreadable input or an unknown character."""
    from vrfighter.motion.bvh import write_bvh
    from vrfighter.motion.characters import CharacterError
    from vrfighter.motion.errors import BodyMapError, MotionFormatError
    from vrfighter.motion.mirep import layout_of
    from vrfighter.motion.retarget import retarget

    try:
        motion = _load(args)
        skeleton = character_skeleton(args.character, args.characters_file)
        result = retarget(motion, layout_of(skeleton), feet=not args.no_feet)
        write_bvh(args.out, result.to_motion(source=args.file))
    except (MotionFormatError, BodyMapError, CharacterError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    report = result.report
    summary = {"file": args.file, "character": args.character, "out": args.out, "frames": motion.n_frames,
               "contacts": report.contacts, "max_slide_m": report.max_slide,
               "min_foot_height_m": report.min_height, "pelvis_drop_max_m": report.pelvis_drop_max}
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"wrote {args.out}: {motion.n_frames} frames on {args.character}; {report.contacts} foot contacts, "
              f"max slide {report.max_slide * 100:.2f} cm, lowest foot point {report.min_height * 1000:.1f} mm")
    return 0


def run_export(args) -> int:
    """``vrfighter motion export``: exit 0, or 2 when the file cannot be read or written."""
    import io

    from vrfighter.motion.errors import MotionFormatError

    try:
        motion = _load(args)
    except (MotionFormatError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.csv == "-":
        export_csv(motion, sys.stdout, args.units)
        return 0
    target = Path(args.csv)
    try:
        from vrfighter.geom.atomic import write_atomic

        buffer = io.StringIO()
        export_csv(motion, buffer, args.units)
        write_atomic(target, lambda fh: fh.write(buffer.getvalue()))
    except OSError as err:
        print(f"error: cannot write {target}: {err.strerror or err}", file=sys.stderr)
        return 2
    print(f"wrote {motion.n_frames} frames x {motion.skeleton.n_joints} joints to {target} "
          f"({'metres' if args.units == 'm' else motion.skeleton.units})", file=sys.stderr)
    return 0

"""`vrfighter strikes FILE`: the strikes found in one take, with times; optionally written out as
a starting annotation sidecar.

``vrfighter strikes FILE [--json] [--write-sidecar PATH | --write-sidecar-to DIR]
[--annotations DIR] [--no-sidecar] [--asf SKELETON.asf] [--scale M_PER_UNIT]``

- the take's name (``take`` of every strike) is FILE's path relative to the data directory
  (``--data``, ``$VRFIGHTER_DATA``, ``../shared/mocap``; see :mod:`vrfighter.runtime.data.datadir`) when FILE is
  inside it, else FILE's name;
- the take's sidecar, if any, is applied (:func:`vrfighter.motion.annotations.annotated_strikes`: first
  ``--annotations DIR``, then ``FILE.strikes.toml`` beside the take); ``--no-sidecar`` shows the
  automatic detection alone;
- ``--write-sidecar PATH`` writes what is shown as a sidecar (``mode = "replace"``) to PATH;
  ``--write-sidecar-to DIR`` writes it where :func:`vrfighter.motion.annotations.sidecar_path` puts it in
  the annotation directory DIR (``DIR/<take>.strikes.toml``), the file the next run picks up with
  ``--annotations DIR``.

Exit codes: 0 success; 2 unreadable take, bad sidecar, unusable ``--data`` or an unwritable
sidecar path (the message names the file and field).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(sub) -> None:
    """Add ``strikes`` to the top-level subcommand parser ``sub``."""
    from . import args as A  # stdlib only (the parser must stay light)
    parser = sub.add_parser(
        "strikes", help="detect the punches and kicks of a take (and write an annotation sidecar)",
        description="Detect the punches and kicks of one take and print them with their hit times; "
                    "apply the take's annotation sidecar if there is one; optionally write the "
                    "result as a starting sidecar for a person to correct.")
    parser.add_argument("file", metavar="FILE", help="a .bvh or .amc take")
    parser.add_argument("--asf", metavar="SKELETON.asf", help="ASF skeleton of an AMC file "
                        "(default: the .asf beside it whose name prefixes the AMC's)")
    parser.add_argument("--scale", type=A.positive, metavar="M_PER_UNIT",
                        help="metres per file unit, overriding the file or the size-based guess")
    parser.add_argument("--annotations", metavar="DIR",
                        help="annotation directory mirroring the data directory (its sidecar wins "
                             "over one beside the take)")
    parser.add_argument("--no-sidecar", action="store_true",
                        help="ignore any sidecar: show the automatic detection alone")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--write-sidecar", metavar="PATH", help="write the strikes shown as a sidecar to PATH")
    out.add_argument("--write-sidecar-to", metavar="DIR",
                     help="write the strikes shown as a sidecar into annotation directory DIR "
                          "(DIR/<take>.strikes.toml)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_strikes)


def take_name(path: str | Path, data_dir: Path | None) -> str:
    """``path`` relative to ``data_dir`` with forward slashes when inside it, else its file name."""
    path = Path(path).resolve()
    if data_dir is not None:
        try:
            return path.relative_to(Path(data_dir).resolve()).as_posix()
        except ValueError:
            pass
    return path.name


def _data_dir(args) -> Path | None:
    from vrfighter.runtime.data import datadir

    resolved = datadir.resolve_data_dir(getattr(args, "data", None))
    return resolved.path if resolved.exists else None


def _error(message: str) -> int:
    print(f"vrfighter strikes: error: {message}", file=sys.stderr)
    return 2


def run_strikes(args) -> int:
    """``vrfighter strikes``: exit 0, or 2 (see the module docstring)."""
    from vrfighter.motion.annotations import (AnnotationError, annotated_strikes, find_sidecar, sidecar_path,
                                              write_sidecar)
    from vrfighter.motion.errors import BodyMapError, MotionFormatError
    from vrfighter.motion.fk import forward_kinematics
    from vrfighter.motion.io import load_motion
    from vrfighter.motion.segmentation import SEGMENTATION_VERSION, detect_strikes
    from vrfighter.runtime.data import datadir

    try:
        data = _data_dir(args)
    except datadir.DataDirError as exc:
        return _error(str(exc))
    try:
        motion = load_motion(args.file, asf=args.asf, scale_to_m=args.scale)
    except (MotionFormatError, OSError) as exc:
        return _error(str(exc))
    take = take_name(args.file, data)
    sidecar = None if args.no_sidecar else find_sidecar(take, take_path=args.file,
                                                        annotation_dir=args.annotations)
    try:
        positions, rotations = forward_kinematics(motion)
        if sidecar is None:
            strikes = detect_strikes(motion, take, positions=positions, rotations=rotations)
        else:
            strikes = annotated_strikes(motion, take, take_path=args.file, annotation_dir=args.annotations,
                                        positions=positions, rotations=rotations)
    except AnnotationError as exc:
        return _error(str(exc))
    except BodyMapError as exc:
        return _error(f"{args.file}: {exc}")

    written = None
    target = args.write_sidecar
    if args.write_sidecar_to:
        target = sidecar_path(take, annotation_dir=args.write_sidecar_to)
    if target:
        try:
            written = write_sidecar(target, strikes, motion.fps, take=take)
        except OSError as exc:
            return _error(f"cannot write sidecar {target}: {exc.strerror or exc}")

    fps = float(motion.fps)
    result = {
        "file": str(args.file),
        "take": take,
        "frames": motion.n_frames,
        "fps": fps,
        "duration_s": motion.n_frames / fps,
        "segmentation_version": SEGMENTATION_VERSION,
        "sidecar": None if sidecar is None else str(sidecar),
        "written_sidecar": None if written is None else str(written),
        "strikes": [{"kind": s.kind, "hit_frame": s.hit_frame, "hit_time": s.hit_frame / fps,
                     "start": s.start, "stop": s.stop, "start_time": s.start / fps,
                     "stop_time": s.stop / fps, "source": s.source, "score": s.score} for s in strikes],
    }
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"take:    {take} ({motion.n_frames} frames at {fps:g} fps, {motion.n_frames / fps:.2f} s)")
    print(f"sidecar: {sidecar if sidecar is not None else 'none (automatic detection)'}")
    if not strikes:
        print("no strikes found")
    else:
        print(f"{'kind':<12} {'hit s':>7} {'start s':>8} {'stop s':>7} {'hit fr':>7}  source      score")
        for s in strikes:
            print(f"{s.kind:<12} {s.hit_frame / fps:7.3f} {s.start / fps:8.3f} {s.stop / fps:7.3f} "
                  f"{s.hit_frame:7d}  {s.source:<10} {s.score:5.2f}")
    counts = {k: sum(s.kind == k for s in strikes) for k in ("left_punch", "right_punch", "left_kick", "right_kick")}
    print("total:   " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items()))
    if written is not None:
        print(f"wrote sidecar {written}")
    return 0

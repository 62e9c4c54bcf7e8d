"""Fuzz campaign of the file readers: BVH, ASF, AMC and the TOML readers (strike sidecars, body
maps, the character library).

Each case starts from a seed (small generated files and, when the data is there, the heads of real
CMU files), applies a few mutations (truncation, byte flips, inserted or repeated pieces, huge or
tiny header values, deep nesting, non-UTF-8 bytes) and reads the result. A case fails when the
reader raises anything but its documented error type, or when its peak memory (``tracemalloc``)
exceeds :func:`vrfighter.motion.limits.memory_bound` of the input's size.

:func:`run_campaign` is the long campaign (``vrfighter bench --fuzz``); the CI test
(``tests/test_fuzz_readers.py``) drives the same seeds, mutations and checks through hypothesis
with a small budget.
"""

from __future__ import annotations

import os
import random
import re
import tempfile
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from vrfighter.motion import asf_amc, bvh
from vrfighter.motion.annotations import AnnotationError, format_sidecar, read_sidecar
from vrfighter.motion.bodymap import BodyMapOverrideError, load_body_map_override
from vrfighter.motion.characters import CharacterError, load_characters
from vrfighter.motion.errors import MotionFormatError
from vrfighter.motion.limits import memory_bound
from vrfighter.motion.strikes import Strike

from .harness import Figure

# ----------------------------------------------------------------------------- seeds


def small_bvh(n_frames: int = 4) -> bytes:
    """A three-joint BVH (root with six channels, a ZXY joint, an End Site), ``n_frames`` rows."""
    rows = "".join(f"{i} 90 {-i} 10 20 30 {i * 5} -15 45.5\n" for i in range(n_frames))
    return (f"HIERARCHY\nROOT Hips\n{{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition "
            f"Zrotation Xrotation Yrotation\n\tJOINT Spine\n\t{{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 "
            f"Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET 0 5 0\n\t\t}}\n\t}}\n}}\n"
            f"MOTION\nFrames: {n_frames}\nFrame Time: 0.0083333\n{rows}").encode()


SMALL_ASF = b""":version 1.10
:name fuzz
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
  three bones
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name hip
     direction 0 1 0
     length 2
     axis 0 0 30 XYZ
     dof rx ry rz
     limits (-180.0 180.0)
            (-180.0 180.0)
            (-180.0 180.0)
  end
  begin
     id 2
     name knee
     direction 1 0 0
     length 3
     axis 10 20 30 XYZ
     dof rx rz
  end
:hierarchy
  begin
    root hip
    hip knee
  end
"""


def small_amc(n_frames: int = 4) -> bytes:
    """Frames of :data:`SMALL_ASF`'s bones (degrees), numbered from 1."""
    frames = "".join(f"{i}\nroot 1 2 3 10 {i} 30\nhip 5 -10 {i}\nknee 30 -{i}\n" for i in range(1, n_frames + 1))
    return (":FULLY-SPECIFIED\n:DEGREES\n" + frames).encode()


def small_sidecar() -> bytes:
    """A replace-mode sidecar of two strikes for take ``fuzz.bvh`` at 120 fps."""
    strikes = [Strike("fuzz.bvh", "right_kick", 100, 150, 200), Strike("fuzz.bvh", "left_punch", 300, 340, 400)]
    return format_sidecar(strikes, 120.0, take="fuzz.bvh").encode()


SMALL_BODY_MAP = b'[body_map]\nleft_wrist = "LeftHand"\nright_wrist = "RightHand"\nhead = "Head"\n'


def _characters_seed() -> bytes:
    shipped = Path(__file__).resolve().parents[1] / "calibration" / "characters.toml"
    try:
        return shipped.read_bytes()
    except OSError:
        return b'[characters.man]\ncolour = [0.2, 0.4, 0.8]\nheight_m = 1.75\n'


def real_seeds(data_dir: Path | None) -> dict[str, list[bytes]]:
    """Heads of real files (BVH header plus a few rows, an ASF, a few AMC frames), when present."""
    out: dict[str, list[bytes]] = {"bvh": [], "asf": [], "amc": []}
    if data_dir is None:
        return out
    take = data_dir / "cmu-mocap" / "bvh" / "135_08.bvh"
    if take.is_file():
        text = take.read_bytes()
        at = text.find(b"Frame Time")
        cut = at
        for _ in range(4):  # the Frame Time line and three rows
            cut = text.find(b"\n", cut + 1)
        out["bvh"].append(text[:cut + 1] if at >= 0 and cut > 0 else text[:20000])
    asf, amc = data_dir / "cmu-mocap" / "asf_amc" / "135.asf", data_dir / "cmu-mocap" / "asf_amc" / "135_08.amc"
    if asf.is_file() and amc.is_file():
        out["asf"].append(asf.read_bytes())
        lines = amc.read_bytes().split(b"\n")
        out["amc"].append(b"\n".join(lines[:3 + 4 * 30]) + b"\n")
    return out


# ----------------------------------------------------------------------------- mutations

PIECES = (b"1e400", b"-1e400", b"1e-310", b"5e-324", b"-1", b"0", b"nan", b"inf", b"99999999999999999999",
          b"\xff\xfe", b"\x00", b"\xc3\x28", b"\r", b"\n", b"{", b"}", b"[", b"]", b"=", b'"', b"#", b":",
          b"JOINT j\n{\nOFFSET 0 0 0\n", b"End Site", b"CHANNELS 6", b"Frames: ", b"Frame Time: ",
          b"begin", b"end", b"root", b"dof rx ry rz", b"length 5e-324", b"[[strike]]", b"a = [[[[[[[[",
          b"\t", b" ", b"1", b"12345678")
"""Pieces a mutation inserts or writes over: huge and tiny numbers, broken UTF-8, the readers'
keywords and brackets."""

MUTATIONS = ("truncate", "flip", "insert", "overwrite", "delete", "repeat", "nest", "number", "amplify")


def _nest(data: bytes, rng: random.Random) -> bytes:
    """Deep nesting where the format has it: BVH joints, TOML arrays, ASF hierarchy lines."""
    depth = rng.choice((10, 200, 600, 2000))
    at = rng.randrange(len(data) + 1)
    if b"HIERARCHY" in data:
        piece = b"JOINT j\n{\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\n" * depth + b"}\n" * depth
    elif b":hierarchy" in data:
        names = [f"b{i}".encode() for i in range(depth)]
        bones = b"".join(b"begin\nname " + n + b"\ndirection 0 1 0\nlength 1\ndof rx\nend\n" for n in names)
        links = b"root b0\n" + b"".join(names[i] + b" " + names[i + 1] + b"\n" for i in range(depth - 1))
        return data.replace(b":hierarchy", bones + b":hierarchy", 1).replace(b"begin\n", b"begin\n" + links, 1) \
            if rng.random() < 0.5 else data[:at] + bones + data[at:]
    else:
        piece = b"[" * depth + b"1" + b"]" * depth
    return data[:at] + piece + data[at:]


def _amplify(data: bytes, rng: random.Random) -> bytes:
    """A small file that declares a big motion: many channel-less BVH joints over many rows, or
    many AMC frames that carry no values (the memory bound's cases)."""
    k = rng.choice((100, 1000))
    brace = data.find(b"{")
    if b"MOTION" in data and brace >= 0:
        data = data[:brace + 1] + b"\nJOINT e\n{\nOFFSET 0 0 0\n}" * k + data[brace + 1:]
        last = data.rstrip().rsplit(b"\n", 1)[-1]
        return data + (last + b"\n") * rng.choice((10, 1000, 2000))
    numbers = re.findall(rb"(?m)^\s*(\d+)\s*$", data)
    first = int(numbers[-1]) + 1 if numbers and len(numbers[-1]) < 12 else 1
    return data.rstrip() + b"\n" + b"".join(b"%d\n" % i for i in range(first, first + 10 * k))


def mutate(data: bytes, rng: random.Random, n: int) -> bytes:
    """``data`` after ``n`` random mutations (see :data:`MUTATIONS`), drawn from ``rng``."""
    for _ in range(n):
        kind = rng.choice(MUTATIONS)
        at = rng.randrange(len(data) + 1)
        if kind == "truncate":
            data = data[:at]
        elif kind == "flip" and data:
            i = min(at, len(data) - 1)
            data = data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1:]
        elif kind == "insert":
            data = data[:at] + rng.choice(PIECES) + data[at:]
        elif kind == "overwrite":
            piece = rng.choice(PIECES)
            data = data[:at] + piece + data[at + len(piece):]
        elif kind == "delete":
            data = data[:at] + data[at + rng.randrange(1, 64):]
        elif kind == "repeat" and data:
            stop = min(len(data), at + rng.randrange(1, 200))
            data = data[:stop] + data[at:stop] * rng.choice((2, 10, 100)) + data[stop:]
        elif kind == "nest":
            data = _nest(data, rng)
        elif kind == "amplify":
            data = _amplify(data, rng)
        elif kind == "number":  # a header value made huge, tiny, negative or not a number
            for key in (b"Frames:", b"Frame Time:", b"length", b"fps =", b"height_m =", b"hit_frame ="):
                i = data.find(key)
                if i >= 0 and rng.random() < 0.5:
                    stop = data.find(b"\n", i)
                    stop = len(data) if stop < 0 else stop
                    data = data[:i + len(key)] + b" " + rng.choice(PIECES[:9]) + data[stop:]
                    break
    return data


# ----------------------------------------------------------------------------- targets


@dataclass(frozen=True)
class Target:
    """One reader under test: its seeds, how to read bytes, the only error type it may raise."""

    name: str
    seeds: tuple[bytes, ...]
    read: Callable[[bytes, Path], object]
    errors: tuple[type[BaseException], ...]


def _via_file(suffix: str, reader: Callable[[Path], object]) -> Callable[[bytes, Path], object]:
    def read(data: bytes, scratch: Path) -> object:
        path = scratch / f"fuzz{suffix}"
        path.write_bytes(data)
        return reader(path)
    return read


def targets(data_dir: Path | None = None) -> dict[str, Target]:
    """The readers fuzzed, by name: ``bvh``, ``asf``, ``amc``, ``sidecar``, ``body_map``, ``characters``."""
    real = real_seeds(data_dir)
    skeleton = asf_amc.parse_asf(SMALL_ASF, "fuzz.asf")
    real_skeleton = asf_amc.parse_asf(real["asf"][0], "135.asf") if real["asf"] else None
    amc_seeds = [(small_amc(), skeleton)] + [(s, real_skeleton) for s in real["amc"]]

    def read_amc(data: bytes, _scratch: Path) -> object:
        # the seed's skeleton: AMC seeds are tried on either, the bones of the other are unknown
        sk = real_skeleton if (real_skeleton is not None and b"lfemur" in data) else skeleton
        return asf_amc.parse_amc(data, sk, "fuzz.amc")

    return {
        "bvh": Target("bvh", (small_bvh(), *real["bvh"]),
                      lambda data, _s: bvh.parse_bvh(bvh.decode_text(data), "fuzz.bvh"), (MotionFormatError,)),
        "asf": Target("asf", (SMALL_ASF, *real["asf"]), lambda data, _s: asf_amc.parse_asf(data, "fuzz.asf"),
                      (MotionFormatError,)),
        "amc": Target("amc", tuple(s for s, _ in amc_seeds), read_amc, (MotionFormatError,)),
        "sidecar": Target("sidecar", (small_sidecar(),),
                          _via_file(".bvh.strikes.toml", lambda p: read_sidecar(p, "fuzz.bvh", 120.0, n_frames=1000)),
                          (AnnotationError,)),
        "body_map": Target("body_map", (SMALL_BODY_MAP,), _via_file(".toml", load_body_map_override),
                           (BodyMapOverrideError,)),
        "characters": Target("characters", (_characters_seed(),), _via_file(".toml", load_characters),
                             (CharacterError,)),
    }


def check_case(target: Target, data: bytes, scratch: Path) -> str | None:
    """Read ``data`` with ``target``; None when it behaves, else what went wrong (one line)."""
    tracemalloc.start()
    try:
        target.read(data, scratch)
        problem = None
    except target.errors:
        problem = None
    except Exception as err:  # noqa: BLE001 - finding these is the point
        problem = f"{type(err).__name__}: {str(err)[:200]}"
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    if problem is None and peak > memory_bound(len(data)):
        problem = f"peak memory {peak / 2**20:.1f} MB for {len(data)} bytes, over the bound"
    return problem


def run_campaign(seconds: float, *, seed: int = 0, data_dir: str | Path | None = None) -> dict:
    """Fuzz every reader for about ``seconds`` of wall time (round-robin over the targets).

    Returns ``{"cases", "seconds", "cases_per_s", "failures": [{"target", "problem", "input"}],
    "by_target": {name: cases}}``; ``input`` is the failing input's first 200 bytes (repr).
    Failures are deduplicated by target and problem (numbers stripped). ``data_dir`` (default
    ``$VRFIGHTER_DATA``) adds the heads of real CMU files to the generated seeds.
    """
    if data_dir is None and os.environ.get("VRFIGHTER_DATA"):
        data_dir = os.environ["VRFIGHTER_DATA"]
    return _campaign(seconds, seed, None if data_dir is None else Path(data_dir))


def _campaign(seconds: float, seed: int, data_dir: Path | None) -> dict:
    rng = random.Random(seed)
    all_targets = list(targets(data_dir).values())
    by_target = {t.name: 0 for t in all_targets}
    failures: dict[tuple[str, str], dict] = {}
    cases = 0
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vrfighter-fuzz-") as tmp:
        scratch = Path(tmp)
        while time.perf_counter() - start < seconds:
            target = all_targets[cases % len(all_targets)]
            data = mutate(rng.choice(target.seeds), rng, rng.randint(1, 4))
            problem = check_case(target, data, scratch)
            cases += 1
            by_target[target.name] += 1
            if problem is not None:
                kind = "memory" if problem.startswith("peak memory") else problem.split(":", 1)[0]
                key = (target.name, kind)  # the exception type, or the memory bound
                failures.setdefault(key, {"target": target.name, "problem": problem, "input": repr(data[:200])})
    elapsed = time.perf_counter() - start
    return {"cases": cases, "seconds": elapsed, "cases_per_s": cases / elapsed if elapsed else 0.0,
            "failures": list(failures.values()), "by_target": by_target}


def run(data_dir: Path | None = None, quick: bool = False) -> list[Figure]:
    """The campaign as benchmark figures: 10 s (quick) or 60 s."""
    result = run_campaign(10.0 if quick else 60.0, data_dir=data_dir)
    return [Figure("fuzz_cases", result["cases"], "cases", ", ".join(f"{k} {v}" for k, v in result["by_target"].items())),
            Figure("fuzz_cases_per_s", result["cases_per_s"], "cases/s", "all readers, tracemalloc on"),
            Figure("fuzz_failures", len(result["failures"]), "failures",
                   "; ".join(f"{f['target']}: {f['problem']}" for f in result["failures"][:5]))]

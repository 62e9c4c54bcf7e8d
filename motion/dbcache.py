"""The database cache: one ``.npz`` file, reused per take, verified before use.

:func:`open_database` is what a command calls: it reads the cache (if any), hands what it holds
to :func:`vrfighter.motion.database.build_database` as the previous build, and writes the cache back when
anything changed. So

- a **warm** start (nothing changed) loads the arrays and rebuilds no take (hashing the input
  files and making the actors' layouts is all the work);
- a **changed or added** take file, ASF or annotation sidecar rebuilds only the takes whose key
  changed (:func:`vrfighter.motion.database.take_key`: the input files' SHA-256, the code version, the
  per-take settings), plus the takes of an actor whose standing reference came from it, then
  re-clusters;
- other code (:data:`CACHE_FORMAT`, :func:`vrfighter.motion.database.code_version`) or other build settings
  make the stale entries rebuild;
- a **corrupt or truncated** cache (unreadable zip, a member whose CRC fails, a content digest
  that does not match, a missing or misshapen array) is never loaded half: :func:`read_cache`
  raises :class:`CacheError` before anything is built from it, and :func:`open_database` warns
  (:class:`CacheWarning`) and rebuilds from the data.

The file holds plain arrays only (``allow_pickle=False``): per-take fields ``take.<field>``
(skeleton, reference frame, strikes' frames, the clips' representation and trajectories, pose
rows; every take's array flattened and concatenated, its shape recorded in ``meta``), the
clustering as ``clustering.<field>``, and ``meta`` (JSON text: format, code version, settings, take
keys and strikes, skipped takes) and ``digest`` (SHA-256 over every other array's name, dtype,
shape and bytes). It is written to a temporary file beside the target and renamed over it, so a
crash while writing leaves the old cache whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
import zipfile
import zlib
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .clustering import DEFAULT_LINKS, POSE_POINTS, Clustering
from .atomic import write_atomic
from .database import (MI_FIELDS, POSE_RATE_HZ, Database, Previous, Progress, TakeData,
                       build_database)
from .model import Skeleton
from .segmentation import DetectorParams
from .strikes import KINDS, Strike

CACHE_FORMAT = 1
"""Version of the file layout; a cache of another version is rebuilt (without a warning)."""
CACHE_FILE_NAME = "database.npz"

_TAKE_NUMERIC = ("frame_offsets", "trajectory", "root_position", "root_yaw", "origin", "axes",
                 "pose_offsets", "pose_frame", "pose_points", "pose_features")
_TAKE_ARRAYS = ("skel_names", "skel_parents", "skel_offsets", "skel_channels", "skel_end_site",
                "ref_positions", "ref_rotations", "strike_frames") + _TAKE_NUMERIC + \
    tuple(f"mi_{k}" for k in MI_FIELDS)
_CLUSTER_ARRAYS = ("centroids", "labels", "order", "offsets", "links", "link_distances")


class CacheError(Exception):
    """A cache file that cannot be used (unreadable, truncated, corrupt, other format)."""


class CacheWarning(UserWarning):
    """A cache was found unusable and is being rebuilt."""


# ----------------------------------------------------------------------------- writing

def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _detector_dict(params: DetectorParams | None) -> dict | None:
    return None if params is None else asdict(params)


def _take_fields(t: TakeData) -> dict[str, np.ndarray]:
    """The per-take arrays under their cache names."""
    sk = t.skeleton
    n = sk.n_joints
    ref = t.reference if t.reference is not None else (np.zeros((0, 3)), np.zeros((0, 3, 3)))
    out = {
        "skel_names": np.array(sk.names, dtype=str),
        "skel_parents": np.asarray(sk.parents, dtype=np.int64),
        "skel_offsets": np.asarray(sk.offsets, dtype=np.float64).reshape(n, 3),
        "skel_channels": np.array([" ".join(ch) for ch in sk.channels], dtype=str),
        "skel_end_site": np.asarray(sk.end_site, dtype=bool),
        "ref_positions": np.asarray(ref[0], dtype=np.float64),
        "ref_rotations": np.asarray(ref[1], dtype=np.float64),
        "strike_frames": np.array([[s.start, s.hit_frame, s.stop] for s in t.strikes],
                                  dtype=np.int64).reshape(-1, 3),
    }
    for k in MI_FIELDS:
        out[f"mi_{k}"] = np.asarray(t.mi[k], dtype=np.float64)
    for k in _TAKE_NUMERIC:
        out[k] = np.asarray(getattr(t, k))
    return out


def cache_arrays(db: Database) -> dict[str, np.ndarray]:
    """Everything :func:`save_cache` writes, as named arrays (``meta`` and ``digest`` included).

    Each per-take field is stored once for all takes, ``take.<field>``: the takes' arrays
    flattened and concatenated; each take's shapes are in ``meta`` (few zip members load fast).
    """
    per_field: dict[str, list[np.ndarray]] = {k: [] for k in _TAKE_ARRAYS}
    takes_meta = []
    for t in db.take_data:
        fields = _take_fields(t)
        for k in _TAKE_ARRAYS:
            per_field[k].append(fields[k])
        sk = t.skeleton
        takes_meta.append({
            "rel": t.rel, "key": t.key, "fps": t.fps, "n_frames": t.n_frames,
            "reference_key": t.reference_key, "floor": t.floor, "has_reference": t.reference is not None,
            "skeleton": {"units": sk.units, "scale_to_m": sk.scale_to_m, "name": sk.name},
            "strikes": [[s.kind, s.source, s.score] for s in t.strikes],
            "shapes": {k: list(fields[k].shape) for k in _TAKE_ARRAYS},
        })
    arrays: dict[str, np.ndarray] = {}
    for k, parts in per_field.items():
        flat = [a.ravel() for a in parts]
        arrays[f"take.{k}"] = np.concatenate(flat) if flat else np.zeros(0)
    c = db.base_clustering if db.base_clustering is not None else db.clustering  # the captured rows (mirrors are derived)
    for k in _CLUSTER_ARRAYS:
        arrays[f"clustering.{k}"] = np.asarray(getattr(c, k))
    config = db.config
    meta = {
        "format": CACHE_FORMAT,
        "code": db.code,
        "data_dir": db.data_dir,
        "written": time.time(),
        "build_seconds": db.build_seconds,
        "config": {"pose_rate": config.pose_rate, "detector": _detector_dict(config.detector),
                   "annotation_dir": config.annotation_dir, "k": config.k, "n_links": config.n_links,
                   "seed": config.seed},
        "takes": takes_meta,
        "skipped": [[rel, db.take_keys.get(rel, ""), reason] for rel, reason in db.skipped],
        "clustering": {"key": db.clustering_key, "iterations": c.iterations, "converged": c.converged,
                       "inertia": c.inertia, "seed": c.seed},
    }
    arrays["meta"] = np.array(json.dumps(meta))
    arrays["digest"] = np.array(_digest(arrays))
    return arrays


def save_cache(db: Database, path: str | os.PathLike) -> Path:
    """Write ``db`` to ``path`` (folders created; atomic: temporary file, then rename).
    ValueError for a :meth:`~vrfighter.motion.database.Database.select` subset (its takes and clips differ)."""
    if db.subset:
        raise ValueError("a subset of a database (Database.select) cannot be saved as its cache")
    arrays = cache_arrays(db)
    return write_atomic(path, lambda fh: np.savez(fh, **arrays), binary=True)


# ----------------------------------------------------------------------------- reading

def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in z.files}
    except FileNotFoundError:
        raise
    except NotADirectoryError as err:  # a file where a folder of the path should be: no cache there
        raise FileNotFoundError(str(err)) from err
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, KeyError) as err:
        raise CacheError(f"{path}: unreadable cache ({type(err).__name__}: {err})") from err


def _check(condition: bool, path: Path, what: str) -> None:
    if not condition:
        raise CacheError(f"{path}: inconsistent cache: {what}")


def _split_takes(arrays: dict[str, np.ndarray], takes_meta: list[dict], path: Path
                 ) -> list[dict[str, np.ndarray]]:
    """Undo :func:`cache_arrays`' concatenation: per take, field -> array of its recorded shape."""
    out: list[dict[str, np.ndarray]] = [{} for _ in takes_meta]
    for k in _TAKE_ARRAYS:
        _check(f"take.{k}" in arrays, path, f"missing take.{k}")
        flat = arrays[f"take.{k}"]
        _check(flat.ndim == 1, path, f"take.{k} is not flat")
        at = 0
        for i, tm in enumerate(takes_meta):
            shape = tuple(int(v) for v in tm["shapes"][k])
            size = int(np.prod(shape)) if shape else 1
            _check(at + size <= len(flat), path, f"take.{k} too short")
            out[i][k] = flat[at:at + size].reshape(shape)
            at += size
        _check(at == len(flat), path, f"take.{k} has {len(flat) - at} values too many")
    return out


def _take_from_arrays(fields: dict[str, np.ndarray], tm: dict, path: Path) -> TakeData:
    p = f"{tm['rel']}: "
    sm = tm["skeleton"]
    channels = tuple(tuple(c.split()) for c in fields["skel_channels"].tolist())
    skeleton = Skeleton(tuple(fields["skel_names"].tolist()), fields["skel_parents"],
                        fields["skel_offsets"], channels,
                        tuple(bool(b) for b in fields["skel_end_site"]),
                        units=str(sm["units"]), scale_to_m=float(sm["scale_to_m"]), name=str(sm["name"]))
    reference = None
    if tm["has_reference"]:
        reference = (fields["ref_positions"], fields["ref_rotations"])
        _check(reference[0].shape == (skeleton.n_joints, 3)
               and reference[1].shape == (skeleton.n_joints, 3, 3), path, f"{p}reference shape")
    frames = fields["strike_frames"]
    meta_strikes = tm["strikes"]
    _check(frames.ndim == 2 and frames.shape == (len(meta_strikes), 3), path, f"{p}strike_frames shape")
    strikes = []
    for (kind, source, score), (start, hit, stop) in zip(meta_strikes, frames.tolist()):
        _check(kind in KINDS, path, f"{p}strike kind {kind!r}")
        strikes.append(Strike(tm["rel"], kind, int(start), int(hit), int(stop), str(source), float(score)))
    t = TakeData(tm["rel"], tm["key"], float(tm["fps"]), int(tm["n_frames"]), skeleton, reference,
                 tm["reference_key"], float(tm["floor"]), strikes)
    t.mi = {k: fields[f"mi_{k}"] for k in MI_FIELDS}
    for k in _TAKE_NUMERIC:
        setattr(t, k, fields[k])
    n, fo, po = len(strikes), t.frame_offsets, t.pose_offsets
    _check(fo.shape == (n + 1,) and po.shape == (n + 1,), path, f"{p}offsets shape")
    total, poses = int(fo[-1]), int(po[-1])
    _check(np.all(np.diff(fo) >= 0) and np.all(np.diff(po) >= 0) and fo[0] == 0 and po[0] == 0,
           path, f"{p}offsets order")
    _check(all(np.diff(fo).tolist()[c] == s.stop - s.start for c, s in enumerate(strikes)), path,
           f"{p}clip lengths")
    for k in MI_FIELDS:
        _check(t.mi[k].shape[:1] == (total,), path, f"{p}mi_{k} length")
    _check(t.trajectory.shape == (total, 3) and t.root_position.shape == (total, 3)
           and t.root_yaw.shape == (total,), path, f"{p}trajectory shape")
    _check(t.origin.shape == (n, 3) and t.axes.shape == (n, 3, 3), path, f"{p}root frames shape")
    _check(t.pose_frame.shape == (poses,) and t.pose_points.shape == (poses, len(POSE_POINTS), 3)
           and t.pose_features.shape == (poses, 3 * len(POSE_POINTS)), path, f"{p}pose rows shape")
    return t


def read_cache(path: str | os.PathLike) -> tuple[Previous, dict]:
    """Read and verify a cache file: ``(previous build, meta)``.

    Raises FileNotFoundError when there is no file and :class:`CacheError` when it is unusable
    (nothing of it is returned then).
    """
    path = Path(path)
    arrays = _read_arrays(path)
    _check("meta" in arrays and "digest" in arrays, path, "no meta/digest")
    stored = str(arrays.pop("digest"))
    if _digest(arrays) != stored:
        raise CacheError(f"{path}: corrupt cache (content digest does not match)")
    try:
        meta = json.loads(str(arrays["meta"]))
    except ValueError as err:
        raise CacheError(f"{path}: corrupt cache meta ({err})") from err
    if meta.get("format") != CACHE_FORMAT:
        raise CacheError(f"{path}: cache format {meta.get('format')!r}, this version reads {CACHE_FORMAT}")
    try:
        takes = {}
        for fields, tm in zip(_split_takes(arrays, meta["takes"], path), meta["takes"]):
            t = _take_from_arrays(fields, tm, path)
            takes[t.rel] = t
        for k in _CLUSTER_ARRAYS:
            _check(f"clustering.{k}" in arrays, path, f"missing clustering.{k}")
        cm = meta["clustering"]
        c = Clustering(*(arrays[f"clustering.{k}"] for k in _CLUSTER_ARRAYS), int(cm["iterations"]),
                       bool(cm["converged"]), float(cm["inertia"]), int(cm["seed"]))
        n_poses = sum(int(t.pose_offsets[-1]) for t in takes.values())
        kk = len(c.centroids)
        _check(c.labels.shape == (n_poses,) and c.order.shape == (n_poses,) and c.offsets.shape == (kk + 1,)
               and c.links.shape[:1] == (n_poses,) and c.link_distances.shape == c.links.shape
               and c.centroids.shape[1:] == (3 * len(POSE_POINTS),), path, "clustering shapes")
        _check(n_poses == 0 or (int(c.labels.min()) >= 0 and int(c.labels.max()) < kk), path, "cluster labels")
        skipped = {rel: (key, reason) for rel, key, reason in meta.get("skipped", [])}
    except CacheError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise CacheError(f"{path}: inconsistent cache ({type(err).__name__}: {err})") from err
    previous = Previous(takes, skipped, c, str(cm["key"]), float(meta.get("build_seconds", 0.0)))
    return previous, meta


# ----------------------------------------------------------------------------- load or build

def open_database(data_dir: str | os.PathLike, cache_path: str | os.PathLike | None, *,
                  annotation_dir: str | os.PathLike | None = None, progress: Progress | None = None,
                  rebuild: bool = False, k: int | None = None, n_links: int = DEFAULT_LINKS,
                  seed: int = 0, pose_rate: float = POSE_RATE_HZ, detector: DetectorParams | None = None,
                  takes=None, write_errors: str = "raise") -> Database:
    """The database of ``data_dir``, through the cache at ``cache_path`` (None: no cache).

    Reuses what the cache holds (see the module docstring), rebuilds what changed, writes the
    cache back when anything was rebuilt. ``rebuild=True`` ignores the cache (a cold build). An
    unusable cache gives a :class:`CacheWarning` and a full rebuild. The returned database's
    ``cache`` is the path and ``cache_status`` one of ``"loaded"`` (nothing rebuilt), ``"updated"``
    (some takes rebuilt), ``"built"`` (no usable cache), ``"not cached"`` (no cache path, or it
    could not be written and ``write_errors="warn"``).
    Raises :class:`~vrfighter.motion.database.DatabaseError` (bad sidecar, no clips) and, with
    ``write_errors="raise"``, OSError when the cache cannot be written (with ``"warn"``: a
    :class:`CacheWarning` and the database is still returned).
    """
    if write_errors not in ("raise", "warn"):
        raise ValueError(f"write_errors must be 'raise' or 'warn', got {write_errors!r}")
    previous = None
    status = "built"
    if cache_path is not None and not rebuild:
        try:
            previous, _ = read_cache(cache_path)
        except FileNotFoundError:
            previous = None
        except CacheError as err:
            warnings.warn(CacheWarning(f"{err}; rebuilding the database"), stacklevel=2)
            previous = None
    db = build_database(data_dir, annotation_dir=annotation_dir, previous=previous, progress=progress,
                        k=k, n_links=n_links, seed=seed, pose_rate=pose_rate, detector=detector, takes=takes)
    if cache_path is None:
        db.cache_status = "not cached"
        return db
    unchanged = (previous is not None and db.rebuilt_takes == 0 and not db.reclustered
                 and set(previous.takes) == {t.rel for t in db.take_data}
                 and set(previous.skipped) == {rel for rel, _ in db.skipped})
    if previous is not None:
        status = "loaded" if unchanged else "updated"
    if not unchanged:
        try:
            save_cache(db, cache_path)
        except OSError as err:
            if write_errors == "raise":
                raise
            warnings.warn(CacheWarning(f"{cache_path}: cannot write the cache ({err}); the database "
                                       "is rebuilt on every start until it can"), stacklevel=2)
            status = "not cached"
    db.cache = str(cache_path)
    db.cache_status = status
    return db


__all__ = ["CACHE_FORMAT", "CACHE_FILE_NAME", "CacheError", "CacheWarning", "cache_arrays", "save_cache",
           "read_cache", "open_database"]

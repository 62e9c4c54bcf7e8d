"""The default motion-capture files: the manifest, and downloading and verifying them.

``runtime/manifest.toml`` lists every file (dataset, relative path, public URL, size, sha256,
licence); :func:`load_manifest` reads it into a :class:`Manifest`. :func:`fetch` downloads the
files into a data directory with the same layout as ``/work/shared/mocap``:

- each file goes to a temporary ``<name>.part`` beside its target and is renamed into place only
  once verified, so a data directory never holds a half-written file;
- a file already there and complete (sha256 as in the manifest, or accepted by an earlier run) is
  skipped;
- verification = checksum (see ``checksum`` in the manifest: "strict" or "advisory") plus
  parsing the file with our own readers (ASF with ``vrfighter.motion.asf_amc.read_asf``, AMC with
  ``read_amc`` against its ASF, BVH with ``vrfighter.motion.bvh.read_bvh``, JSON with :mod:`json`);
- a file that cannot be fetched or fails verification is reported (URL, file, reason) and the
  other files go on;
- ``derived`` entries (the CMU BVH files) are made after the download by converting the AMC
  with ``vrfighter.motion.asf_amc`` and ``vrfighter.motion.bvh.write_bvh``, and verified by reading them back.

What a run accepted is remembered in ``<dest>/.vrfighter-fetch.json`` (accepted sha256 per
file, source checksums per derived file) so that an accepted advisory file or a derived file is
not redone on the next run.

The readers are looked up lazily (:func:`default_readers`), so this module imports without the
motion readers and a missing reader is reported as a warning ("not parsed") instead of a crash.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import tomllib
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import asdict, dataclass, field, fields
from http.client import HTTPException
from pathlib import Path
from typing import Any, Callable, Iterable

from tqdm import tqdm

MANIFEST_PATH = Path(__file__).with_name("manifest.toml")
STATE_FILE = ".vrfighter-fetch.json"
USER_AGENT = "vrfighter-data-fetch/0.1 (+python urllib)"
KINDS = ("asf", "amc", "bvh", "json", "text")
CHECKSUM_POLICIES = ("strict", "advisory")
LAYOUTS = ("", "cmu-mb2")
CHUNK = 1 << 16


class ManifestError(ValueError):
    """A manifest that cannot be used (bad TOML, missing field, unknown dataset or file)."""


# --------------------------------------------------------------------------------------------
# The manifest

@dataclass(frozen=True)
class Dataset:
    """One dataset folder: its licence terms and where its files come from."""

    name: str
    title: str = ""
    homepage: str = ""
    licence: str = ""
    terms: str = ""
    attribution: str = ""
    sources: tuple[str, ...] = ()


@dataclass(frozen=True)
class FileEntry:
    """One file of the manifest (see the field list at the top of ``manifest.toml``).

    A downloadable entry has ``url`` (and maybe ``alt_url``), ``size`` and ``sha256``; a derived
    entry has ``derived`` (the relative path of its AMC) and ``skeleton`` instead.
    """

    dataset: str
    path: str
    kind: str
    url: str | None = None
    alt_url: str | None = None
    size: int | None = None
    sha256: str | None = None
    sha256_text: str | None = None
    checksum: str = "strict"
    skeleton: str | None = None
    licence: str = ""
    note: str = ""
    derived: str | None = None
    reference_size: int | None = None
    reference_sha256: str | None = None
    layout: str = ""

    @property
    def is_derived(self) -> bool:
        """True for a file made here from another one (not downloadable)."""
        return self.derived is not None

    def needs(self) -> list[str]:
        """Relative paths of the files this one is read or made from."""
        return [p for p in (self.derived, self.skeleton) if p]


@dataclass(frozen=True)
class Manifest:
    """The list of files, in processing order, and the datasets they belong to."""

    files: tuple[FileEntry, ...]
    datasets: dict[str, Dataset]
    source: str = ""

    def entry(self, path: str) -> FileEntry:
        """The entry whose relative path is ``path``; ManifestError if there is none."""
        for e in self.files:
            if e.path == path:
                return e
        raise ManifestError(f"{self.source}: no file {path!r} in the manifest")

    def select(self, datasets: Iterable[str] | None = None,
               paths: Iterable[str] | None = None) -> "Manifest":
        """The entries of the given datasets and/or relative paths, plus what they need.

        An AMC brings its ASF, a derived file its AMC and ASF. None means "no filter" for that
        argument; unknown names raise :class:`ManifestError` listing the valid ones.
        """
        wanted = {e.path for e in self.files}
        if datasets is not None:
            datasets = list(datasets)
            unknown = [d for d in datasets if d not in self.datasets]
            if unknown:
                raise ManifestError(f"unknown dataset {', '.join(unknown)}; choose from "
                                    f"{', '.join(self.datasets)}")
            wanted = {e.path for e in self.files if e.dataset in datasets}
        if paths is not None:
            paths = list(paths)
            for p in paths:
                self.entry(p)
            wanted &= set(paths)
        closed: set[str] = set()
        todo = list(wanted)
        while todo:
            p = todo.pop()
            if p not in closed:
                closed.add(p)
                todo.extend(self.entry(p).needs())
        files = tuple(e for e in self.files if e.path in closed)
        used = {e.dataset for e in files}
        return Manifest(files, {k: v for k, v in self.datasets.items() if k in used}, self.source)

    @property
    def total_size(self) -> int:
        """Bytes of all downloadable files."""
        return sum(e.size or 0 for e in self.files if not e.is_derived)


def load_manifest(path: str | os.PathLike | None = None) -> Manifest:
    """Read and check a manifest (default: the packaged ``runtime/manifest.toml``)."""
    path = Path(path) if path is not None else MANIFEST_PATH
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise ManifestError(f"cannot read manifest {path}: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{path}: not valid TOML: {exc}") from exc
    return parse_manifest(data, source=str(path))


def parse_manifest(data: dict[str, Any], source: str = "<manifest>") -> Manifest:
    """Build a :class:`Manifest` from TOML data, checking every field."""
    if data.get("schema") != 1:
        raise ManifestError(f"{source}: expected 'schema = 1', found {data.get('schema')!r}")
    dataset_fields = {f.name for f in fields(Dataset)} - {"name"}
    datasets: dict[str, Dataset] = {}
    for name, table in (data.get("datasets") or {}).items():
        extra = set(table) - dataset_fields
        if extra:
            raise ManifestError(f"{source}: [datasets.{name}]: unknown field(s) {sorted(extra)}")
        table = dict(table)
        table["sources"] = tuple(table.get("sources", ()))
        datasets[name] = Dataset(name=name, **table)

    entry_fields = {f.name: f for f in fields(FileEntry)}
    files: list[FileEntry] = []
    seen: set[str] = set()
    for i, table in enumerate(data.get("file") or []):
        where = f"{source}: file #{i + 1} ({table.get('path', '?')})"
        extra = set(table) - set(entry_fields)
        if extra:
            raise ManifestError(f"{where}: unknown field(s) {sorted(extra)}")
        for key in ("dataset", "path", "kind"):
            if not table.get(key):
                raise ManifestError(f"{where}: missing '{key}'")
        e = FileEntry(**table)
        _check_entry(e, where, datasets)
        if e.path in seen:
            raise ManifestError(f"{where}: listed twice")
        seen.add(e.path)
        files.append(e)
    for e in files:
        for need in e.needs():
            if need not in seen:
                raise ManifestError(f"{source}: {e.path} needs {need}, which is not listed")
    if not files:
        raise ManifestError(f"{source}: no [[file]] entries")
    return Manifest(tuple(files), datasets, source)


def _check_entry(e: FileEntry, where: str, datasets: dict[str, Dataset]) -> None:
    if e.dataset not in datasets:
        raise ManifestError(f"{where}: dataset {e.dataset!r} has no [datasets.{e.dataset}] table")
    p = Path(e.path)
    if p.is_absolute() or ".." in p.parts or "\\" in e.path or p.parts[0] != e.dataset:
        raise ManifestError(f"{where}: path must be relative and start with '{e.dataset}/'")
    if e.kind not in KINDS:
        raise ManifestError(f"{where}: kind {e.kind!r} is not one of {', '.join(KINDS)}")
    if e.checksum not in CHECKSUM_POLICIES:
        raise ManifestError(f"{where}: checksum {e.checksum!r} is not one of "
                            f"{', '.join(CHECKSUM_POLICIES)}")
    if e.kind == "amc" and not e.skeleton:
        raise ManifestError(f"{where}: an amc entry needs 'skeleton'")
    if e.layout not in LAYOUTS:
        raise ManifestError(f"{where}: layout {e.layout!r} is not one of "
                            f"{', '.join(repr(x) for x in LAYOUTS)}")
    if e.is_derived:
        if e.url or e.kind != "bvh" or not e.skeleton:
            raise ManifestError(f"{where}: a derived entry is a bvh with 'skeleton' and no 'url'")
    else:
        if not e.url or e.size is None or not e.sha256:
            raise ManifestError(f"{where}: a downloadable entry needs 'url', 'size' and 'sha256'")
        if len(e.sha256) != 64:
            raise ManifestError(f"{where}: sha256 must be 64 hex digits")


# --------------------------------------------------------------------------------------------
# Checksums

def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def normalized_text(data: bytes) -> bytes:
    """Text with line ends and trailing blanks normalised, for ``sha256_text``.

    CRLF and CR become LF, spaces/tabs at line ends and empty lines at the end are removed and
    exactly one final LF is added. Two copies of a text file that differ only in how they were
    re-encoded by a web server or an editor give the same result.
    """
    data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    lines = [line.rstrip(b" \t") for line in data.split(b"\n")]
    while lines and lines[-1] == b"":
        lines.pop()
    return b"\n".join(lines) + b"\n"


def sha256_text_file(path: str | os.PathLike) -> str:
    """Hex sha256 of :func:`normalized_text` of a file."""
    return hashlib.sha256(normalized_text(Path(path).read_bytes())).hexdigest()


# --------------------------------------------------------------------------------------------
# Readers used for verification

@dataclass
class Readers:
    """The motion readers/writer used to verify and derive files (None = not available).

    ``missing`` holds, per missing function, why it could not be imported.
    """

    read_bvh: Callable[..., Any] | None = None
    read_asf: Callable[..., Any] | None = None
    read_amc: Callable[..., Any] | None = None
    write_bvh: Callable[..., Any] | None = None
    missing: dict[str, str] = field(default_factory=dict)


def default_readers() -> Readers:
    """Our readers from ``vrfighter.motion.bvh`` and ``vrfighter.motion.asf_amc``, whichever exist."""
    readers = Readers()
    for module_name, names in (("vrfighter.motion.bvh", ("read_bvh", "write_bvh")),
                               ("vrfighter.motion.asf_amc", ("read_asf", "read_amc"))):
        try:
            module = __import__(module_name, fromlist=list(names))
        except ImportError as exc:
            for n in names:
                readers.missing[n] = f"{module_name} not importable ({exc})"
            continue
        for n in names:
            fn = getattr(module, n, None)
            if fn is None:
                readers.missing[n] = f"{module_name}.{n} does not exist"
            setattr(readers, n, fn)
    return readers


def _format_errors() -> tuple[type[BaseException], ...]:
    try:
        from vrfighter.motion.errors import MotionFormatError
    except ImportError:  # pragma: no cover - motion is part of this package
        return (ValueError,)
    return (MotionFormatError,)


def _parse_problem(exc: BaseException, shown_as: str) -> str:
    """A reader's exception as text naming the file by its manifest path (not the temp file)."""
    reason = getattr(exc, "reason", None)
    if reason is not None and hasattr(exc, "line"):
        where = shown_as if exc.line is None else f"{shown_as}:{exc.line}"
        return f"does not parse: {where}: {reason}"
    return f"does not parse: {type(exc).__name__}: {exc}"


# --------------------------------------------------------------------------------------------
# Results

@dataclass
class FileResult:
    """What happened to one manifest entry.

    ``status`` is "downloaded", "skipped" (already complete), "derived" (converted here) or
    "failed"; ``reason`` says why it failed; ``warnings`` are kept-but-noteworthy findings.
    """

    path: str
    status: str
    url: str | None = None
    reason: str = ""
    warnings: list[str] = field(default_factory=list)
    size: int | None = None

    def describe(self) -> str:
        """One line for a person."""
        if self.status == "failed":
            src = f" from {self.url}" if self.url else ""
            return f"FAILED {self.path}{src}: {self.reason}"
        text = f"{self.status} {self.path}"
        if self.warnings:
            text += " (warning: " + "; ".join(self.warnings) + ")"
        return text


@dataclass
class FetchReport:
    """All results of one :func:`fetch` run, in manifest order."""

    dest: Path
    mirror: str | None
    results: list[FileResult]
    seconds: float = 0.0

    def _count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)

    @property
    def downloaded(self) -> int:
        return self._count("downloaded")

    @property
    def skipped(self) -> int:
        return self._count("skipped")

    @property
    def failed(self) -> int:
        return self._count("failed")

    @property
    def derived(self) -> int:
        return self._count("derived")

    @property
    def warnings(self) -> int:
        """Number of files that were kept but carry a warning."""
        return sum(bool(r.warnings) for r in self.results if r.status != "failed")

    @property
    def ok(self) -> bool:
        """True when no file failed."""
        return self.failed == 0

    def failures(self) -> list[FileResult]:
        return [r for r in self.results if r.status == "failed"]

    def summary(self) -> str:
        """e.g. ``/x: 5 downloaded, 2 skipped, 1 derived, 0 failed, 0 with warnings``; when files
        failed, the first cause and what to do next follow (:meth:`advice`)."""
        line = (f"{self.dest}: {self.downloaded} downloaded, {self.skipped} skipped, "
                f"{self.derived} derived, {self.failed} failed, {self.warnings} with warnings")
        advice = self.advice()
        return f"{line}\n{advice}" if advice else line

    def advice(self) -> str:
        """For a run with failures: the first failure's cause (the same for most when the
        machine is offline) and the next step; "" when nothing failed."""
        failures = self.failures()
        if not failures:
            return ""
        first = failures[0]
        same = sum(r.reason == first.reason for r in failures)
        also = f" ({same} of {len(failures)} failed so)" if len(failures) > 1 else ""
        return (f"first failure: {first.path}{f' from {first.url}' if first.url else ''}: {first.reason}{also}\n"
                "hint: offline or behind a proxy? use motion-capture files already on disk with "
                "--data DIR (or VRFIGHTER_DATA=DIR), or fetch from a local copy of the datasets with "
                "`vrfighter data fetch --mirror DIR|URL`")

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {
            "dest": str(self.dest),
            "mirror": self.mirror,
            "ok": self.ok,
            "counts": {"downloaded": self.downloaded, "skipped": self.skipped,
                       "derived": self.derived, "failed": self.failed,
                       "warnings": self.warnings},
            "seconds": round(self.seconds, 3),
            "files": [asdict(r) for r in self.results],
        }


class _FileProblem(Exception):
    """A download or verification failure of one file (message = reason)."""


# --------------------------------------------------------------------------------------------
# Fetching

def mirror_url(mirror: str, relpath: str) -> str:
    """``<mirror>/<relpath>``; a mirror without a scheme is a local folder (file:// URL)."""
    if "://" not in mirror:
        base = Path(mirror).expanduser().resolve().as_uri()
    else:
        base = mirror
    return base.rstrip("/") + "/" + urllib.parse.quote(relpath)


def default_opener() -> urllib.request.OpenerDirector:
    """urllib's standard opener (honours the proxy variables) with our User-Agent."""
    opener = urllib.request.build_opener()
    opener.addheaders = [("User-Agent", USER_AGENT)]
    return opener


def fetch(manifest: Manifest, dest: str | os.PathLike, *, mirror: str | None = None,
          progress: bool = True, opener: Any = None, timeout: float = 60.0,
          readers: Readers | None = None) -> FetchReport:
    """Download, verify and derive the files of ``manifest`` into ``dest``.

    - ``mirror``: fetch every file from ``<mirror>/<relative path>`` instead of its ``url``
      (an http(s)/file URL, or a local folder);
    - ``progress``: show a tqdm progress bar on stderr;
    - ``opener``: anything with ``open(url, timeout=...)`` returning a response, like
      :class:`urllib.request.OpenerDirector` (default :func:`default_opener`);
    - ``timeout``: seconds per connection attempt / read;
    - ``readers``: the verification readers (default :func:`default_readers`).

    Never raises for a single bad file: each outcome is a :class:`FileResult` in the returned
    :class:`FetchReport`. Raises OSError only when ``dest`` itself cannot be created.
    """
    started = time.monotonic()
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    opener = opener or default_opener()
    readers = readers or default_readers()
    state = _load_state(dest)
    verifier = _Verifier(dest, readers)
    results: dict[str, FileResult] = {}
    hashes: dict[str, str] = {}          # sha256 of each file present and accepted now

    downloads = [e for e in manifest.files if not e.is_derived]
    downloads.sort(key=lambda e: e.kind != "asf")  # skeletons first (stable sort)
    todo = []
    for e in downloads:
        digest = _complete_digest(e, dest / e.path, state)
        if digest is not None:
            hashes[e.path] = digest
            results[e.path] = FileResult(e.path, "skipped", size=(dest / e.path).stat().st_size)
        else:
            todo.append(e)

    with tqdm(total=sum(e.size or 0 for e in todo), unit="B", unit_scale=True,
              unit_divisor=1024, desc="data fetch", disable=not progress or not todo,
              file=sys.stderr, dynamic_ncols=True) as bar:
        for e in todo:
            bar.set_postfix_str(e.path, refresh=False)
            urls = [mirror_url(mirror, e.path)] if mirror else [u for u in (e.url, e.alt_url) if u]
            result = _fetch_one(e, dest, urls, opener, timeout, verifier, bar)
            results[e.path] = result
            if result.status == "downloaded":
                digest = sha256_file(dest / e.path)
                hashes[e.path] = digest
                state["files"][e.path] = {"sha256": digest, "manifest_sha256": e.sha256,
                                          "url": result.url, "warnings": result.warnings}
                _save_state(dest, state)

    derived = [e for e in manifest.files if e.is_derived]
    with tqdm(total=len(derived), unit="file", desc="derive", file=sys.stderr,
              disable=not progress or not derived, dynamic_ncols=True) as bar:
        for e in derived:
            bar.set_postfix_str(e.path, refresh=False)
            results[e.path] = _derive_one(e, dest, hashes, results, state, verifier)
            bar.update(1)
        _save_state(dest, state)

    ordered = [results[e.path] for e in manifest.files]
    return FetchReport(dest, mirror, ordered, time.monotonic() - started)


def _complete_digest(e: FileEntry, path: Path, state: dict) -> str | None:
    """The file's sha256 when it is already complete, else None."""
    if not path.is_file():
        return None
    digest = sha256_file(path)
    if digest == e.sha256:
        return digest
    if e.checksum == "advisory" and e.sha256_text and sha256_text_file(path) == e.sha256_text:
        return digest
    accepted = state["files"].get(e.path, {})
    if accepted.get("sha256") == digest and accepted.get("manifest_sha256") == e.sha256:
        return digest
    return None


def _fetch_one(e: FileEntry, dest: Path, urls: list[str], opener: Any, timeout: float,
               verifier: "_Verifier", bar: tqdm) -> FileResult:
    """Try each URL in turn until one gives a verified file; move it into place."""
    target = dest / e.path
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".part")
    problems = []
    for url in urls:
        try:
            _download(opener, url, tmp, timeout, bar, e.size)
            warnings = verifier.verify(e, tmp)
            os.replace(tmp, target)
            if url != urls[0]:
                warnings = [f"fetched from alt_url after: {'; '.join(problems)}"] + warnings
            return FileResult(e.path, "downloaded", url, warnings=warnings,
                              size=target.stat().st_size)
        except _FileProblem as exc:
            problems.append(f"{url}: {exc}" if len(urls) > 1 else str(exc))
        finally:
            if tmp.exists():
                tmp.unlink()
    return FileResult(e.path, "failed", urls[-1] if urls else None, reason="; ".join(problems))


def _download(opener: Any, url: str, tmp: Path, timeout: float, bar: tqdm,
              expected: int | None) -> int:
    """Write the body at ``url`` to ``tmp``; _FileProblem on any network or HTTP failure."""
    limit = None if expected is None else 2 * expected + (1 << 20)
    n = 0
    try:
        with opener.open(url, timeout=timeout) as resp:
            length = resp.headers.get("Content-Length") if resp.headers else None
            with open(tmp, "wb") as out:
                while chunk := resp.read(CHUNK):
                    out.write(chunk)
                    n += len(chunk)
                    bar.update(len(chunk))
                    if limit is not None and n > limit:
                        raise _FileProblem(f"server sent more than {limit} bytes "
                                           f"(expected {expected}); stopped")
        if length is not None and length.isdigit() and n != int(length):
            raise _FileProblem(f"incomplete download: {n} of {length} bytes")
    except urllib.error.HTTPError as exc:
        raise _FileProblem(f"HTTP {exc.code} {exc.reason}") from None
    except urllib.error.URLError as exc:
        raise _FileProblem(f"cannot fetch: {exc.reason}") from None
    except (HTTPException, TimeoutError, ConnectionError) as exc:
        raise _FileProblem(f"download interrupted: {type(exc).__name__}: {exc}") from None
    except OSError as exc:
        raise _FileProblem(f"download failed: {exc}") from None
    except ValueError as exc:  # malformed URL
        raise _FileProblem(f"bad URL: {exc}") from None
    return n


class _Verifier:
    """Checks a file against its entry: checksum policy, then parsing with our readers."""

    def __init__(self, dest: Path, readers: Readers):
        self.dest = dest
        self.readers = readers
        self.errors = _format_errors()
        self._skeletons: dict[str, Any] = {}

    def verify(self, e: FileEntry, path: Path) -> list[str]:
        """Warnings for an acceptable file; raises _FileProblem for a bad one.

        A file whose bytes match the manifest is kept even if our reader rejects it (that is a
        reader problem, reported as a warning). A file that differs from the reference copy
        (possible only under the "advisory" policy) is kept only if it parses.
        """
        warnings: list[str] = []
        match, detail = self._checksum(e, path)
        try:
            parsed, note = self._parse(e, path)
        except _FileProblem as exc:
            if match is None:
                raise _FileProblem(f"content differs from the reference copy ({detail}) and "
                                   f"{exc}") from None
            return [f"matches the reference checksum, but {exc}"]
        if match == "text":
            warnings.append("differs from the reference copy only in line ends/trailing blanks")
        if match is None:
            if not parsed:
                raise _FileProblem(f"content differs from the reference copy ({detail}) and "
                                   f"cannot be verified: {note}")
            warnings.append(f"content differs from the reference copy ({detail}); "
                            f"kept because it parses")
        elif not parsed and note:
            warnings.append(note)
        return warnings

    def _checksum(self, e: FileEntry, path: Path) -> tuple[str | None, str]:
        """("exact" | "text" | None, detail); raises _FileProblem for a strict mismatch."""
        digest = sha256_file(path)
        if digest == e.sha256:
            return "exact", ""
        if e.checksum == "advisory" and e.sha256_text and sha256_text_file(path) == e.sha256_text:
            return "text", ""
        size = path.stat().st_size
        detail = (f"sha256 {digest[:12]}..., expected {e.sha256[:12]}...; "
                  f"{size} bytes, expected {e.size}")
        if e.checksum == "strict":
            raise _FileProblem(f"checksum mismatch ({detail})" + _html_hint(path))
        return None, detail + _html_hint(path)

    def _parse(self, e: FileEntry, path: Path) -> tuple[bool, str]:
        """(True, "") when the file parsed; (False, why) when no reader could be used.

        Raises _FileProblem naming the file and line when the file is malformed.
        """
        try:
            if e.kind == "json":
                json.loads(path.read_bytes().decode("utf-8"))
                return True, ""
            if e.kind == "text":
                return False, ""
            if e.kind == "bvh":
                _, why = self._call("read_bvh", str(path))
                return not why, why
            if e.kind == "asf":
                skeleton, why = self._call("read_asf", str(path))
                if not why:
                    self._skeletons[e.path] = skeleton
                return not why, why
            if e.kind == "amc":
                skeleton = self.skeleton(e.skeleton)
                if skeleton is None:
                    return False, f"not parsed: its skeleton {e.skeleton} is not available"
                _, why = self._call("read_amc", str(path), skeleton)
                return not why, why
        except self.errors as exc:
            raise _FileProblem(_parse_problem(exc, e.path)) from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise _FileProblem(f"does not parse: {type(exc).__name__}: {exc}") from None
        except Exception as exc:  # a reader bug on odd input must not stop the other files
            raise _FileProblem(f"does not parse (reader error): {type(exc).__name__}: {exc}") from None
        return False, f"no check for kind {e.kind}"

    def _call(self, name: str, *args: Any) -> tuple[Any, str]:
        """(the reader's result, "") or (None, why) when that reader is not available."""
        fn = getattr(self.readers, name)
        if fn is None:
            return None, f"not parsed: {self.readers.missing.get(name, name + ' missing')}"
        return fn(*args), ""

    def skeleton(self, relpath: str) -> Any:
        """The parsed ASF at ``relpath`` under dest (cached), or None when unavailable."""
        if relpath in self._skeletons:
            return self._skeletons[relpath]
        path = self.dest / relpath
        fn = self.readers.read_asf
        if fn is None or not path.is_file():
            return None
        try:
            skeleton = fn(str(path))
        except Exception:
            skeleton = None
        self._skeletons[relpath] = skeleton
        return skeleton


def _html_hint(path: Path) -> str:
    with open(path, "rb") as f:
        head = f.read(512).lstrip().lower()
    if head.startswith(b"<!doctype html") or head.startswith(b"<html"):
        return "; the server sent an HTML page"
    return ""


def _derive_one(e: FileEntry, dest: Path, hashes: dict[str, str],
                results: dict[str, FileResult], state: dict, verifier: _Verifier) -> FileResult:
    """Make a derived BVH from its AMC + ASF unless an up-to-date one is already there."""
    target = dest / e.path
    for need in e.needs():
        if need not in hashes:
            why = results.get(need)
            reason = f"failed: {why.reason}" if why and why.reason else "is missing"
            return FileResult(e.path, "failed", reason=f"cannot derive: {need} {reason}")
    sources = {need: hashes[need] for need in e.needs()}
    if target.is_file() and state["derived"].get(e.path, {}).get("sources") == sources:
        return FileResult(e.path, "skipped", size=target.stat().st_size)

    readers = verifier.readers
    missing = [n for n in ("read_asf", "read_amc", "write_bvh", "read_bvh")
               if getattr(readers, n) is None]
    if missing:
        why = "; ".join(readers.missing.get(n, n) for n in missing)
        return FileResult(e.path, "failed", reason=f"cannot derive: {why}")
    tmp = target.with_name(target.name + ".part")
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        skeleton = verifier.skeleton(e.skeleton)
        if skeleton is None:
            return FileResult(e.path, "failed", reason=f"cannot derive: {e.skeleton} does not parse")
        motion = readers.read_amc(str(dest / e.derived), skeleton)
        if e.layout == "cmu-mb2":
            motion = to_cmu_mb2_layout(motion)
        readers.write_bvh(str(tmp), motion)
        back = readers.read_bvh(str(tmp))
        if back.n_frames != motion.n_frames:
            return FileResult(e.path, "failed", reason=f"written BVH has {back.n_frames} frames, "
                                                       f"the AMC {motion.n_frames}")
        os.replace(tmp, target)
    except Exception as exc:  # reader/writer problems are reported, not raised
        return FileResult(e.path, "failed", reason=f"cannot derive: {type(exc).__name__}: {exc}")
    finally:
        if tmp.exists():
            tmp.unlink()
    digest = sha256_file(target)
    # Our writer need not round like the converter that made the reference copy, so a
    # different checksum is not a problem; the state notes whether the bytes agree.
    state["derived"][e.path] = {"sources": sources, "sha256": digest,
                                "same_as_reference": digest == e.reference_sha256}
    return FileResult(e.path, "derived", size=target.stat().st_size)


# ASF bone -> joint name of the cgspeed/B. Hahne "MotionBuilder-friendly" CMU BVH release (the
# layout of /work/shared/mocap/cmu-mocap/bvh, see its README).
CMU_MB2_NAMES = {
    "root": "Hips", "lowerback": "LowerBack", "upperback": "Spine", "thorax": "Spine1",
    "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head",
}
for _side, _word in (("l", "Left"), ("r", "Right")):
    CMU_MB2_NAMES.update({
        f"{_side}hipjoint": f"{_side.upper()}HipJoint", f"{_side}femur": f"{_word}UpLeg",
        f"{_side}tibia": f"{_word}Leg", f"{_side}foot": f"{_word}Foot",
        f"{_side}toes": f"{_word}ToeBase", f"{_side}clavicle": f"{_word}Shoulder",
        f"{_side}humerus": f"{_word}Arm", f"{_side}radius": f"{_word}ForeArm",
        f"{_side}wrist": f"{_word}Hand", f"{_side}hand": f"{_word}FingerBase",
        f"{_side}fingers": f"{_word}HandIndex1", f"{_side}thumb": f"{_side.upper()}Thumb",
    })
del _side, _word


def to_cmu_mb2_layout(motion: Any) -> Any:
    """The same motion with the joint names and channel layout of the cgspeed CMU BVH files.

    Joints are renamed by :data:`CMU_MB2_NAMES` (End Sites ``<bone>_end`` likewise); the root
    gets ``Xposition Yposition Zposition Zrotation Yrotation Xrotation`` and every other joint
    ``Zrotation Yrotation Xrotation``. Rotations and translations are unchanged (the writer
    turns the matrices into angles of whatever order the channels say).
    """
    from vrfighter.motion.model import POSITION_CHANNELS, Motion, Skeleton

    sk = motion.skeleton
    zyx = ("Zrotation", "Yrotation", "Xrotation")
    names, channels = [], []
    for j, (name, end) in enumerate(zip(sk.names, sk.end_site)):
        base = name[:-4] if end and name.endswith("_end") else name
        new = CMU_MB2_NAMES.get(base, base)
        names.append(f"{new}_end" if end else new)
        channels.append(() if end else (POSITION_CHANNELS + zyx if j == 0 else zyx))
    renamed = Skeleton(tuple(names), sk.parents, sk.offsets, tuple(channels), sk.end_site,
                       units=sk.units, scale_to_m=sk.scale_to_m, name=sk.name)
    return Motion(renamed, motion.fps, motion.rotations, motion.translations,
                  motion.source, list(motion.notes))


def _load_state(dest: Path) -> dict:
    try:
        data = json.loads((dest / STATE_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        data = {}
    if not isinstance(data, dict):
        data = {}
    data.setdefault("files", {})
    data.setdefault("derived", {})
    return data


def _save_state(dest: Path, state: dict) -> None:
    """The fetch state file of ``dest``, written whole or not at all."""
    from vrfighter.geom.atomic import write_text_atomic

    write_text_atomic(dest / STATE_FILE, json.dumps(state, indent=1, sort_keys=True))


# --------------------------------------------------------------------------------------------
# What a data directory holds

@dataclass
class DatasetInventory:
    """How much of one dataset a folder holds (by presence and size; no hashing)."""

    name: str
    expected: int
    present: int
    size_ok: int
    derived_expected: int
    derived_present: int
    bytes: int

    @property
    def complete(self) -> bool:
        return self.size_ok == self.expected and self.derived_present == self.derived_expected


def inventory(manifest: Manifest, root: str | os.PathLike) -> tuple[list[DatasetInventory], list[str]]:
    """Per dataset of the manifest, what ``root`` holds; plus the other top-level entries."""
    root = Path(root)
    rows = []
    for name in manifest.datasets:
        entries = [e for e in manifest.files if e.dataset == name]
        plain = [e for e in entries if not e.is_derived]
        derived = [e for e in entries if e.is_derived]
        present = [e for e in plain if (root / e.path).is_file()]
        size_ok = [e for e in present if (root / e.path).stat().st_size == e.size]
        derived_present = [e for e in derived if (root / e.path).is_file()]
        total = sum((root / e.path).stat().st_size for e in present + derived_present)
        rows.append(DatasetInventory(name, len(plain), len(present), len(size_ok),
                                     len(derived), len(derived_present), total))
    other = []
    if root.is_dir():
        other = sorted(p.name for p in root.iterdir()
                       if p.name not in manifest.datasets and p.name != STATE_FILE)
    return rows, other

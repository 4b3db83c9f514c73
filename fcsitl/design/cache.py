"""Designed once, reused after: a cache of the default controllers (imports no design code itself).

``fcsitl sitl`` with no ``--coeffs`` flies the default H∞ pair, and the test suite and the
campaigns ask for the same designs again and again. A design is a pure function of the airframe
file, the method, the loop rate and the code and libraries that compute it, so its coefficient
document is stored under a key made of exactly those:

* the sha256 of the airframe's TOML text and its source name (``shipped:joker3`` or the path),
* the method, the axis and the loop rate [Hz],
* a fingerprint of the design code (the sources of :mod:`fcsitl.design`, :mod:`fcsitl.models`,
  :mod:`fcsitl.airframe`, :mod:`firmware_model.coeffs` and :mod:`firmware_model.axes`) and the
  versions of python-control, slycot, numpy and scipy.

Change any of them and the key changes: the next run designs again. A cached file is loaded
with :func:`firmware_model.coeffs.load` (its sha256 checked) and checked for airframe, method,
axis and rate before it is used; anything else is designed afresh. Only a miss imports
:mod:`fcsitl.design.pipeline` (python-control, slycot): a hit costs a few file reads.

Where: ``$FCSITL_CACHE_DIR`` if set (empty: no cache), else ``$XDG_CACHE_HOME/fcsitl`` or
``~/.cache/fcsitl``. Files are written to a temporary name and renamed, so concurrent runs (or
pytest-xdist workers) never read a half-written file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import firmware_model.coeffs as schema
from firmware_model.axes import AXES

from ..airframe import Airframe, airframe_text, load_airframe
from .methods import SHIPPED_METHODS

CACHE_ENV = "FCSITL_CACHE_DIR"  #: environment variable naming the cache folder ("" disables it)
#: distributions whose version is part of the key (a design depends on their numerics)
LIBRARIES = ("control", "slycot", "numpy", "scipy")
#: sources whose content is part of the key, relative to the folder holding both packages
CODE = ("fcsitl/design", "fcsitl/models", "fcsitl/airframe.py", "firmware_model/coeffs.py", "firmware_model/axes.py")

_fingerprint: str | None = None


def cache_dir() -> Path | None:
    """The cache folder, or None when ``$FCSITL_CACHE_DIR`` is set to the empty string."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fcsitl"


def code_fingerprint() -> str:
    """sha256 over the design code's sources and the numeric libraries' versions (computed once)."""
    global _fingerprint
    if _fingerprint is None:
        root = Path(__file__).resolve().parent.parent.parent
        h = hashlib.sha256()
        for rel in CODE:
            p = root / rel
            files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
            for f in files:
                try:
                    data = f.read_bytes()
                except OSError:
                    continue
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + data + b"\0")
        for lib in LIBRARIES:
            try:
                v = metadata.version(lib)
            except metadata.PackageNotFoundError:
                v = "absent"
            h.update(f"{lib}={v}\0".encode())
        _fingerprint = h.hexdigest()
    return _fingerprint


def design_key(af: Airframe, method: str, axis: str, rate_hz: float) -> str | None:
    """The cache key of one design, or None when the airframe has no readable source file."""
    src = af.source
    if not src:
        return None
    try:
        text = airframe_text(src.removeprefix("shipped:"))
    except OSError:
        return None
    h = hashlib.sha256()
    for part in (
        src,
        hashlib.sha256(text.encode()).hexdigest(),
        method,
        axis,
        repr(float(rate_hz)),
        code_fingerprint(),
    ):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:32]


def _usable(path: Path, af: Airframe, method: str, axis: str, rate_hz: float) -> bool:
    """True when ``path`` is a valid coefficient file of this airframe, method, axis and rate."""
    try:
        c = schema.load(path)
    except (schema.CoefficientFileError, OSError):
        return False
    return (
        c.doc["airframe"] == af.name
        and c.method == method
        and c.axis == axis
        and schema.rates_match(c.sample_rate_hz, rate_hz)
    )


def _write_atomic(doc: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        Path(tmp).write_text(schema.dumps(doc))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _copy_atomic(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", dir=dst.parent)
    os.close(fd)
    try:
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def cached_design(af: Airframe, method: str, axis: str, rate_hz: float, say=None) -> Path | None:
    """The design cache's own file of one design, ``<cache>/designs/<key>/<method>_<axis>.json``,
    designed and stored on a miss; None when there is no cache (``FCSITL_CACHE_DIR=""``) or no key
    (an airframe without a readable source). This is the only layout of the cache: ``sitl``,
    ``campaign`` and the tests all read designs from here."""
    say = say or (lambda s: None)
    root = cache_dir()
    key = design_key(af, method, axis, rate_hz) if root is not None else None
    if root is None or key is None:
        return None
    cached = root / "designs" / key / f"{method}_{axis}.json"
    if cached.exists() and _usable(cached, af, method, axis, rate_hz):
        say(f"{method} {axis}: from the design cache ({cached.parent})")
        return cached
    doc = _design(method, axis, af, rate_hz, say)
    try:
        _write_atomic(doc, cached)
    except OSError as e:  # a read-only or full cache is no reason to fail the run: designed, not stored
        say(f"{method} {axis}: design cache not written ({e})")
        return None
    return cached


def _design(method: str, axis: str, af: Airframe, rate_hz: float, say) -> dict:
    from .pipeline import design  # a miss: the design stack (python-control, slycot)

    say(f"{method} {axis}: designing (first use with this airframe, rate and code)")
    return design(method, axis, airframe=af, rate_hz=rate_hz).doc


def default_coefficient_files(
    out_dir,
    airframe=None,
    rate_hz=None,
    method: str = "hinf",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Path]:
    """Design (or reuse) the default controllers of both axes into ``out_dir``.

    Writes ``<out_dir>/<method>_<axis>.json`` and returns ``{axis: path}``. A file already in
    ``out_dir`` is kept when it loads cleanly and was made for the same airframe, method and rate;
    otherwise it is copied from the design cache (:func:`cached_design`: designed and stored there
    on a miss) or, without a cache, designed (:func:`fcsitl.design.pipeline.design`). ``progress``
    is told which.
    """
    say = progress or (lambda s: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    af = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
    rate = float(rate_hz or af.loop_rate_hz)
    files = {}
    for axis in AXES:
        path = out / f"{method}_{axis}.json"
        files[axis] = path
        if path.exists() and _usable(path, af, method, axis, rate):
            continue
        cached = cached_design(af, method, axis, rate, say)
        if cached is not None:
            _copy_atomic(cached, path)
        else:
            _write_atomic(_design(method, axis, af, rate, say), path)
    return files


def shipped_coefficient_files(out_dir, airframe=None, rate_hz=None, methods=SHIPPED_METHODS) -> list[Path]:
    """Every shipped controller (each method × axis) written under ``out_dir`` (designed or reused,
    as :func:`default_coefficient_files`)."""
    paths: list[Path] = []
    for m in methods:
        paths.extend(default_coefficient_files(out_dir, airframe, rate_hz, method=m).values())
    return paths

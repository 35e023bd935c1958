"""The cache of models ``dsmod sim`` trains when it is given neither ``--blob`` nor ``--model``.

Training on the shipped bucket log takes seconds (the BIC elbow over K = 2..16); the same demonstrations
with the same options always give the same model on one machine, so the trained model is kept and used
again. An entry is found by a key made of

* the demonstrations' content: every array training reads (t, θ and x = FK(θ) of each demonstration, in
  order, with their shapes), as :func:`dsmod.load_demos` returns them for the scene's robot — not the file
  name or its time stamp: the same content anywhere hits, a changed sample misses;
* the training options: K (``-K``; None = chosen over the default range) and the robot;
* the code that trains: the source of ``dsmod.core`` (its robot descriptions too), of the log reader and
  of :func:`train_model` (the loop's training call, with or without the cache), with the numpy, scipy and
  dsmod versions — another version of any of them never uses an entry made by this one.

Where: ``$DSMOD_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/dsmod/models``, else ``~/.cache/dsmod/models``.
Each entry is ``KEY.npz`` (the model, :meth:`dsmod.Model.save`) and ``KEY.json`` (what it was made from:
the key's parts, the source path, K, T, the training time). An entry is used only when its JSON repeats
the key's parts exactly and its model file loads; an unreadable one is warned about and replaced. Both
files are written to a temporary name and renamed, so concurrent runs never read half a file. At most
:data:`MAX_ENTRIES` entries are kept (the least recently used go first). Removing the folder is always safe.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..core.demos import Demonstration

__all__ = ["CACHE_ENV", "MAX_ENTRIES", "CachedModel", "cache_dir", "cached_model", "code_digest", "demos_digest",
           "entry_key", "train_model", "with_cached_model"]

#: Overrides where the cache lives.
CACHE_ENV = "DSMOD_CACHE_DIR"
#: Entries kept; the least recently used beyond this are removed after each new one.
MAX_ENTRIES = 32
#: Bumped when what an entry holds changes.
ENTRY_FORMAT = 1

Say = Callable[[str], None]


def cache_dir() -> Path:
    """The cache folder (the module docstring); not created here."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg and os.path.isabs(os.path.expanduser(xdg)) else Path.home() / ".cache"
    return base / "dsmod" / "models"


def demos_digest(demos: Sequence[Demonstration]) -> str:
    """SHA-256 of every array training reads, in order, with its shape and dtype."""
    h = hashlib.sha256(f"{len(demos)} demonstrations\n".encode())
    for d in demos:
        for name, arr in (("t", d.t), ("theta", d.theta), ("x", d.x)):
            if arr is None:
                h.update(f"{name} none\n".encode())
                continue
            a = np.ascontiguousarray(arr, dtype=np.float64)
            h.update(f"{name} {a.shape}\n".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "none"


def code_digest() -> str:
    """SHA-256 of the code that trains (the module docstring) and the library versions."""
    from .. import __version__
    from . import lcmlog

    pkg = Path(__file__).resolve().parents[1]
    files = sorted(p for p in (pkg / "core").rglob("*") if p.is_file() and p.suffix in (".py", ".json", ".urdf"))
    files.append(Path(lcmlog.__file__).resolve())
    h = hashlib.sha256(f"dsmod {__version__} numpy {np.__version__} scipy {_version('scipy')}\n".encode())
    for p in files:
        h.update(f"{p.relative_to(pkg)} {p.stat().st_size}\n".encode())
        h.update(p.read_bytes())
    h.update(inspect.getsource(train_model).encode())
    return h.hexdigest()


def train_model(demos: str | os.PathLike[str], n_components: int | None, say: Say | None = None,
                robot: str = "hoap2", modulation: str = "velocity") -> Any:
    """The model the loop trains when a run has neither a blob nor a model (:func:`dsmod.loop.sim.simulate`,
    with or without this cache): ``dsmod.train`` on ``demos`` read for ``robot``, K = ``n_components`` or
    chosen over the default range; ``say`` gets what it does, one line per K fitted. ``modulation``: the
    model's (a mode on the state, autonomous, also fits the learnt field: numerics.md §9)."""
    from ..core.train import check_limits, train
    from .lcmlog import load_demos

    say = say or (lambda _msg: None)
    t0 = time.monotonic()
    check_limits(n_components=n_components)  # a -K beyond the firmware's maximum: before reading anything
    ds = load_demos(demos, robot=robot)
    say(f"training on {demos} ({len(ds)} demonstrations, "
        + ("K by BIC" if n_components is None else f"K = {n_components}") + ") ...")
    # one line per K fitted (and the choice), as dsmod train prints them: the search takes seconds to minutes
    model = train(ds, n_components=n_components, robot=robot, progress=lambda msg: say(f"training: {msg}"),
                  progress_every=0, modulation=modulation)
    say(f"trained: K = {model.n_components}, T = {model.n_steps} ticks ({time.monotonic() - t0:.1f} s)")
    return model


def _parts(demos_sha: str, n_components: int | None, robot: str, modulation: str = "velocity") -> dict[str, Any]:
    options: dict[str, Any] = {"n_components": n_components, "robot": robot}
    if modulation != "velocity":  # the keys of the velocity models as before
        options["modulation"] = modulation
    return {"format": ENTRY_FORMAT, "demos_sha256": demos_sha, "options": options, "code_sha256": code_digest()}


def entry_key(parts: dict[str, Any]) -> str:
    """The entry's file name stem: SHA-256 of its parts (the module docstring), 32 hex digits."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:32]


@dataclass(frozen=True)
class CachedModel:
    """What to run: ``model``, the entry's model file (``path``), or the trained :class:`~dsmod.Model` itself
    when it could not be stored (``path`` None); ``hit``: the entry was there already; ``meta``: what it was
    made from."""

    model: Any
    path: Path | None
    hit: bool
    meta: dict[str, Any]


def _write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _prune(folder: Path, keep: Path) -> None:
    entries = sorted(folder.glob("*.json"), key=lambda p: p.stat().st_mtime, reverse=True)
    for meta in entries[MAX_ENTRIES:]:
        if meta.with_suffix(".npz") == keep:
            continue
        for p in (meta, meta.with_suffix(".npz")):
            p.unlink(missing_ok=True)


def _lookup(folder: Path, key: str, parts: dict[str, Any]) -> dict[str, Any] | None:
    """The entry's metadata when it is there, repeats ``parts`` exactly and its model loads; else None
    (a warning when it is there but unusable)."""
    from ..core.model import Model

    meta_path, model_path = folder / f"{key}.json", folder / f"{key}.npz"
    if not meta_path.exists():
        return None
    try:
        meta = json.loads(meta_path.read_text())
        if {k: meta.get(k) for k in parts} != parts:
            raise ValueError("made from other demonstrations, options or code")
        Model.load(model_path)
    except (OSError, ValueError) as exc:
        warnings.warn(f"ignoring the cache entry {model_path} ({' '.join(str(exc).split())}): training again",
                      stacklevel=3)
        return None
    os.utime(meta_path)  # recently used
    return dict(meta)


def cached_model(demos: str | os.PathLike[str], n_components: int | None, robot: str, say: Say | None = None,
                 folder: str | os.PathLike[str] | None = None, modulation: str = "velocity") -> CachedModel:
    """The model ``dsmod sim`` trains on ``demos`` (with ``n_components``, for ``robot``): from the cache
    when an entry for the same demonstrations, options and code is there (``hit``), else trained as the
    loop trains it (:func:`train_model`) and stored. ``say`` receives
    one line saying which (and the training's own lines)."""
    from ..core.dataset import check_limits
    from .lcmlog import load_demos

    say = say or (lambda _msg: None)
    where = Path(folder) if folder is not None else cache_dir()
    check_limits(n_components=n_components)  # -K beyond the firmware's maximum: before reading anything
    ds = load_demos(demos, robot=robot)
    parts = _parts(demos_digest(ds), n_components, robot, modulation)
    key = entry_key(parts)
    model_path = where / f"{key}.npz"
    meta = _lookup(where, key, parts)
    if meta is not None:
        say(f"using the cached model {model_path} (K = {meta['K']}, T = {meta['T']} ticks, trained on "
            f"{meta['demos']}: the same demonstrations and options; --no-cache trains again)")
        return CachedModel(str(model_path), model_path, True, meta)
    t0 = time.monotonic()
    model = train_model(demos, n_components, say, robot, modulation)
    meta = {**parts, "demos": str(demos), "K": int(model.n_components), "T": int(model.n_steps),
            "train_s": round(time.monotonic() - t0, 3), "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    try:
        where.mkdir(parents=True, exist_ok=True)
        _write_atomic(model_path, lambda p: model.save(p))
        _write_atomic(where / f"{key}.json", lambda p: p.write_text(json.dumps(meta, indent=1) + "\n"))
        _prune(where, model_path)
    except OSError as exc:  # a read-only or full cache: run with the model trained here
        warnings.warn(f"cannot store the trained model in the cache {where} ({' '.join(str(exc).split())}); "
                      "running it without", stacklevel=2)
        return CachedModel(model, None, False, meta)
    say(f"cached the trained model in {model_path} (dsmod sim uses it for the same demonstrations and options)")
    return CachedModel(str(model_path), model_path, False, meta)


def training_modulation(modulation: str | None) -> str:
    """The modulation a run's model is trained with: a mode on the state (autonomous) needs its own training
    (the learnt field); every other mode runs on the velocity model (the node overrides the mode)."""
    from ..core import modulation as modes

    if modulation is not None and modes.is_known(modulation) and modes.get(modulation).training_input == "state":
        return modulation
    return "velocity"


def with_cached_model(spec: Any, say: Say | None = None, folder: str | os.PathLike[str] | None = None,
                      check: Callable[[Any], None] | None = None) -> Any:
    """``spec`` (a :class:`~dsmod.loop.spec.SimSpec`) with the model it would train taken from the cache
    (:func:`cached_model`) when it has neither a blob nor a model; unchanged otherwise. ``check(spec)``
    first (``dsmod sim``: what the loop checks before it trains, the namespace and the binaries), so a run
    that cannot start trains nothing."""
    if spec.blob is not None or spec.model is not None:
        return spec
    if check is not None:
        check(spec)
    got = cached_model(spec.demos_or_default, spec.n_components, spec.robot.name, say, folder,
                       training_modulation(spec.modulation))  # the scene's robot
    return spec.replace(model=got.model)

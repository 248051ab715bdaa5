"""One self-describing file per forward model, loaded without executing its code.

File format (``FORMAT_VERSION`` 3): ``torch.save`` of a plain dict that holds only tensors, str,
int, float, bool, list and dict::

    {"format": "push_model",            # marks a push model file
     "format_version": 3,               # int; files from a newer version are refused
     "type": "emdn" | "gp" | "physics" | "box2d" | "analytic" | "hybrid",  # the factory's key
     "config": "<JSON of the model's config dataclass>",
     "metadata": "<JSON of the trainer's metadata dict: bags, hashes, counts, losses, ...>",
     "tensors": {name: torch.Tensor}}   # weights and normalisation statistics, and
                                        # "calibration.var_scale" [3] float64 when calibrated;
                                        # a hybrid's "place.values" [3, ny, nx] when it has a
                                        # place field (its grid in config["place"])

Version 3 is the general point push: a model takes actions ``[s, alpha, L]``
(push_common.geometry) and its config holds the pushed box's size. Files of versions 1 and 2
were written for the first action convention (``[direction_x, direction_y, contact]`` with the
face implied and one push length per model) and are refused with that reason: a model trained
on such pushes is trained again from its bags (which still load, with their meaning). Version 2
added the optional calibration (push_models.calibration; the variance scale per box-frame
dimension that the model's predictions apply).

and is read with ``torch.load(path, weights_only=True)``, which refuses anything but tensors and
primitive containers (a pickle with a code object raises instead of running). The file is
written to a temporary name in the same folder and renamed (atomic on POSIX).
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import tempfile
import zipfile
from pathlib import Path
from typing import Optional

import torch

from push_models.base import ForwardModel

FORMAT_NAME = "push_model"
FORMAT_VERSION = 3
#: The first version of the general push (older files hold models of the first convention).
FIRST_GENERAL_PUSH_VERSION = 3
CALIBRATION_KEY = "calibration.var_scale"


class ModelFileError(ValueError):
    """A model file that cannot be loaded; the message says which file and why."""


def _model_classes() -> dict:
    from push_models.box2d_model import Box2DModel
    from push_models.emdn import EnsembleMDN
    from push_models.gp import GaussianProcessModel
    from push_models.hybrid import HybridModel
    from push_models.physics import PhysicsModel
    from push_models.quasistatic import QuasiStaticPushModel
    return {"emdn": EnsembleMDN, "gp": GaussianProcessModel, "physics": PhysicsModel,
            "box2d": Box2DModel, "analytic": QuasiStaticPushModel, "hybrid": HybridModel}


def model_types() -> tuple:
    """The type names a model file may carry."""
    return tuple(_model_classes())


def sha256_of(path) -> str:
    """SHA-256 (hex) of a file, or of every file under a folder in sorted order (a bag)."""
    path = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def save_model(model: ForwardModel, path, metadata: Optional[dict] = None) -> Path:
    """Write ``model`` to ``path`` (one file, atomically).

    Args:
        model: an EnsembleMDN, GaussianProcessModel, PhysicsModel, Box2DModel,
            QuasiStaticPushModel or HybridModel.
        path: destination file (its folder must exist).
        metadata: JSON-serialisable dict (bag files and hashes, transition counts, epochs, seed,
            final losses, held-out metrics, ...); merged over ``model.metadata``.
    Returns:
        the path written.
    Raises:
        TypeError: unknown model class or metadata that JSON cannot encode.
    """
    classes = _model_classes()
    if model.model_type not in classes or not isinstance(model, classes[model.model_type]):
        raise TypeError(f"save_model: cannot save a {type(model).__name__} "
                        f"(known types {tuple(classes)})")
    meta = dict(getattr(model, "metadata", {}) or {})
    meta.update(metadata or {})
    try:
        meta_json = json.dumps(meta, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise TypeError(f"save_model: metadata is not JSON-serialisable: {e}") from e
    config, tensors = model.state_for_save()
    calibration = getattr(model, "calibration", None)
    if calibration is not None:
        tensors = dict(tensors)
        tensors[CALIBRATION_KEY] = torch.as_tensor(calibration, dtype=torch.float64)
    payload = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "type": model.model_type,
        "config": json.dumps(config, sort_keys=True),
        "metadata": meta_json,
        "tensors": {k: v.detach().cpu().clone() for k, v in tensors.items()},
    }
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    model.metadata = meta
    return path


def read_model_file(path) -> dict:
    """Read and check a model file's payload without building the model.

    Returns:
        dict with ``type`` (str), ``format_version`` (int), ``config`` (dict), ``metadata``
        (dict) and ``tensors`` (dict of tensors).
    Raises:
        ModelFileError: missing, truncated/corrupt, not a push model, unknown type or a newer
            format version.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path}: no such file")
    if not zipfile.is_zipfile(path):
        raise ModelFileError(f"model file {path}: truncated or corrupt (not the zip archive that "
                             f"torch.save writes)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        text = str(e)
        if "weights only" in text.lower() or "weights_only" in text:
            detail = next((ln.strip() for ln in text.splitlines()
                           if "Unsupported" in ln or "GLOBAL" in ln), "")
            raise ModelFileError(f"model file {path}: refused, it holds objects other than "
                                 f"tensors and plain containers, and loading it could run code"
                                 f"{' (' + detail + ')' if detail else ''}") from e
        raise ModelFileError(f"model file {path}: truncated or corrupt (UnpicklingError: "
                             f"{text.splitlines()[0] if text else ''})") from e
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError, KeyError,
            AttributeError, TypeError, IndexError) as e:
        raise ModelFileError(f"model file {path}: truncated or corrupt ({type(e).__name__}: "
                             f"{str(e).splitlines()[0] if str(e) else ''})") from e
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_NAME:
        raise ModelFileError(f"model file {path}: not a push model file (no "
                             f"format='{FORMAT_NAME}' marker)")
    version = payload.get("format_version")
    if not isinstance(version, int) or version < 1:
        raise ModelFileError(f"model file {path}: bad format_version {version!r}")
    if version > FORMAT_VERSION:
        raise ModelFileError(f"model file {path}: format version {version} is newer than this "
                             f"software reads ({FORMAT_VERSION}); update push_models")
    if version < FIRST_GENERAL_PUSH_VERSION:
        raise ModelFileError(
            f"model file {path}: format version {version} holds a model of the first action "
            f"convention (direction_x, direction_y, contact; one push length), which this "
            f"software's planners do not use: train it again from its bags (push_train)")
    mtype = payload.get("type")
    if mtype not in _model_classes():
        raise ModelFileError(f"model file {path}: unknown model type {mtype!r} "
                             f"(known {model_types()})")
    try:
        config = json.loads(payload["config"])
        metadata = json.loads(payload.get("metadata") or "{}")
        tensors = payload["tensors"]
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise ModelFileError(f"model file {path}: corrupt header ({type(e).__name__}: {e})") from e
    if not isinstance(config, dict) or not isinstance(metadata, dict) or \
            not isinstance(tensors, dict) or \
            not all(isinstance(v, torch.Tensor) for v in tensors.values()):
        raise ModelFileError(f"model file {path}: corrupt contents (config, metadata or tensors "
                             f"of the wrong kind)")
    return {"type": mtype, "format_version": version, "config": config, "metadata": metadata,
            "tensors": tensors}


def load_model(path) -> ForwardModel:
    """Build the forward model stored in ``path`` (factory dispatching on the file's type).

    Raises:
        ModelFileError: see :func:`read_model_file`, or contents that do not fit the type.
    """
    data = read_model_file(path)
    cls = _model_classes()[data["type"]]
    try:
        model = cls.from_saved(data["config"], data["tensors"])
        calibration = data["tensors"].get(CALIBRATION_KEY)
        if calibration is not None:
            model.set_calibration(calibration)
    except (KeyError, ValueError, TypeError, RuntimeError) as e:
        raise ModelFileError(f"model file {path}: {data['type']} contents do not fit "
                             f"({type(e).__name__}: {e})") from e
    model.metadata = data["metadata"]
    return model


BUILTIN_PHYSICS = "physics"
BUILTIN_PHYSICS_ACCURATE = "physics-accurate"
BUILTIN_BOX2D = "box2d"


def load_forward_model(path: str):
    """Load ``path``: a model file, or a built-in physics model; raises ValueError with the reason.

    ``physics`` is the pybullet physics baseline with planning settings (time step 1/120 s,
    pusher at 0.4 m/s, 0.08 s settling, 10 solver iterations), about ten times faster than
    ``physics-accurate`` (PhysicsConfig's defaults: 1/240 s, 0.1 m/s, 0.3 s, 50) and 2.7 mm /
    2.3 degrees from it on average over the same random pushes (bench/RESULTS.md). MPPI makes
    T (L + 1) model calls per push, so only the planning settings are usable for it.

    ``box2d`` is the paper's MPPI-Box2D baseline (push_models.box2d_model): a planar Box2D push
    with the world's nominal box and friction numbers and nothing else (not an oracle); its cost
    is in bench/RESULTS.md. A box2d model fitted on data (push_train --model box2d) is a file.
    """
    if path == BUILTIN_BOX2D:
        from push_models.box2d_model import Box2DConfig, Box2DModel
        return Box2DModel(Box2DConfig.from_world_config())
    if path in (BUILTIN_PHYSICS, BUILTIN_PHYSICS_ACCURATE):
        from push_models.physics import PhysicsConfig, PhysicsModel
        if path == BUILTIN_PHYSICS_ACCURATE:
            return PhysicsModel(PhysicsConfig())
        return PhysicsModel(PhysicsConfig(time_step=1.0 / 120.0, pusher_speed=0.4,
                                          settle_time=0.08, solver_iterations=10))
    return load_model(path)

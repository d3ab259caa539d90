"""Safe files: classifiers as ``.npz`` of plain arrays (nothing is unpickled), atomic writes, checksums.

A step file ``step_<t>.npz`` holds the arrays of ``pi_t`` (``np.load(..., allow_pickle=False)``); its
manifest entry (written by :mod:`torchslam.runs`, which owns the run directory and its
``manifest.json``) holds the file name, its SHA-256 and the classifier's metadata. Every file is written
atomically (temporary file in the same directory, fsync, rename), so a killed run never leaves a
half-written file behind. Loading verifies the checksum and refuses a truncated or tampered file with a
one-line error.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import secrets
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .actor import SplineActor
from .bagging import BaggedClassifier
from .base import Classifier, ConstantClassifier
from .gated import GatedStep
from .mlp import MLPClassifier
from .network import NetworkStep
from .svm import SVMClassifier
from .value import ValueKernelRidge, ValueMLP

KINDS: dict[str, Any] = {
    "svm": SVMClassifier,
    "mlp": MLPClassifier,
    "value_mlp": ValueMLP,
    "value_krr": ValueKernelRidge,
    "constant": ConstantClassifier,
    "actor_mlp": SplineActor,
    "rl_mlp": NetworkStep,
}
# kinds whose from_arrays takes the device
ON_DEVICE = frozenset({"mlp", "value_mlp", "value_krr", "actor_mlp", "rl_mlp"})


class PolicyFileError(ValueError):
    """A policy directory or file that cannot be trusted (missing, truncated, tampered, unknown kind)."""


def _create_temp(path: Path) -> tuple[int, str]:
    """A new, empty temporary file beside ``path``, opened for writing, with the mode an ordinary file
    gets (``0o666`` less the umask; ``tempfile.mkstemp`` would make it ``0o600`` whatever the umask, so
    colleagues on a shared filesystem could not read a saved run)."""
    for _ in range(100):
        tmp = str(path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: no free temporary name beside it after 100 tries")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same directory, fsync and rename; the file's
    mode follows the umask, as ``open(path, "wb")`` would."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temp(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A deterministic ``.npz`` (fixed entry order and timestamps), readable by ``np.load``: the same
    arrays always give the same bytes, so a resumed run reproduces the checksums of an uninterrupted one."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            arr = np.ascontiguousarray(arrays[name])
            if arr.dtype == object:
                raise TypeError(f"{name}: object arrays are not allowed in policy files")
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, arr, allow_pickle=False)
    return buf.getvalue()


def npz_arrays(data: bytes) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` held in memory (the inverse of :func:`npz_bytes`; nothing unpickled)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def classifier_from_arrays(arrays: dict[str, np.ndarray], meta: dict[str, Any], device: str = "cpu"):
    """The classifier of a step file's ``arrays`` and metadata (``meta["kind"]`` in :data:`KINDS`, or a
    bagged ensemble, whose members' arrays are prefixed ``m<i>.``); ``KeyError`` / ``ValueError`` when
    they are missing or inconsistent."""
    kind = meta["kind"]
    if kind == BaggedClassifier.kind:
        members = []
        for i, m in enumerate(meta["members"]):
            if m.get("kind") not in KINDS:
                raise ValueError(f"member {i}: unknown classifier kind {m.get('kind')!r}")
            pre = f"m{i}."
            own = {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)}
            members.append(classifier_from_arrays(own, m, device))
        if not members:
            raise ValueError("a bagged ensemble without members")
        return BaggedClassifier.from_members(members, seed=int(meta["seed"]))
    if kind == GatedStep.kind:  # an actor and its reference, arrays prefixed "actor." / "reference."
        parts = {}
        for part in ("actor", "reference"):
            sub = meta[part]
            if sub.get("kind") not in KINDS and sub.get("kind") != BaggedClassifier.kind:
                raise ValueError(f"{part}: unknown classifier kind {sub.get('kind')!r}")
            pre = f"{part}."
            own = {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)}
            parts[part] = classifier_from_arrays(own, sub, device)
            if sub.get("input_width") is not None:
                parts[part].input_width = int(sub["input_width"])
        if not isinstance(parts["actor"], SplineActor):
            raise ValueError(
                f"actor: a gated step's actor must be an actor_mlp, got {meta['actor']['kind']!r}"
            )
        actions = torch.as_tensor(arrays["reference_actions"], device=device)
        residual = meta.get("residual", False)  # files before the residual mode hold none
        return GatedStep(parts["actor"], parts["reference"], actions, float(meta["max_bearing"]), residual)
    if kind not in KINDS:
        raise ValueError(f"unknown classifier kind {kind!r}")
    if kind in ON_DEVICE:
        return KINDS[kind].from_arrays(arrays, meta, device=device)
    return KINDS[kind].from_arrays(arrays, meta)


def save_step(policy_dir: Path, t: int, clf: Classifier) -> dict[str, Any]:
    """Write ``step_<t>.npz``; returns the manifest entry (file name, checksum, classifier metadata)."""
    arrays, meta = clf.to_arrays()
    if getattr(clf, "input_width", None) is not None:  # a step over the waypoints still to come
        meta = {**meta, "input_width": int(clf.input_width)}
    data = npz_bytes(arrays)
    name = f"step_{t}.npz"
    atomic_write_bytes(Path(policy_dir) / name, data)
    return {"file": name, "sha256": sha256(data), "classifier": meta}


def load_classifier(policy_dir: Path, entry: dict[str, Any], device: str = "cpu") -> Classifier:
    """Load and verify one step file described by its manifest ``entry``."""
    path = Path(policy_dir) / entry["file"]
    if not path.is_file():
        raise PolicyFileError(f"{path}: policy file missing")
    data = path.read_bytes()
    if sha256(data) != entry["sha256"]:
        raise PolicyFileError(f"{path}: checksum mismatch (truncated or modified since it was written)")
    try:
        arrays = npz_arrays(data)
    except Exception as e:  # a valid checksum makes this unlikely, but never trust a parser blindly
        raise PolicyFileError(f"{path}: not a readable npz file ({e})") from None
    meta = entry["classifier"]
    kind = meta.get("kind")
    if kind not in KINDS and kind not in (BaggedClassifier.kind, GatedStep.kind):
        raise PolicyFileError(f"{path}: unknown classifier kind {kind!r}")
    width = meta.get("input_width")
    if width is not None and not (isinstance(width, int) and width >= 2 and width % 2 == 0):
        raise PolicyFileError(f"{path}: input_width must be an even integer >= 2, got {width!r}")
    try:
        clf = classifier_from_arrays(arrays, meta, device)
    except (KeyError, ValueError) as e:  # arrays or metadata missing or inconsistent
        raise PolicyFileError(f"{path}: not a valid {kind} policy file ({e})") from None
    if width is not None:
        clf.input_width = width
    return clf

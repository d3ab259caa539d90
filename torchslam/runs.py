"""Run directories: create a training run, resume it, record its steps, complete it; open a checkpoint.

Layout of a PSDP run directory (the Hydra run directory of ``train/psdp.py``)::

    <run>/config.yaml              the resolved config, written once when the run is created
    <run>/policy/manifest.json     format, versions, action set, config, one entry per finished step
                                   (file name, SHA-256, classifier metadata, statistics), ``complete``
    <run>/policy/step_<t>.npz      pi_t (:mod:`torchslam.policy.io`: plain arrays, nothing unpickled)
    <run>/policy/data_<t>.npz      step t's features, values, hand values and labels (optional)
    <run>/policy/trainer_state.npz a gradient or PPO run's trainer state at its last checkpoint
    <run>/tb/                      TensorBoard events, one file per launch

Every file is written atomically (:func:`torchslam.policy.io.atomic_write_bytes`) and the manifest is
rewritten after each step, so a run killed at any moment can be resumed from its last finished step: the
steps run from ``t = T`` down to 1 and a resumed run redoes only the steps it has no entry for. Files are
deterministic, so a resumed run ends byte-identical to an uninterrupted one.

This module knows nothing of Hydra: configs are plain nested dicts, and the errors name paths and keys;
the scripts add the command-line option that fixes them.
"""

from __future__ import annotations

import csv
import io
import json
import resource
import shutil
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from . import __version__
from .gradient import TrainerState
from .policy import Classifier, Policy
from .policy.io import (
    PolicyFileError,
    atomic_write_bytes,
    atomic_write_json,
    load_classifier,
    npz_arrays,
    npz_bytes,
    save_step,
    sha256,
)

MANIFEST = "manifest.json"
FORMAT = 1  # manifest format version
# top-level config keys that may differ between a run and its resumption (they do not change the policy)
RESUME_FREE_KEYS = frozenset({"resume", "num_threads", "log_every_s", "example_episodes"})


class RunError(ValueError):
    """A run directory that cannot be used as asked; the message names the directory or the keys."""


class RunExistsError(RunError):
    """The directory already holds a run and resuming was not asked for (nothing was touched)."""


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a nested dict: ``flatten({"a": {"b": 1}}) == {"a.b": 1}`` (lists stay lists).

    >>> flatten({"psdp": {"m1": 10, "m2": 1}, "seed": 0})
    {'psdp.m1': 10, 'psdp.m2': 1, 'seed': 0}
    """
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def hparams(config: dict[str, Any]) -> dict[str, bool | int | float | str]:
    """The scalar values of a nested config under dotted keys (what TensorBoard's HParams plugin takes:
    lists become strings, ``None`` the string ``"None"``).

    >>> hparams({"psdp": {"m1": 10, "labels": "argmax"}, "filter": {"gate_prob": None, "std": [0.1, 0.2]}})
    {'psdp.m1': 10, 'psdp.labels': 'argmax', 'filter.gate_prob': 'None', 'filter.std': '[0.1, 0.2]'}
    """
    return {k: v if isinstance(v, (bool, int, float, str)) else str(v) for k, v in flatten(config).items()}


def is_given(key: str, given: Iterable[str]) -> bool:
    """Whether the dotted ``key`` is set by one of the command line's keys ``given`` (the key itself or a
    group above it).

    >>> is_given("psdp.m1", ["psdp"]), is_given("psdp.m1", ["psdp.m2"]), is_given("psdp.m10", ["psdp.m1"])
    (True, False, False)
    """
    return any(key == g or key.startswith(g + ".") for g in given)


def config_differences(
    saved: dict[str, Any], current: dict[str, Any], ignore: Iterable[str] = RESUME_FREE_KEYS
) -> list[str]:
    """Sorted dotted keys whose values differ between two configs, skipping keys under ``ignore``.

    >>> config_differences({"seed": 0, "psdp": {"m1": 10}}, {"seed": 0, "psdp": {"m1": 20}, "resume": True})
    ['psdp.m1']
    """
    a, b = flatten(saved), flatten(current)
    skip = set(ignore)
    return [
        k
        for k in sorted(set(a) | set(b))
        if k.split(".")[0] not in skip and a.get(k, "<absent>") != b.get(k, "<absent>")
    ]


def read_manifest(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """``(policy_dir, manifest)`` of a run directory (or of its ``policy/`` directory).

    Raises:
        PolicyFileError: no manifest, or one that is not valid JSON.
    """
    p = Path(path)
    policy_dir = p if (p / MANIFEST).is_file() else p / "policy"
    mpath = policy_dir / MANIFEST
    if not mpath.is_file():
        raise PolicyFileError(f"{mpath}: no policy manifest (is {path} a PSDP run directory?)")
    try:
        manifest = json.loads(mpath.read_text())
    except json.JSONDecodeError as e:
        raise PolicyFileError(f"{mpath}: not valid JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(manifest, dict):
        raise PolicyFileError(f"{mpath}: not a policy manifest (a JSON object is expected)")
    return policy_dir, manifest


def step_data(run_dir: str | Path) -> dict[int, dict[str, np.ndarray]]:
    """The saved training data of every step of a run (``policy/data_<t>.npz``, ``psdp.save_data=true``):
    ``{t: {"features": (m1, 2K), "values": (m1, A), "hand_values": (m1,), "labels": (m1,)}}``, each file
    verified against the SHA-256 in the manifest.

    Raises:
        PolicyFileError: no manifest, a step without data, or a data file missing, truncated or modified.
    """
    policy_dir, manifest = read_manifest(run_dir)
    out = {}
    for t, entry in sorted(manifest.get("steps", {}).items(), key=lambda kv: int(kv[0])):
        if "data" not in entry:
            raise PolicyFileError(
                f"{policy_dir}: step {t} has no saved data (train with psdp.save_data=true)"
            )
        path = policy_dir / entry["data"]["file"]
        if not path.is_file():
            raise PolicyFileError(f"{path}: data file missing")
        blob = path.read_bytes()
        if sha256(blob) != entry["data"]["sha256"]:
            raise PolicyFileError(f"{path}: checksum mismatch (truncated or modified since it was written)")
        out[int(t)] = npz_arrays(blob)
    return out


def _policy(policy_dir: Path, manifest: dict[str, Any], device: str, dtype: torch.dtype) -> Policy:
    """The complete policy a manifest describes (every step's file verified)."""
    try:
        steps = manifest.get("steps", {})
        horizon = int(manifest["horizon"])
        missing = [t for t in range(1, horizon + 1) if str(t) not in steps]
        if missing:
            raise PolicyFileError(f"{policy_dir}: steps {missing} of horizon {horizon} not trained yet")
        clfs = [load_classifier(policy_dir, steps[str(t)], device) for t in range(1, horizon + 1)]
        # (A, 3); a policy of continuous steps (torchslam.gradient) has no action set: (0, 3)
        actions = torch.tensor(manifest["actions"], dtype=dtype, device=device).reshape(-1, 3)
    except (KeyError, TypeError) as e:
        raise PolicyFileError(f"{policy_dir / MANIFEST}: incomplete manifest (missing {e})") from None
    return Policy(clfs, actions)


@dataclass(frozen=True)
class Checkpoint:
    """A finished training run, opened once: its manifest and its policy.

    Attributes:
        path: the run directory as given.
        policy_dir: its ``policy/`` directory.
        manifest: the parsed ``manifest.json``.
        policy: the non-stationary policy ``pi_1..pi_T``.
    """

    path: Path
    policy_dir: Path
    manifest: dict[str, Any]
    policy: Policy

    @classmethod
    def open(cls, path: str | Path, *, device: str = "cpu", dtype: torch.dtype = torch.float32) -> Checkpoint:
        """Read the manifest (once) and load and verify every step file.

        Raises:
            PolicyFileError: a missing, truncated or tampered file, or an unfinished run.
        """
        policy_dir, manifest = read_manifest(path)
        return cls(Path(path), policy_dir, manifest, _policy(policy_dir, manifest, device, dtype))

    @property
    def config(self) -> dict[str, Any] | None:
        """The training config (``None`` for a manifest without one)."""
        return self.manifest.get("config")

    @property
    def training_seed(self) -> int | None:
        return (self.config or {}).get("seed")

    def describe(self) -> dict[str, Any]:
        """What an evaluation records of this checkpoint (``metrics.json``, ``sides``)."""
        return {
            "controller": "learned",
            "checkpoint": str(self.path),
            "policy_dir": str(self.policy_dir),
            "policy": self.manifest.get("policy"),
            "horizon": self.policy.horizon,
            "num_actions": int(self.policy.actions.shape[0]),
            "complete": self.manifest.get("complete"),
        }


def load_policy(run_dir: str | Path, device: str = "cpu", dtype: torch.dtype = torch.float32) -> Policy:
    """The learned policy of a PSDP run directory (or of its ``policy/``): ``policy.act(t, pose, waypoints)``."""
    return Checkpoint.open(run_dir, device=device, dtype=dtype).policy


def discard_unused(run_dir: str | Path) -> bool:
    """Remove ``run_dir`` if it holds nothing but what Hydra wrote at launch (``.hydra/`` and ``*.log``
    files): a launch refused before any work leaves no empty run directory behind. Anything else in it
    (a run, an evaluation, a file of the user's) keeps it untouched. Returns whether it was removed."""
    root = Path(run_dir)
    if not root.is_dir():
        return False
    entries = list(root.iterdir())
    if any(
        not (e.name == ".hydra" and e.is_dir()) and not (e.suffix == ".log" and e.is_file()) for e in entries
    ):
        return False
    shutil.rmtree(root)
    return True


EVALUATION_FILES = ("metrics.json", "trials.npz", "summary.png", "example_trial.png")


def check_evaluation_dir(run_dir: str | Path, *, overwrite: bool) -> None:
    """Refuse to write an evaluation into a directory that holds one, unless ``overwrite``.

    Raises:
        RunExistsError: ``run_dir`` holds a file of :data:`EVALUATION_FILES` (nothing is touched).
    """
    found = [f for f in EVALUATION_FILES if (Path(run_dir) / f).exists()]
    if found and not overwrite:
        raise RunExistsError(
            f"{run_dir} already holds an evaluation ({', '.join(found)}; nothing was overwritten)"
        )


def policy_header(policy: str, horizon: int, actions: torch.Tensor) -> dict[str, Any]:
    """The manifest fields that say what the policy files mean (``header`` of :meth:`TrainingRun.open`)."""
    return {
        "horizon": int(horizon),
        "policy": policy,
        "features": "robot-frame polar coordinates of the next K=horizon waypoints: [r_1 (m), b_1 (rad), ...]",
        "num_actions": int(actions.shape[0]),
        "actions": actions.tolist(),
        "action_layout": "[s_0 (start tangent / D), alpha (arrival heading - start-goal bearing, rad), "
        "s_1 (end tangent / D)]",
    }


class TrainingRun:
    """A PSDP run directory being written (module docstring). Create or resume it with :meth:`open`.

    Attributes:
        root: the run directory.
        policy_dir: ``root / "policy"``.
        manifest: the manifest as last written.
        learned: the classifiers ``pi_{t+1..T}`` of the steps already finished (empty for a new run).
        resumed: the directory held a run before this launch.
    """

    def __init__(
        self, root: Path, manifest: dict[str, Any], learned: list[Classifier], resumed: bool
    ) -> None:
        self.root, self.policy_dir = Path(root), Path(root) / "policy"
        self.manifest, self.learned, self.resumed = manifest, learned, resumed

    @classmethod
    def open(
        cls,
        root: str | Path,
        *,
        config: dict[str, Any],
        header: dict[str, Any],
        resume: bool,
        config_text: str | None = None,
        device: str = "cpu",
        given: Iterable[str] = (),
    ) -> TrainingRun:
        """A new run in ``root``, or the run already there when ``resume`` is true.

        Args:
            config: the resolved config (plain nested dict); stored in the manifest and compared on resume.
            header: manifest fields of a new run (``horizon``, ``policy``, ``actions``, ...); ``horizon``
                is required.
            resume: continue a run found in ``root`` from its last finished step.
            config_text: written to ``config.yaml`` for a new run (e.g. the YAML of the config).
            device: where the finished steps' classifiers are loaded.
            given: the keys set on the command line (dotted; a group name covers its keys). A key the saved
                run predates (absent from its config, added to the schema since) is accepted on resume only
                when given: the command line says what that run did, since a new key's default need not.

        Raises:
            RunExistsError: ``root`` holds a run and ``resume`` is false (nothing is touched).
            RunError: the saved config differs from ``config`` outside :data:`RESUME_FREE_KEYS`.
            PolicyFileError: a finished step's file is missing or tampered.
        """
        root = Path(root)
        policy_dir = root / "policy"
        if not (policy_dir / MANIFEST).exists():
            if config_text is not None:
                atomic_write_bytes(root / "config.yaml", config_text.encode())
            manifest = {
                "format": FORMAT,
                "torchslam_version": __version__,
                "torch_version": torch.__version__,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                **header,
                "config": config,
                "steps": {},
                "complete": False,
            }
            atomic_write_json(policy_dir / MANIFEST, manifest)
            return cls(root, manifest, [], resumed=False)
        if not resume:
            raise RunExistsError(f"{root} already holds a PSDP run (nothing was overwritten)")
        _, manifest = read_manifest(root)
        a, b = flatten(manifest["config"]), flatten(config)
        stated = tuple(given)
        diff = [
            k for k in config_differences(manifest["config"], config) if k in a or not is_given(k, stated)
        ]
        if diff:
            shown = ", ".join(
                f"{k} (saved {a[k]!r}, now {b.get(k)!r})"
                if k in a
                else f"{k} (absent from the saved run, which predates it; now {b.get(k)!r}: set {k}= on the "
                "command line to say what that run did)"
                for k in diff[:6]
            )
            raise RunError(f"config differs from the saved run in {len(diff)} key(s): {shown}")
        done, learned = [], []
        for t in range(int(manifest["horizon"]), 0, -1):  # finished steps run from T downwards
            if str(t) not in manifest["steps"]:
                break
            learned.insert(0, load_classifier(policy_dir, manifest["steps"][str(t)], device))
            done.append(t)
        manifest["steps"] = {str(t): manifest["steps"][str(t)] for t in done}  # a partial step is redone
        if not manifest.get("complete"):
            manifest["resumed"] = manifest.get("resumed", []) + [time.strftime("%Y-%m-%dT%H:%M:%S%z")]
        return cls(root, manifest, learned, resumed=True)

    @property
    def horizon(self) -> int:
        return int(self.manifest["horizon"])

    def describe(self) -> str:
        """One line: what this launch does."""
        if self.complete:
            return f"{self.root}: the run is already complete ({self.horizon} steps); nothing to do"
        if self.resumed:
            done = sorted(map(int, self.manifest["steps"]))
            return f"resuming {self.root}: steps {done} already done, continuing at t={self.next_step}"
        m = self.manifest
        return f"PSDP horizon={self.horizon} policy={m['policy']} actions={m['num_actions']} -> {self.root}"

    @property
    def complete(self) -> bool:
        return bool(self.manifest.get("complete"))

    @property
    def next_step(self) -> int:
        """The step ``t`` trained next (0 when every step is finished)."""
        return self.horizon - len(self.learned)

    def record_step(
        self,
        t: int,
        clf: Classifier,
        stats: dict[str, Any],
        data: dict[str, np.ndarray] | None = None,
    ) -> dict[str, Any]:
        """Write ``pi_t`` (and its training ``data``), then the manifest entry with ``stats``; returns it."""
        entry = save_step(self.policy_dir, t, clf)
        if data is not None:
            blob = npz_bytes(data)
            atomic_write_bytes(self.policy_dir / f"data_{t}.npz", blob)
            entry["data"] = {"file": f"data_{t}.npz", "sha256": sha256(blob)}
        entry.update(stats)
        self.manifest["steps"][str(t)] = entry
        atomic_write_json(self.policy_dir / MANIFEST, self.manifest)
        return entry

    def trainer_state(self) -> bytes | None:
        """The trainer state of a resumed run as written by :meth:`record_trainer_state` (checksum
        verified), or ``None`` for a new run or one that has none yet.

        Raises:
            PolicyFileError: the file is missing or was modified since it was written.
        """
        entry = self.manifest.get("trainer_state")
        if not self.resumed or entry is None:
            return None
        path = self.policy_dir / entry["file"]
        blob = path.read_bytes() if path.is_file() else b""
        if sha256(blob) != entry["sha256"]:
            raise PolicyFileError(f"{path}: trainer state missing or modified since it was written")
        return blob

    def record_trainer_state(self, file: str, blob: bytes, *, simulated_legs: int, **entry: Any) -> None:
        """Write a trainer state ``blob`` to ``policy/<file>``, then the manifest with its entry
        (``file``, ``sha256``, ``entry``) and the run's ``simulated_legs`` so far."""
        atomic_write_bytes(self.policy_dir / file, blob)
        self.manifest["trainer_state"] = {"file": file, "sha256": sha256(blob), **entry}
        self.manifest["simulated_legs"] = int(simulated_legs)
        atomic_write_json(self.policy_dir / MANIFEST, self.manifest)

    def finish(self, wall_seconds: float) -> None:
        """Mark the run complete, adding this launch's wall time and the peak resident memory."""
        m = self.manifest
        m["complete"] = True
        m["wall_seconds"] = m.get("wall_seconds", 0.0) + wall_seconds
        # peak resident memory of this process (Linux: KiB), the largest over the launches of a run
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        m["peak_rss_mib"] = max(m.get("peak_rss_mib", 0.0), rss)
        atomic_write_json(self.policy_dir / MANIFEST, m)


# the gradient learner's trainer state as plain arrays ------------------------------------------------
def state_arrays(state: TrainerState) -> dict[str, np.ndarray]:
    """A gradient run's :class:`~torchslam.gradient.TrainerState` as plain named arrays (for
    ``policy/trainer_state.npz``; nothing pickled)."""
    out: dict[str, np.ndarray] = {
        "iteration": np.array([state.iteration]),
        "best_value": np.array([state.best_value]),
    }
    for t, sd in enumerate(state.actors):
        out.update({f"actor{t}.{k}": v.detach().double().cpu().numpy() for k, v in sd.items()})
    for t, sd in enumerate(state.best_actors or []):
        out.update({f"best{t}.{k}": v.detach().double().cpu().numpy() for k, v in sd.items()})
    for i, st in state.optimizer["state"].items():
        out.update({f"adam{i}.{k}": torch.as_tensor(v).double().cpu().numpy() for k, v in st.items()})
    return out


def state_from_arrays(arrays: dict[str, np.ndarray], horizon: int) -> TrainerState:
    """The inverse of :func:`state_arrays` (the optimizer's ``param_groups`` are rebuilt by the trainer)."""

    def group(prefix: str) -> list[dict[str, Tensor]]:
        return [
            {
                k[len(f"{prefix}{t}.") :]: torch.as_tensor(v)
                for k, v in arrays.items()
                if k.startswith(f"{prefix}{t}.")
            }
            for t in range(horizon)
        ]

    adam: dict[int, dict[str, Tensor]] = {}
    for k, v in arrays.items():
        if k.startswith("adam"):
            i, name = k[4:].split(".", 1)
            adam.setdefault(int(i), {})[name] = torch.as_tensor(v)
    best = group("best")
    return TrainerState(
        int(arrays["iteration"][0]),
        group("actor"),
        {"state": adam},
        float(arrays["best_value"][0]),
        best if best and all(best) else None,
    )


# sweeps: the job directories of a multirun ------------------------------------------------------------
EVAL_METRICS = ("win_rate.pose_trace", "win_rate.map_trace", "win_rate.map_sse")
STEP_KEYS = ("cv_accuracy", "cv_value_policy_mean", "cv_policy_beats_hand_fraction", "value_policy_mean")
STEP_KEYS += ("value_hand_mean",)


def job_row(job: Path) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """``(config, results)`` of one job directory (flat dotted keys): an evaluation's ``metrics.json``
    (win rates, every side's means) or a training run's manifest (per step: cross-validated accuracy,
    value and win fraction; wall time); ``None`` for another directory."""
    if (job / "metrics.json").is_file():
        m = json.loads((job / "metrics.json").read_text())
        config = flatten({**m["config"]["effective"], "eval": m["config"]["evaluation"].get("eval", {})})
        config["checkpoint"] = m["config"]["evaluation"].get("checkpoint")
        results = {f"win_rate.{k}": v for k, v in m["win_rate"].items()}
        for side in ("rl", "baseline", "hand"):
            if side in m:
                results.update({f"{side}.{k}": m[side][k] for k in ("pose_trace", "map_trace", "map_sse")})
        return config, results
    if (job / "policy" / MANIFEST).is_file():
        m = json.loads((job / "policy" / MANIFEST).read_text())
        results = {f"step_{t}.{k}": s.get(k) for t, s in sorted(m["steps"].items()) for k in STEP_KEYS}
        results.update(complete=m.get("complete"), wall_seconds=m.get("wall_seconds"))
        return flatten(m["config"]), results
    return None


def sweep_rows(sweep: str | Path) -> tuple[list[dict[str, Any]], list[str]]:
    """One row per job directory of a multirun, in job order: ``job``, the config keys that differ
    between the jobs (returned as the second value), and the job's results (:func:`job_row`)."""

    def order(p: Path) -> tuple[float, str]:
        head = p.name.split("_")[0]
        return (int(head) if head.isdigit() else float("inf"), p.name)

    jobs = []
    for job in sorted((p for p in Path(sweep).iterdir() if p.is_dir()), key=order):
        found = job_row(job)
        if found is not None:
            jobs.append((job.name, *found))
    keys = sorted({k for _, conf, _ in jobs for k in conf})
    swept = [k for k in keys if len({json.dumps(conf.get(k), default=str) for _, conf, _ in jobs}) > 1]
    return [{"job": name, **{k: conf.get(k) for k in swept}, **res} for name, conf, res in jobs], swept


def to_csv(rows: list[dict[str, Any]]) -> str:
    """The rows as CSV (the union of their keys as columns)."""
    cols = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def sweep_table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """The rows' ``columns`` as Markdown."""

    def fmt(v: Any) -> str:
        return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    lines = ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    return "\n".join(lines + ["| " + " | ".join(fmt(r.get(k)) for k in columns) + " |" for r in rows])


def run_legs(manifest: Mapping[str, Any]) -> int:
    """Legs simulated by a finished training run: a gradient or PPO run's own count
    (``simulated_legs``, a warm start's included: ``init_from`` or ``init_policy``), or PSDP's ``sum_t m1 (m2 (A + 1) (T - t + 1) + w_t)``
    (``A`` actions and the hand controller valued from ``m1`` states, ``m2`` draws, for ``T - t + 1``
    legs; ``w_t`` the hand warm-up legs of step ``t``)."""
    if "simulated_legs" in manifest:
        src = manifest.get("init_from") or manifest.get("init_policy") or {}
        return int(manifest["simulated_legs"]) + int(src.get("simulated_legs") or 0)
    p, T = manifest["config"]["psdp"], int(manifest["horizon"])
    warm = {"none": 0, "hand": 1}[p.get("warmup", "none")]
    extra = int(p.get("warmup_extra", 0))
    return sum(
        p["m1"] * (p["m2"] * (p["num_actions"] + 1) * (T - t + 1) + warm * (t - 1) + extra)
        for t in range(1, T + 1)
    )

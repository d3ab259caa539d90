#!/usr/bin/env python
"""Fig. 1 / claim C3: how the learned path shape depends on the rotation-to-translation noise ratio.

Three stages, each a Hydra multirun of the real scripts (``dry_run=true`` prints the commands only):

    python train/sweep_c3.py stage=train    dir=logs/paper/c3     # one one-step policy per noise setting
    python train/sweep_c3.py stage=evaluate dir=logs/paper/c3     # each checkpoint vs hand, its own noise
    python train/sweep_c3.py stage=collect  dir=logs/paper/c3 out=docs/figures/c3.png
    python train/sweep_c3.py stage=all      dir=logs/paper/c3 out=docs/figures/c3.png

``train`` runs ``train/psdp.py -m experiment=paper_one_step noise.sigma_theta=...`` (and
``noise.sigma_trans=...`` when ``sigma_trans`` is set; by default the training world's own value)
into ``<dir>/train/<job>``; ``evaluate`` runs ``train/evaluate.py -m eval_experiment=c3
checkpoint=<dir>/train/0,<dir>/train/1,...`` into ``<dir>/eval/<job>`` (the noise of every evaluation is
inherited from its checkpoint); ``collect`` reads ``<dir>/eval/*/metrics.json`` and plots
``path_length_ratio`` and ``max_abs_turn_rad`` of the learned policy and the hand controller against
``sigma_theta / sigma_trans``, and prints them as a Markdown table. The paper's claim: high rotation noise
gives curved learned paths (ratio and turn far from the hand controller's), low rotation noise gives
paths close to the distance-optimal one.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import hydra
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli, tools
from torchslam.config.tools import SweepC3Config

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("train", "evaluate", "collect", "all")
tools.register()


def train_command(c: SweepC3Config, root: Path) -> list[str]:
    return [
        sys.executable,
        str(ROOT / "train" / "psdp.py"),
        "-m",
        f"experiment={c.train_preset}",
        f"noise.sigma_theta={c.sigma_theta}",
        *([] if c.sigma_trans is None else [f"noise.sigma_trans={c.sigma_trans}"]),
        f"hydra.sweep.dir={root / 'train'}",
        "hydra.sweep.subdir=${hydra.job.num}",
        *c.train_args,
    ]


def checkpoints(c: SweepC3Config, root: Path) -> list[Path]:
    found = sorted(
        (p.parent.parent for p in (root / "train").glob("*/policy/manifest.json")),
        key=lambda p: (len(p.name), p.name),
    )
    if not found and not c.dry_run:
        raise build.ConfigError(f"dir: no trained checkpoints under {root / 'train'} (run stage=train)")
    return found


def eval_command(c: SweepC3Config, root: Path) -> list[str]:
    ckpts = checkpoints(c, root) or [root / "train" / "<job>"]
    bad = [str(p) for p in ckpts if "," in str(p)]
    if bad:
        raise build.ConfigError(f"dir: checkpoint paths must not contain ',', got {bad[0]}")
    return [
        sys.executable,
        str(ROOT / "train" / "evaluate.py"),
        "-m",
        "eval_experiment=c3",
        "checkpoint=" + ",".join(str(p) for p in ckpts),
        f"seed={c.seed}",
        f"hydra.sweep.dir={root / 'eval'}",
        "hydra.sweep.subdir=${hydra.job.num}",
        *c.eval_args,
    ]


def launch(cmd: list[str], dry: bool) -> None:
    print(" ".join(f"'{a}'" if "$" in a else a for a in cmd))
    sys.stdout.flush()
    if not dry:
        r = subprocess.run(cmd, cwd=ROOT)
        if r.returncode != 0:
            raise SystemExit(r.returncode)


def _get(side: dict, key: str) -> str:
    """``side[key]`` to 3 decimals, or ``-`` for an evaluation written before the key existed."""
    return f"{side[key]:.3f}" if key in side else "-"


def table(rows: list[dict]) -> str:
    """The sweep's evaluations as Markdown, by noise."""
    lines = [
        "| sigma_theta | sigma_trans | ratio | rl path ratio | hand path ratio | rl max turn [rad] | "
        "hand max turn [rad] | rl turn per m [rad/m] | hand turn per m [rad/m] | win pose | trials |",
        "|" + " --- |" * 11,
    ]
    for r in rows:
        n = r["config"]["effective"]["noise"]
        rl, hand = r["rl"], r["hand"]
        lines.append(
            f"| {n['sigma_theta']:g} | {n['sigma_trans']:g} | {n['sigma_theta'] / n['sigma_trans']:.3g} | "
            f"{rl['path_length_ratio']:.4f} +- {rl['sem']['path_length_ratio']:.2g} | "
            f"{hand['path_length_ratio']:.4f} | {rl['max_abs_turn_rad']:.3f} +- "
            f"{rl['sem']['max_abs_turn_rad']:.2g} | {hand['max_abs_turn_rad']:.3f} | "
            f"{_get(rl, 'turn_per_m')} | {_get(hand, 'turn_per_m')} | "
            f"{r['win_rate']['pose_trace']:.3f} | {r['trials']} |"
        )
    return "\n".join(lines)


def collect(c: SweepC3Config, root: Path) -> list[dict]:
    """Every ``<dir>/eval/*/metrics.json``, sorted by noise; prints the table, draws ``out``."""
    rows = [json.loads(p.read_text()) for p in sorted((root / "eval").glob("*/metrics.json"))]
    if not rows:
        raise build.ConfigError(f"dir: no */metrics.json under {root / 'eval'} (run stage=evaluate)")
    rows.sort(
        key=lambda r: (
            r["config"]["effective"]["noise"]["sigma_trans"],
            r["config"]["effective"]["noise"]["sigma_theta"],
        )
    )
    print(table(rows))
    if c.out is not None:
        from torchslam.plotting.evaluation import plot_noise_sweep

        out = Path(to_absolute_path(c.out))
        out.parent.mkdir(parents=True, exist_ok=True)
        plot_noise_sweep(rows).savefig(out, dpi=c.dpi)
        print(f"wrote {out}")
    return rows


def sweep(cfg: DictConfig) -> None:
    """Run the stages ``cfg.stage`` asks for."""
    c: SweepC3Config = OmegaConf.to_object(cfg)
    if c.stage not in STAGES:
        raise build.ConfigError(f"stage: must be one of {', '.join(STAGES)}, got {c.stage}")
    root = Path(to_absolute_path(c.dir)).resolve()
    if c.stage in ("train", "all"):
        launch(train_command(c, root), c.dry_run)
    if c.stage in ("evaluate", "all"):
        launch(eval_command(c, root), c.dry_run)
    if c.stage in ("collect", "all") and not c.dry_run:
        collect(c, root)


@hydra.main(version_base="1.3", config_path="../conf", config_name="sweep_c3")
def main(cfg: DictConfig) -> None:
    with cli.one_line_errors():
        sweep(cfg)


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "sweep_c3")
    main()

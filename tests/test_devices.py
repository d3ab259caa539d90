"""Device plumbing (``device=cuda`` of PSDP, the gradient actor, evaluation; the benchmarks' --device):
without CUDA a request is refused in one line and the CPU-only kernels keep off other devices; with CUDA
(skipped cleanly here otherwise) a tiny run on the GPU gives the CPU's result."""

import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from torchslam import MotionModel, RangeBearingSensor, initial_belief, leg_pass
from torchslam.config import build
from torchslam.noise import GroupedNoise
from torchslam.rollout import Simulator

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="no CUDA on this machine: the CPU paths are tested")


@pytest.mark.skipif(CUDA, reason="machine has CUDA")
@pytest.mark.parametrize(
    "config, make",
    [
        ("psdp", lambda cfg: build.Training(OmegaConf.to_object(cfg))),
        ("gradient", lambda cfg: build.GradientTraining(OmegaConf.to_object(cfg))),
        ("evaluate", build.Evaluation),
    ],
)
def test_cuda_without_cuda_is_refused_in_one_line(config, make, compose_config):
    with pytest.raises(build.ConfigError, match="^device: cuda requested but CUDA is not available") as e:
        make(compose_config(config, ["device=cuda", *(["checkpoint=hand"] if config == "evaluate" else [])]))
    assert "\n" not in str(e.value)


def test_leg_pass_stays_on_the_cpu():
    """The compiled pass never takes tensors of another device (here ``meta``, which any machine has)."""
    sim = Simulator(MotionModel(), RangeBearingSensor())
    pose = torch.zeros(2, 3, dtype=torch.float64)
    bel = initial_belief(pose, 1e-4 * torch.eye(3, dtype=torch.float64), 3)
    noise = GroupedNoise.independent(2, 0)
    cpu = (pose, bel.mean, bel.cov, torch.zeros(2, 3, 2, dtype=torch.float64), torch.ones(2, 2).double())
    meta = tuple(t.to("meta") for t in cpu)
    assert not leg_pass.applies(sim, meta, noise, None, False)
    assert leg_pass.applies(sim, cpu, noise, None, False) == (leg_pass.csrc.leg_extension() is not None)


@needs_cuda
def test_tiny_psdp_run_on_cuda_equals_the_cpu_one(tmp_path, compose_config):
    from train.psdp import train

    tiny = ["psdp.m1=12", "psdp.num_actions=6", "horizon=2", "psdp.cv_folds=2", "example_episodes=0"]
    out = {}
    for dev in ("cpu", "cuda"):
        train(compose_config("psdp", [*tiny, "dtype=float64", f"device={dev}"]), tmp_path / dev)
        steps = json.loads((tmp_path / dev / "policy" / "manifest.json").read_text())["steps"]
        out[dev] = {t: np.load(tmp_path / dev / "policy" / st["data"]["file"]) for t, st in steps.items()}
    for t in out["cpu"]:
        np.testing.assert_array_equal(out["cuda"][t]["labels"], out["cpu"][t]["labels"])
        np.testing.assert_allclose(out["cuda"][t]["values"], out["cpu"][t]["values"], rtol=1e-8, atol=1e-9)


@needs_cuda
def test_leg_on_cuda_equals_the_cpu_leg():
    B, L = 16, 6
    g = torch.Generator().manual_seed(0)
    pose = torch.rand(B, 3, generator=g, dtype=torch.float64) * torch.tensor([10.0, 10.0, 1.0]).double()
    goal = pose[:, :2] + 4.0
    lms = torch.rand(B, L, 2, generator=g, dtype=torch.float64) * 15.0
    bel = initial_belief(pose, 1e-4 * torch.eye(3, dtype=torch.float64), L)
    res = {}
    for dev in ("cpu", "cuda"):
        sim = Simulator(MotionModel(), RangeBearingSensor()).to(dev)
        to = lambda x, dev=dev: x.to(dev)  # noqa: E731
        noise = GroupedNoise(torch.arange(B, device=dev), torch.Generator().manual_seed(1), B)
        res[dev] = sim.leg(
            true_pose=to(pose),
            belief=type(bel)(*(to(x) for x in bel)),
            landmarks=to(lms),
            goal=to(goal),
            action=None,
            noise=noise,
        )
    assert torch.equal(res["cuda"].steps.cpu(), res["cpu"].steps)
    torch.testing.assert_close(res["cuda"].pose_trace.cpu(), res["cpu"].pose_trace, rtol=1e-9, atol=1e-12)

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from torchslam.config import sim

CONF = Path(__file__).resolve().parents[1] / "conf"


@pytest.fixture(scope="module")
def groups():
    sim.register()
    cs = ConfigStore.instance()
    cs.store(name="_test_sim", node={"defaults": [{g: "default"} for g in sim.GROUPS] + ["_self_"]})
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="_test_sim")


def test_every_sim_group_composes_and_matches_schema_defaults(groups):
    for name, schema in sim.GROUPS.items():
        got = OmegaConf.to_container(groups[name])
        want = OmegaConf.to_container(OmegaConf.structured(schema))
        assert got == want, f"conf/{name}/default.yaml drifted from {schema.__name__}"


def test_build_simulator_and_helpers(groups):
    cfg = OmegaConf.to_object(groups)
    s = sim.build_simulator(
        world=cfg["world"],
        noise=cfg["noise"],
        sensor=cfg["sensor"],
        controller=cfg["controller"],
        filter=cfg["filter"],
    )
    assert s.max_steps == 400 and float(s.motion.sigma_theta) == 0.3
    assert sim.action_set(cfg["actions"], 160).shape == (160, 3)
    torch.testing.assert_close(
        sim.initial_pose_cov(cfg["filter"]).diagonal(),
        torch.tensor([0.01, 0.01, 0.0025], dtype=torch.float64),
    )


def test_mistyped_key_and_bad_values_fail_with_field_name(groups):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        with pytest.raises(Exception, match="sigma_thetta"):
            compose(config_name="_test_sim", overrides=["noise.sigma_thetta=0.1"])
    cfg = OmegaConf.to_object(groups)
    cfg["noise"].sigma_theta = float("nan")
    with pytest.raises(ValueError, match="sigma_theta"):
        sim.build_simulator(
            world=cfg["world"],
            noise=cfg["noise"],
            sensor=cfg["sensor"],
            controller=cfg["controller"],
            filter=cfg["filter"],
        )
    cfg = OmegaConf.to_object(groups)
    cfg["world"].min_travel = 30.0
    with pytest.raises(ValueError, match="world.min_travel"):
        sim.build_simulator(
            world=cfg["world"],
            noise=cfg["noise"],
            sensor=cfg["sensor"],
            controller=cfg["controller"],
            filter=cfg["filter"],
        )


def test_build_simulator_reads_filter_update_from_a_dictconfig(groups):
    # on a DictConfig, ``filter.update`` is the mapping's own method: the key must be read by item
    cfg = OmegaConf.merge(groups, {"filter": {"update": "joint"}})
    s = sim.build_simulator(
        world=cfg.world, noise=cfg.noise, sensor=cfg.sensor, controller=cfg.controller, filter=cfg.filter
    )
    assert s.ekf.update_mode == "joint"
    with pytest.raises(ValueError, match="filter.update.*stacked"):
        bad = OmegaConf.merge(groups, {"filter": {"update": "stacked"}})
        sim.build_simulator(
            world=bad.world, noise=bad.noise, sensor=bad.sensor, controller=bad.controller, filter=bad.filter
        )

"""torchslam.config: every group composes, the build functions make library objects, and every bad value is
refused before any work with one line that names its config key (in-process: compose + build)."""

from pathlib import Path

import pytest
import torch
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from torchslam.config import build, cli, sim
from torchslam.config import evaluate as eval_schema
from torchslam.config.psdp import MLPPolicyConfig, SVMPolicyConfig
from torchslam.motion import MotionModel
from torchslam.world import WorldSettings


@pytest.fixture(scope="module")
def groups():
    from hydra import compose, initialize_config_dir

    sim.register()
    cs = ConfigStore.instance()
    cs.store(name="_test_sim", node={"defaults": [{g: "default"} for g in sim.GROUPS] + ["_self_"]})
    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        return compose(config_name="_test_sim")


def test_every_sim_group_composes_and_matches_schema_defaults(groups):
    for name, schema in sim.GROUPS.items():
        got = OmegaConf.to_container(groups[name])
        want = OmegaConf.to_container(OmegaConf.structured(schema))
        assert got == want, f"conf/{name}/default.yaml drifted from {schema.__name__}"


def test_build_functions_make_library_objects(groups):
    cfg = OmegaConf.to_object(groups)
    s = build.simulator(**{g: cfg[g] for g in ("noise", "sensor", "controller", "filter")})
    assert s.max_steps == 400 and float(s.motion.sigma_theta) == 0.3
    # ControllerParams from the controller group's fields of the same names (generic)
    assert s.params.lookahead == cfg["controller"].lookahead and s.params.hand_turn == "rate"
    assert build.actions(cfg["actions"], 160).shape == (160, 3)
    torch.testing.assert_close(
        build.pose_cov(cfg["filter"]).diagonal(), torch.tensor([0.01, 0.01, 0.0025], dtype=torch.float64)
    )
    assert build.world_settings(cfg["world"]) == WorldSettings()


def test_library_errors_gain_the_key_path():
    # the library names its own parameter; the config layer adds the key path (also inside the message)
    with pytest.raises(ValueError, match=r"^sigma_trans: must be finite and >= 0, got inf$"):
        MotionModel(float("inf"), 0.3)
    with pytest.raises(build.ConfigError, match=r"^noise\.sigma_trans: must be finite and >= 0, got inf$"):
        build.motion_model(sim.NoiseConfig(sigma_trans=float("inf")))
    with pytest.raises(
        build.ConfigError, match=r"^world\.max_travel: .* >= world\.min_travel=40\.0, got 15\.0$"
    ):
        build.world_settings(sim.WorldConfig(min_travel=40.0))
    with pytest.raises(build.ConfigError, match=r"^x\.y: nope$"):
        with build.keys("x"):
            raise ValueError("y: nope")
    with pytest.raises(build.ConfigError, match=r"^grp: a message without a parameter$"):
        with build.keys("grp"):
            raise ValueError("a message without a parameter")


# the training config (conf/psdp.yaml) ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["psdp.m1=-5"], "psdp.m1: must be an integer >= 1, got -5"),
        (["psdp.m2=0"], "psdp.m2: must be an integer >= 1, got 0"),
        (["psdp.num_actions=0"], "psdp.num_actions: must be >= 1, got 0"),
        (["psdp.chunk_size=-3"], "psdp.chunk_size: must be an integer >= 1, got -3"),
        (["psdp.cv_folds=1"], "psdp.cv_folds: must be 0 or an integer >= 2, got 1"),
        (["psdp.labels=best"], "psdp.labels: must be one of ('argmax', 'smoothed'), got 'best'"),
        (["psdp.warmup=policy"], "psdp.warmup: must be one of"),
        (["psdp.warmup_extra=-2"], "psdp.warmup_extra: must be an integer >= 0, got -2"),
        (["psdp.features=future"], "psdp.features: must be one of ('all', 'remaining'), got 'future'"),
        (["psdp.waypoint_stream=x"], "psdp.waypoint_stream: must be one of ('keyed', 'leg'), got 'x'"),
        (["psdp.search_folds=1"], "psdp.search_folds: must be an integer >= 2, got 1"),
        (["policy.search.C=[0.5,-1]"], "policy.search.C: every value must be a number > 0, got [0.5, -1.0]"),
        (["+policy.search.degree=[2]"], "policy.search: svm has no parameter 'degree' to search"),
        (["horizon=0"], "horizon: must be an integer >= 1, got 0"),
        (["reward.metric=max"], "reward.metric: must be 'trace' or 'det', got 'max'"),
        (["noise.sigma_theta=nan"], "noise.sigma_theta: must be finite and >= 0, got nan"),
        (["noise.sigma_trans=inf"], "noise.sigma_trans: must be finite and >= 0, got inf"),
        (["noise.sigma_theta=-0.1"], "noise.sigma_theta: must be finite and >= 0, got -0.1"),
        (["sensor.sigma_range=0"], "sensor.sigma_range: must be finite and > 0"),
        (["sensor.min_range=11"], "sensor.min_range: must be <= sensor.max_range=10.0, got 11.0"),
        (
            ["sensor.noise_model=relative"],
            "sensor.noise_model: must be one of 'constant', 'proportional', got 'relative'",
        ),
        (["world.min_travel=40"], "world.max_travel: must be finite, > 0 and >= world.min_travel=40.0"),
        (["world.min_travel=30", "world.max_travel=40"], "world.min_travel: 30.0 m cannot fit"),
        (["world.num_landmarks=-1"], "world.num_landmarks: must be an integer >= 0, got -1"),
        (["world.start_margin=20"], "world.start_margin: must be in [0, size/2)"),
        (["controller.max_steps=0"], "controller.max_steps: must be >= 1, got 0"),
        (["controller.kp=-1"], "controller.kp: must be finite and >= 0, got -1.0"),
        (["controller.hand_turn=spin"], "controller.hand_turn: must be one of 'rate', 'single', got 'spin'"),
        (["filter.update=stacked"], "filter.update: must be one of 'sequential', 'joint', got 'stacked'"),
        (["filter.gate_prob=2"], "filter.gate_prob: must be in (0, 1) or None, got 2.0"),
        (["filter.initial_pose_std=[0.1,0.1]"], "filter.initial_pose_std: need three finite values >= 0"),
        (["actions.start_scale=[0,1]"], "actions.start_scale: low must be > 0, got 0.0"),
        (["policy.C=0"], "policy.C: must be > 0, got 0.0"),
        (["policy=mlp", "policy.epochs=0"], "policy.epochs: must be >= 1, got 0"),
        (["dtype=float16"], "dtype: must be float32 or float64, got float16"),
        (["device=tpu"], "device: unknown device tpu"),
        (["num_threads=-1"], "num_threads: must be an integer >= 0, got -1"),
    ],
)
def test_bad_training_value_is_one_line_naming_the_key(compose_config, overrides, needle):
    with pytest.raises(build.ConfigError) as e:
        build.Training(OmegaConf.to_object(compose_config("psdp", overrides)))
    msg = str(e.value)
    assert msg.startswith(needle) and "\n" not in msg, msg


@pytest.mark.skipif(torch.cuda.is_available(), reason="machine has CUDA")
def test_cuda_without_cuda_is_refused(compose_config):
    with pytest.raises(build.ConfigError, match="^device: cuda requested but CUDA is not available"):
        build.Training(OmegaConf.to_object(compose_config("psdp", ["device=cuda"])))


@pytest.mark.parametrize("overrides, needle", [(["psdp.m11=3"], "m11"), (["policy=forest"], "forest")])
def test_mistyped_key_or_group_fails_in_hydra(compose_config, overrides, needle):
    with pytest.raises(Exception, match=needle):
        compose_config("psdp", overrides)


@pytest.mark.parametrize(
    "config, group, preset",
    [
        ("psdp", "experiment", "smoke"),
        ("win_bounds", "experiment", "smoke"),
        ("evaluate", "eval_experiment", "fig3"),
    ],
)
def test_mistyped_preset_fails_naming_the_options(compose_config, config, group, preset):
    # a preset group that were optional would silently run the defaults on a typo
    with pytest.raises(Exception, match=rf"(?s)Could not find '{group}/{preset[:-1]}'.*{preset}"):
        compose_config(config, [f"{group}={preset[:-1]}"])
    compose_config(config, [f"{group}={preset}"])


def test_training_config_builds_the_paper_defaults(compose_config):
    job = build.Training(OmegaConf.to_object(compose_config("psdp")))
    s = job.settings
    # issue 28's selection: the paper's 1,000 (state, rollout) pairs as m1 = 500 x m2 = 2, the state of
    # step t = the waypoints still to come, the constant fallback, and the per-step (C, gamma) search
    assert (s.horizon, s.m1, s.m2, s.world) == (1, 500, 2, WorldSettings())
    assert (s.features, s.constant_fallback, s.waypoint_stream) == ("remaining", True, "keyed")
    assert job.actions.shape == (160, 3) and isinstance(job.cfg.policy, SVMPolicyConfig)
    assert len(job.param_grid) == 16 and job.param_grid[0] == {"C": 0.5, "gamma": 0.03}
    assert job.make_classifier(1).standardize and job.make_classifier(1, C=8.0).C == 8.0
    exact = build.Training(OmegaConf.to_object(compose_config("psdp", ["experiment=paper_exact_four_step"])))
    assert (exact.settings.m1, exact.settings.m2, exact.settings.features) == (1000, 1, "all")
    assert exact.param_grid == [] and not exact.settings.constant_fallback
    assert (exact.make_classifier(1).C, exact.make_classifier(1).gamma) == (5.0, 0.2)
    assert not exact.make_classifier(1).standardize
    mlp = build.Training(OmegaConf.to_object(compose_config("psdp", ["policy=mlp", "psdp.num_actions=7"])))
    assert isinstance(mlp.cfg.policy, MLPPolicyConfig) and mlp.make_classifier(1).num_classes == 7


def test_every_training_preset_composes_and_builds(compose_config):
    overrides = [
        [],
        ["policy=mlp"],
        ["experiment=paper_one_step"],
        ["experiment=paper_four_step"],
        ["experiment=smoke", "policy=mlp"],
        ["experiment=full_range_one_step"],
        ["experiment=full_range_four_step"],
        ["policy=value_mlp"],
        ["policy=value_krr"],
        ["experiment=strong_four_step"],
        ["experiment=short_range_one_step"],
        ["experiment=short_range_four_step"],
        ["experiment=paper_exact_one_step"],
        ["experiment=paper_exact_four_step"],
    ]
    for ov in overrides:
        job = build.Training(OmegaConf.to_object(compose_config("psdp", ov)))
        assert job.settings.m1 >= 1
    d = compose_config("psdp")
    # the defaults keep the paper's budget (m1 x m2 = 1,000 pairs per step; issue 28 split it 500 x 2)
    assert (d.psdp.m1, d.psdp.m2, d.psdp.num_actions, d.world.size) == (500, 2, 160, 35.0)
    assert (d.policy.C, d.policy.gamma) == (5.0, 0.2)  # used where policy.search leaves a key empty
    assert compose_config("psdp", ["experiment=paper_four_step"]).horizon == 4
    # the full-range variants: the paper's scale with every landmark in range; the command line wins
    for name, horizon in (("full_range_one_step", 1), ("full_range_four_step", 4)):
        v = compose_config("psdp", [f"experiment={name}", "noise.sigma_theta=0.2"])
        assert (v.horizon, v.psdp.m1, v.psdp.num_actions) == (horizon, 1000, 160)
        assert v.sensor.max_range > d.world.size * 2**0.5 and v.noise.sigma_theta == 0.2


def test_short_range_presets_restore_the_pre_calibration_world(compose_config):
    from torchslam import calibration as cal

    for name, horizon in (("short_range_one_step", 1), ("short_range_four_step", 4)):
        v = compose_config("psdp", [f"experiment={name}"])
        assert (v.horizon, v.psdp.m1, v.psdp.num_actions) == (horizon, 1000, 160)
        for key, value in cal.overrides(cal.TODAY).items():
            got = OmegaConf.select(v, key)
            assert (list(got) if not isinstance(got, str | float | int) else got) == value, key
    # the full-range variants: the pre-calibration world with every landmark in range and a noisy sensor
    full = {**cal.TODAY, **cal.ANCHORS["full_range"]}
    for name in ("full_range_one_step", "full_range_four_step"):
        v = compose_config("psdp", [f"experiment={name}"])
        for key, value in cal.overrides(full).items():
            got = OmegaConf.select(v, key)
            assert (list(got) if not isinstance(got, str | float | int) else got) == value, (name, key)
    # the calibration starts every candidate from the pre-calibration world, whatever the defaults
    c = compose_config("calibrate")
    for key, value in cal.overrides(cal.TODAY).items():
        got = OmegaConf.select(c, key)
        assert (list(got) if not isinstance(got, str | float | int) else got) == value, key
    # the group presets alone give the same groups
    groups = ["sensor=short_range", "noise=short_range", "controller=short_range", "actions=short_range"]
    g = compose_config("psdp", groups)
    s = compose_config("psdp", ["experiment=short_range_one_step"])
    for group in ("sensor", "noise", "controller", "actions"):
        assert g[group] == s[group]


# the evaluation config (conf/evaluate.yaml) -----------------------------------------------------------------
def test_evaluation_config_splits_at_the_edge(compose_config):
    cfg = compose_config("evaluate", ["checkpoint=hand", "world.num_landmarks=4", "eval.trials=7"])
    ev, overrides = eval_schema.split(cfg)
    assert isinstance(ev, eval_schema.EvalRunConfig) and ev.world is None and ev.eval.trials == 7
    assert overrides["world"] == {"num_landmarks": 4} and overrides["noise"] == {}
    with pytest.raises(ValueError, match=r"^checkpoint: required"):
        eval_schema.split(compose_config("evaluate"))


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["eval.iterate=loop"], "eval.iterate: must be 'receding' or 'restart', got loop"),
        (["plot.example_trial=5", "eval.trials=5"], "plot.example_trial: must be in [0, eval.trials = 5)"),
        (["plot.ellipse_every=-1"], "plot.ellipse_every: must be >= 0, got -1"),
        (["dtype=float16"], "dtype: must be float32 or float64"),
        (["num_threads=-2"], "num_threads: must be an integer >= 0, got -2"),
    ],
)
def test_bad_evaluation_value_is_one_line_naming_the_key(compose_config, overrides, needle):
    ev, _ = eval_schema.split(compose_config("evaluate", ["checkpoint=hand", *overrides]))
    with pytest.raises(build.ConfigError) as e:
        build.check_eval(ev)
    assert str(e.value).startswith(needle), str(e.value)


@pytest.mark.parametrize("key, value", [("trials", 0), ("waypoints", 0)])
def test_bad_trial_count_names_the_eval_key(compose_config, key, value):
    ev, _ = eval_schema.split(compose_config("evaluate", ["checkpoint=hand", f"eval.{key}={value}"]))
    with pytest.raises(build.ConfigError, match=rf"^eval\.{key}: must be an integer >= 1, got {value}$"):
        build.trial_settings(ev, WorldSettings(), window=1)


def test_given_keys_and_the_resumed_config(compose_config):
    assert cli.given_keys(
        ["psdp.m1=41", "policy=mlp", "+x.y=1", "~z", "hydra.run.dir=/a", "resume=true"]
    ) == [
        "psdp.m1",
        "policy",
        "x.y",
        "z",
        "resume",
    ]
    saved = OmegaConf.to_container(
        compose_config("psdp", ["psdp.m1=40", "horizon=3", "noise.sigma_theta=0.1"])
    )
    now = compose_config("psdp", ["resume=true", "noise.sigma_theta=0.2"])
    out = build.resume_config(now, saved, ["resume", "noise.sigma_theta"])
    assert (out.psdp.m1, out.horizon, out.noise.sigma_theta, out.resume) == (40, 3, 0.2, True)  # given wins
    # a preset may set any key: with one on the command line nothing is taken from the saved run
    assert build.resume_config(now, saved, ["resume", "experiment"]).psdp.m1 == 500  # the default


@pytest.mark.parametrize(
    "override", ["policy=svm_schema", "policy=svm", "world=world_schema", "world=default"]
)
def test_schemas_are_not_options_of_their_groups(compose_config, override):
    # the structured-config schemas live under schema/<group>/, so the groups list only real presets
    if override.endswith("_schema"):
        with pytest.raises(Exception, match=f"Could not find '{override.replace('=', '/')}'"):
            compose_config("psdp", [override])
    else:
        compose_config("psdp", [override])


def test_a_mistyped_choice_is_one_line_naming_the_options(compose_config):
    conf = Path(__file__).resolve().parents[1] / "conf"
    compose_config("evaluate", ["checkpoint=hand"])  # registers every schema (from_checkpoint options)
    for argv, needle in (
        (["experiment=smok"], "experiment: no option 'smok' (options: full_range_four_step, "),
        (["-m", "policy=svm,forst"], "policy: no option 'forst' (options: mlp, svm, value_krr, value_mlp)"),
        (["eval_experiment=fig33"], "eval_experiment: no option 'fig33' (options: c3, c6, fig3, "),
    ):
        with pytest.raises(build.ConfigError) as e:
            cli.check_choices(argv, conf)
        assert str(e.value).startswith(needle), str(e.value)
    # real choices, values, Hydra's own groups and stored options pass
    cli.check_choices(
        ["experiment=smoke", "world=from_checkpoint", "policy.C=3", "hydra/launcher=parallel"], conf
    )


def test_a_value_hydra_cannot_merge_is_one_line_naming_the_key(compose_config):
    """``cli.check_values``: the config composed once with the overrides; a float for an integer, a word
    for a number, a key the schema lacks and an unquoted sweep without ``-m`` are one line naming the key;
    good values, Hydra's own keys and a multirun (left to Hydra) pass."""
    conf = Path(__file__).resolve().parents[1] / "conf"
    compose_config("psdp", [])  # registers every schema, as a script's imports do
    for name, argv, needle in (
        ("psdp", ["psdp.m1=2.5"], "psdp.m1: Value '2.5' of type 'float' could not be converted to Integer"),
        ("replay", ["dataset.update_iterations=x"], "dataset.update_iterations: Value 'x' of type 'str'"),
        ("gradient", ["gradient.nonsense=1"], "gradient.nonsense: Key 'nonsense' not in 'GradientConfig'"),
        ("psdp", ["psdp.m1=1,2"], "Ambiguous value for argument 'psdp.m1=1,2'"),
    ):
        with pytest.raises(build.ConfigError) as e:
            cli.check_values(argv, conf, name)
        assert str(e.value).startswith(needle) and "\n" not in str(e.value), str(e.value)
    cli.check_values(["psdp.m1=41", "policy=mlp", "hydra.run.dir=/tmp/x"], conf, "psdp")
    cli.check_values(["-m", "psdp.m1=1,2"], conf, "psdp")


def test_evaluation_run_directories_are_named_by_what_ran():
    from omegaconf import MISSING as M

    for ckpt, base, seed, want in (
        ("logs/psdp/2026_svm_h1", "hand", 1, "2026_svm_h1_s1"),
        ("logs/psdp/four/policy/", "logs/psdp/one", 3, "four_vs_one_s3"),
        ("hand", "hand", 2, "hand_s2"),
        (M, "hand", 1, "no-checkpoint_s1"),
    ):
        root = OmegaConf.create({"checkpoint": ckpt, "baseline": base, "seed": seed})
        assert eval_schema.run_name(_root_=root) == want

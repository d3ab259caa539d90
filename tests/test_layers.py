"""The package's import graph is layered: no module imports a module of a higher layer.

Every module under ``torchslam/`` is parsed with :mod:`ast` (nothing is imported); each of its imports of
a ``torchslam`` module, relative or absolute, at module level or inside a function, must point to the
same layer or a lower one. A subpackage is one entry (``policy``, ``config``, ``plotting``, ...).
``torchslam/__init__.py`` re-exports from several layers and is exempt. A module missing from
:data:`LAYERS` fails the test too, so that a new module gets a place in the list.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torchslam"

# bottom to top; an entry may import its own layer and the layers below it
LAYERS: tuple[tuple[str, ...], ...] = (
    ("types", "geometry", "noise", "csrc", "alignment"),  # alignment: rigid fits of estimated maps
    ("motion", "sensor", "spline", "world", "datasets", "consistency"),
    (
        "ekf",
        "controller",
        "map_metrics",
        "leg_pass",
    ),  # ekf: the subpackage; leg_pass: the compiled leg of rollout
    # replay: the subpackage (engine, metrics, the settings' search and protocols, the GTSAM smoother);
    # replay_tuning, replay_nested, smoother: its modules' former paths
    ("rollout", "mdp", "replay", "replay_tuning", "replay_nested", "smoother"),
    ("policy", "labels"),  # the subpackage: classifiers, the runtime Policy, policy files
    ("episodes", "actor_rollouts", "psdp", "bounds", "calibration"),
    ("gradient", "refine"),  # decisions trained or simulated through the differentiable simulator
    ("evaluation", "claims"),  # claims: the claims table from evaluation metrics (no I/O)
    ("runs",),  # listed before it exists: an absent entry is simply unused
    ("config",),
    # the Gymnasium env, SB3 adapter, export; the tuner on training seeds; the calibration's stages
    ("rl", "tuning", "calibration_stages"),
    ("plotting",),
)
EXEMPT = {"torchslam/__init__.py"}
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _module_name(path: Path) -> tuple[str, ...]:
    """``torchslam/policy/io.py -> ("torchslam", "policy", "io")``; a package's ``__init__`` is the package."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imports(path: Path, source: str | None = None) -> list[tuple[int, tuple[str, ...]]]:
    """``(line, absolute module path)`` of every import of a ``torchslam`` module in ``path`` (or in
    ``source``, read as if it were ``path``).

    ``from X import a`` also counts ``X.a``: ``a`` may be a submodule (``from . import csrc``)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name[:-1]
    out = []
    text = path.read_text() if source is None else source
    for node in ast.walk(ast.parse(text, filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, tuple(a.name.split("."))) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = base + (tuple(node.module.split(".")) if node.module else ())
            else:
                mod = tuple(node.module.split("."))
            out.append((node.lineno, mod))
            out += [(node.lineno, mod + (a.name,)) for a in node.names]
    return [(line, mod) for line, mod in out if mod[0] == "torchslam" and len(mod) > 1]


def _layer_key(mod: tuple[str, ...]) -> str:
    """The :data:`LAYERS` entry of a module path: its top-level module or subpackage."""
    return mod[1]


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE.parent).as_posix() not in EXEMPT)


def test_every_module_has_a_layer():
    missing = sorted({_module_name(p)[1] for p in MODULES} - set(LAYER))
    assert not missing, f"add {missing} to LAYERS in tests/test_layers.py"


def _upward(path: Path, source: str | None = None) -> list[str]:
    own = _layer_key(_module_name(path))
    bad = []
    for line, mod in _imports(path, source):
        key = _layer_key(mod)
        if key in LAYER and LAYER[key] > LAYER[own]:
            bad.append(f"line {line}: {'.'.join(mod)} (layer {LAYER[key]} {key!r} > {LAYER[own]} {own!r})")
    return bad


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.relative_to(PACKAGE.parent).as_posix())
def test_no_upward_import(path: Path):
    bad = _upward(path)
    assert not bad, f"{path.relative_to(PACKAGE.parent)} imports a higher layer: " + "; ".join(bad)


def test_the_check_sees_upward_imports():
    """Relative, absolute and function-level imports resolve to the module they name."""
    io = PACKAGE / "policy" / "io.py"
    src = "from .base import Classifier\nfrom .. import csrc\nfrom ..mdp import waypoint_features\n"
    assert [m for _, m in _imports(io, src)] == [
        ("torchslam", "policy", "base"),
        ("torchslam", "policy", "base", "Classifier"),
        ("torchslam", "csrc"),
        ("torchslam", "mdp"),
        ("torchslam", "mdp", "waypoint_features"),
    ]
    assert not _upward(io, src)
    for upward in (
        "from ..psdp import Policy\n",
        "import torchslam.evaluation\n",
        "def f():\n    from torchslam.config.sim import GROUPS\n",
    ):
        assert _upward(io, upward), upward
    assert _upward(PACKAGE / "geometry.py", "from .sensor import RangeBearingSensor\n")

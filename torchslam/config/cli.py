"""The command line of the scripts: group choices checked before Hydra composes, the keys a command line
sets, and a refusal as one line on stderr with its exit status.

A script's ``__main__`` calls :func:`refuse_bad_choices` before Hydra sees ``sys.argv`` (a mistyped
``experiment=smok`` or ``psdp.m1=2.5`` is one line, not Hydra's dozen or five), and its ``main`` runs the work inside
:func:`one_line_errors` (an analysis script) or :func:`training_errors` (a training script: also an
existing run, a resume that does not match, a non-finite batch, Ctrl-C). :func:`given_keys` gives
:func:`torchslam.config.build.resume_config` the keys the command line set.

Example:
    >>> given_keys(["psdp.m1=41", "+policy=mlp", "hydra.run.dir=x"])
    ['psdp.m1', 'policy']
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from ..policy.io import PolicyFileError
from ..runs import RunError, RunExistsError, discard_unused
from .build import ConfigError

__all__ = [
    "check_choices",
    "check_values",
    "given_keys",
    "one_line_errors",
    "refuse_bad_choices",
    "training_errors",
]


def check_choices(argv: Sequence[str], conf_dir: str | Path) -> None:
    """A mistyped group choice on the command line (``experiment=smok``, ``policy=forest``) as one line
    naming the group and its options, before Hydra composes (whose own error spans a dozen lines).

    A choice is valid if ``conf_dir/<group>/<choice>.yaml`` exists or the ConfigStore holds it (schemas
    register theirs before this runs); keys with a ``.`` (values) or a ``/`` (Hydra's own groups such as
    ``hydra/launcher``) are left to Hydra. A sweep ``group=a,b`` checks each choice.

    Raises:
        ConfigError: ``<group>: no option 'smok' (options: ...)``.
    """
    from hydra.core.config_store import ConfigStore

    conf = Path(conf_dir)
    cs = ConfigStore.instance()
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.lstrip("+~")
        if not sep or "." in key or "/" in key or key.startswith("-") or not (conf / key).is_dir():
            continue
        try:
            stored = {n.removesuffix(".yaml") for n in cs.list(key)}
        except OSError:
            stored = set()
        options = sorted({p.stem for p in (conf / key).glob("*.yaml")} | stored)
        for choice in value.split(","):
            if choice and choice != "null" and choice not in options:
                raise ConfigError(f"{key}: no option {choice!r} (options: {', '.join(options)})")


def check_values(argv: Sequence[str], conf_dir: str | Path, config_name: str) -> None:
    """An override Hydra cannot merge into the composed config (``psdp.m1=2.5`` for an integer, a string
    for a number, a key the schema lacks) as one line naming the key, before Hydra composes (whose own
    error spans five lines and exits 1).

    The config ``config_name`` of ``conf_dir`` is composed once with the command line's overrides (the
    schemas registered, as a script's imports do). Left to Hydra: a multirun (``-m``, each job composes
    its own), Hydra's flags (``--cfg``, ``--help``, ...), and a call while Hydra is already initialised.

    Raises:
        ConfigError: ``<key>: <what is wrong>``, on one line.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(a.startswith("-") for a in argv) or GlobalHydra.instance().is_initialized():
        return
    overrides = [a for a in argv if "=" in a]
    try:
        with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base="1.3"):
            compose(config_name=config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as e:
        cause = e.__cause__ if isinstance(e.__cause__, OmegaConfBaseException) else e
        key = getattr(cause, "full_key", None)
        what = getattr(cause, "msg", None) or str(cause)
        text = " ".join(str(what).split("\n")[0].split())
        if not key:
            raise ConfigError(" ".join(str(e).split())) from None
        hint = f" (a new key needs a +: +{key}=...)" if "not in struct" in text else ""
        raise ConfigError(f"{key}: {text}{hint}") from None
    finally:
        GlobalHydra.instance().clear()


@contextmanager
def one_line_errors(run_dir: str | Path | None = None) -> Iterator[None]:
    """A script's refusal: a ``ValueError`` (a :class:`ConfigError` naming its key, a malformed file)
    becomes one line on stderr, ``error: ...``, and exit status 2; a ``run_dir`` holding nothing but
    Hydra's launch record is removed (:func:`torchslam.runs.discard_unused`)."""
    try:
        yield
    except ValueError as e:
        print("error: " + " ".join(str(e).split()), file=sys.stderr)
        if run_dir is not None:
            discard_unused(run_dir)
        raise SystemExit(2) from None


def _fail(message: str, status: int = 2) -> None:
    """One line on stderr (``error: ...``, or the message alone for an interrupt), exit ``status``."""
    prefix = "" if message.startswith("interrupted") else "error: "
    print(prefix + " ".join(message.split()), file=sys.stderr)
    sys.exit(status)


@contextmanager
def training_errors(run_dir: str | Path, interrupted: str) -> Iterator[None]:
    """A training script's refusals (``train/psdp.py``, ``train/gradient.py``), each one line on stderr:
    an existing run without ``resume=true``, a resume that does not match (exit 2), a bad value or a
    malformed policy file (2), a non-finite value in a batch (3), Ctrl-C (130, with ``interrupted``, the
    line naming how to continue). A run directory left holding only Hydra's launch record is removed."""
    try:
        yield
    except RunExistsError as e:
        _fail(f"hydra.run.dir: {e}; add resume=true to continue it or choose a new hydra.run.dir")
    except RunError as e:
        _fail(f"resume: {e}")
    except (ValueError, PolicyFileError) as e:  # ConfigError: a bad value, named with its key
        _fail(str(e))
    except FloatingPointError as e:  # a NaN in a batch: reported, never trained on
        _fail(str(e), status=3)
    except KeyboardInterrupt:
        _fail(interrupted, 130)
    finally:
        discard_unused(run_dir)  # a launch refused before any work leaves no empty run directory


def refuse_bad_choices(argv: Sequence[str], conf_dir: str | Path, config_name: str | None = None) -> None:
    """:func:`check_choices` (and with ``config_name`` :func:`check_values`) for a script's ``__main__``: a
    bad choice or value is one line on stderr, exit 2."""
    try:
        check_choices(argv, conf_dir)
        if config_name is not None:
            check_values(argv, conf_dir, config_name)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def given_keys(overrides: Sequence[str]) -> list[str]:
    """The config keys a list of command-line overrides sets (``psdp.m1=41`` -> ``psdp.m1``, a group
    choice ``policy=mlp`` -> ``policy``; ``+``, ``++`` and ``~`` prefixes dropped; ``hydra.*`` left out)."""
    keys_ = [o.split("=", 1)[0].lstrip("+~") for o in overrides]
    return [k for k in keys_ if k and k != "hydra" and not k.startswith("hydra.")]

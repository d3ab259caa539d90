"""Where torchslam/csrc builds its kernels: a cache directory and module name keyed by the environment
(torch build, Python and ``sys.prefix``, compiler flags, source content), so that two environments never
rebuild or load each other's ``.so``. Nothing is compiled here (``load`` is replaced where it is reached);
tests/test_ekf_ext.py and tests/test_policy.py build the real kernels.
"""

import sys
import types
from pathlib import Path

import pytest
import torch
import torch.utils.cpp_extension

from torchslam import csrc

KINDS = ("ekf", "svm", "leg")


@pytest.fixture(autouse=True)
def _own_env(monkeypatch):
    for var in ("TORCHSLAM_EXTENSIONS_DIR", "TORCH_EXTENSIONS_DIR", "TORCHSLAM_NO_EXT"):
        monkeypatch.delenv(var, raising=False)


@pytest.mark.parametrize("kind", KINDS)
def test_key_stable_and_distinct(kind):
    key = csrc.cache_key(kind)
    assert len(key) == 16 and int(key, 16) >= 0
    assert csrc.cache_key(kind) == key
    assert csrc.module_name(kind) == f"{csrc._SOURCES[kind][0]}_{key}"
    assert csrc.module_name(kind).isidentifier()  # the module's PyInit_<name>
    assert csrc.cache_key("ekf") != csrc.cache_key("svm")


@pytest.mark.parametrize("kind", KINDS)
def test_key_follows_python_prefix(kind, monkeypatch):
    key = csrc.cache_key(kind)
    monkeypatch.setattr(sys, "prefix", sys.prefix + "-other-venv")
    assert csrc.cache_key(kind) != key
    monkeypatch.undo()
    assert csrc.cache_key(kind) == key


@pytest.mark.parametrize("kind", KINDS)
def test_key_follows_torch_build(kind, monkeypatch):
    key = csrc.cache_key(kind)
    monkeypatch.setattr(torch, "__version__", "0.0.1+other")
    assert csrc.cache_key(kind) != key
    monkeypatch.undo()
    monkeypatch.setattr(torch.version, "git_version", "0" * 40)
    assert csrc.cache_key(kind) != key
    monkeypatch.undo()
    monkeypatch.setattr(torch.version, "cuda", "99.9")
    assert csrc.cache_key(kind) != key
    monkeypatch.undo()
    assert csrc.cache_key(kind) == key


def test_key_follows_flags_and_compiler(monkeypatch):
    key = csrc.cache_key("ekf")
    monkeypatch.setattr(csrc, "_CFLAGS", (*csrc._CFLAGS, "-march=native"))
    assert csrc.cache_key("ekf") != key
    monkeypatch.undo()
    monkeypatch.setenv("CXX", "clang++-other")
    assert csrc.cache_key("ekf") != key


@pytest.mark.parametrize("kind", KINDS)
def test_key_follows_source_content_and_path(kind, monkeypatch, tmp_path):
    key = csrc.cache_key(kind)
    copy = tmp_path / csrc.source_path(kind).name
    text = csrc.source_path(kind).read_text()
    copy.write_text(text)
    monkeypatch.setattr(csrc, "source_path", lambda k: copy)
    # torch's build.ninja records the absolute source path: two checkouts sharing one cache directory
    # would rebuild each other's kernel on every switch, so the path is part of the key
    copied = csrc.cache_key(kind)
    assert copied != key
    copy.write_text(text + "\n// changed\n")
    assert csrc.cache_key(kind) != copied  # the content is hashed too
    copy.write_text(text)
    assert csrc.cache_key(kind) == copied


def test_leg_key_follows_the_filter_source_it_includes(monkeypatch, tmp_path):
    """leg_pass.cpp #includes ekf_update.cpp: a change there must rebuild the leg pass too."""
    for kind in ("leg", "ekf"):
        (tmp_path / csrc.source_path(kind).name).write_text(csrc.source_path(kind).read_text())
    monkeypatch.setattr(csrc, "source_path", lambda k: tmp_path / csrc._SOURCES[k][1])
    key = csrc.cache_key("leg")
    (tmp_path / "ekf_update.cpp").write_text(csrc.source_path("ekf").read_text() + "\n// changed\n")
    assert csrc.cache_key("leg") != key


@pytest.mark.parametrize("kind", KINDS)
def test_build_dir_rule(kind, monkeypatch, tmp_path):
    name, key = csrc._SOURCES[kind][0], csrc.cache_key(kind)
    default = torch.utils.cpp_extension.get_default_build_root()
    assert csrc.build_dir(kind) == Path(default) / "torchslam" / key / name

    monkeypatch.setenv("TORCH_EXTENSIONS_DIR", str(tmp_path / "torch_ext"))
    assert csrc.build_dir(kind) == tmp_path / "torch_ext" / "torchslam" / key / name

    monkeypatch.setenv("TORCHSLAM_EXTENSIONS_DIR", str(tmp_path / "own"))  # wins over torch's
    assert csrc.build_dir(kind) == tmp_path / "own" / key / name
    assert not (tmp_path / "own").exists()  # computing it creates nothing

    monkeypatch.setattr(sys, "prefix", sys.prefix + "-other-venv")
    other = csrc.build_dir(kind)
    assert other.parent.parent == tmp_path / "own" and other != tmp_path / "own" / key / name


def test_load_gets_keyed_name_and_directory(monkeypatch, tmp_path):
    """The arguments ``load`` gets, its result kept for the process, and the fallback on failure."""
    monkeypatch.setenv("TORCHSLAM_EXTENSIONS_DIR", str(tmp_path))
    monkeypatch.setattr(csrc, "_states", {kind: {} for kind in KINDS})
    calls = []
    fake = types.ModuleType("fake")

    def fake_load(**kwargs):
        calls.append(kwargs)
        if kwargs["name"].startswith("torchslam_svm"):
            raise RuntimeError("no\ncompiler")

    monkeypatch.setattr(torch.utils.cpp_extension, "load", fake_load)
    # the operators are looked up after the load (here: the fake's, as if it had registered them)
    monkeypatch.setattr(csrc, "_operators", lambda kind: fake)
    assert csrc.ekf_extension() is fake and csrc.ekf_extension() is fake
    assert csrc.ekf_extension_error() is None
    assert len(calls) == 1  # at most once per process
    (kw,) = calls
    assert kw["name"] == csrc.module_name("ekf")
    assert kw["build_directory"] == str(tmp_path / csrc.cache_key("ekf") / "torchslam_ekf_update")
    assert (tmp_path / csrc.cache_key("ekf") / "torchslam_ekf_update").is_dir()
    assert kw["sources"] == [str(csrc.source_path("ekf"))]
    assert kw["is_python_module"] is False  # a library of torch operators, not a pybind11 module

    assert csrc.svm_extension() is None and csrc.svm_extension() is None
    assert csrc.svm_extension_error() == "RuntimeError: no compiler"
    assert len(calls) == 2

    monkeypatch.setenv("TORCHSLAM_NO_EXT", "1")
    assert csrc.ekf_extension() is None
    assert csrc.ekf_extension_error() == "disabled by TORCHSLAM_NO_EXT"

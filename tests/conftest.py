"""Shared fixtures. Rendering tests use the real LLVM (or CUDA) Mitsuba variant."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

import pipeline  # noqa: F401  (OpenCV before pycolmap: see pipeline/__init__.py)

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


@pytest.fixture(scope="session")
def variant() -> str:
    from sim.variant import select_variant

    return select_variant()


@pytest.fixture
def tiny_dict() -> dict:
    """The `tiny` preset as a plain dict, to be modified by a test."""
    return copy.deepcopy(tomllib.loads((SCENES / "tiny.toml").read_text()))


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """The `tiny` preset rendered once per test session (4 spp), for tests that read a
    complete dataset."""
    from sim.render import render_dataset
    from sim.spec import load_spec_source

    spec, source = load_spec_source("tiny", spp=4)
    out = tmp_path_factory.mktemp("tiny-dataset") / "tiny"
    render_dataset(spec, out, source=source, overwrite=True)
    return out

"""The contract every stage module keeps, and what the runner needs to run one.

A stage module declares, at module level:

- `NAME`: the step's name in a method (`cost.<NAME>_s`, `--set NAME.KEY=VALUE`);
- `INPUTS`: input key → where it lives: `Observed(name)` in the observed folder, or
  `Produced(name)` in the run folder, made by an earlier stage;
- `OUTPUTS`: the run-folder names it writes (the first is what `main` returns);
- `Conf`: its typed conf (a `StageConf`), and `confs`: named presets of it;
- `main(conf, inputs, out_dir) -> Path`, given the resolved input paths.

Stages never import each other; the runner resolves paths, times, resumes and checks. A
finished stage leaves `.<NAME>.done.json` holding its key (conf, inputs as they are now,
the code's identity); the same key later skips it, any other key reruns it.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from formats.errors import BoreBenchError, InputError
from formats.files import write_json
from formats.versions import source_hash, versions


class StageConf(BaseModel):
    """A stage's conf: typed, frozen, unknown keys refused."""

    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class Observed:
    """A stage input in the observed folder (what a real inspection gives)."""

    name: str
    optional: bool = False


@dataclass(frozen=True)
class Produced:
    """A stage input in the run folder, written by an earlier stage."""

    name: str
    optional: bool = False


REQUIRED = ("NAME", "INPUTS", "OUTPUTS", "Conf", "confs", "main")


class RunFailed(BoreBenchError):
    """The method could not finish; run.json says why and what was written."""


def check_module(module: ModuleType) -> ModuleType:
    """The module, if it declares what a stage declares (see the module doc)."""
    missing = [k for k in REQUIRED if not hasattr(module, k)]
    if missing:
        raise TypeError(f"{module.__name__} is not a stage: no {', '.join(missing)}")
    if not module.OUTPUTS:
        raise TypeError(f"{module.__name__}: OUTPUTS is empty")
    for name, preset in module.confs.items():
        if not isinstance(preset, module.Conf):
            raise TypeError(f"{module.__name__}: preset {name!r} is not a {module.__name__}.Conf")
    return module


def resolve_inputs(module: ModuleType, observed: Path, out: Path) -> dict[str, Path | None]:
    """The stage's input paths; a missing required one is an InputError naming it."""
    paths: dict[str, Path | None] = {}
    for key, where in module.INPUTS.items():
        path = (observed if isinstance(where, Observed) else out) / where.name
        if not path.exists():
            if not where.optional:
                raise InputError(f"{path}: missing (the {module.NAME} stage's input {key!r})")
            path = None
        paths[key] = path
    return paths


def with_changes(module: ModuleType, conf: StageConf, changes: dict[str, Any], where: str):
    """`conf` with some keys changed, type-checked; one line naming the key otherwise."""
    unknown = sorted(set(changes) - set(module.Conf.model_fields))
    if unknown:
        keys = ", ".join(module.Conf.model_fields)
        raise InputError(f"{where}: stage {module.NAME} has no key {unknown[0]!r} (keys: {keys})")
    try:
        return module.Conf.model_validate({**conf.model_dump(), **changes})
    except ValidationError as err:
        first = err.errors()[0]
        key = ".".join(str(x) for x in first["loc"]) or "conf"
        got = first.get("input")
        raise InputError(f"{where}: {module.NAME}.{key}: {first['msg']} (got {got!r})") from None


def fingerprint(path: Path) -> str:
    """Cheap identity of a file or folder: names, sizes and modification times."""
    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        st = f.stat()
        h.update(f"{f.relative_to(path.parent)}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:16]


def code_identity() -> dict[str, str]:
    """What decides whether finished work is stale: the pipeline's source and libraries."""
    return {"source": source_hash("pipeline"), **versions("pycolmap", "open3d", "opencv")}


def stage_key(name: str, conf: StageConf, inputs: dict[str, Path | None]) -> str:
    blob = json.dumps(
        {
            "stage": name,
            "conf": conf.model_dump(mode="json"),
            "inputs": {k: None if v is None else fingerprint(v) for k, v in inputs.items()},
            "code": {k: v for k, v in code_identity().items() if k != "git_commit"},
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def conf_hash(conf: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(conf, sort_keys=True).encode()).hexdigest()[:16]


def marker(out_dir: Path, name: str) -> Path:
    return Path(out_dir) / f".{name}.done.json"


def is_done(out_dir: Path, name: str, key: str) -> bool:
    path = marker(out_dir, name)
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()).get("key") == key
    except json.JSONDecodeError:
        return False


def mark_done(out_dir: Path, name: str, key: str) -> None:
    write_json(marker(out_dir, name), {"key": key})


@contextmanager
def timed(timings: dict[str, float], name: str, add: bool = False) -> Iterator[None]:
    """Wall time of the block into timings[name] (added to what is there with `add`)."""
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = (timings.get(name, 0.0) if add else 0.0) + time.perf_counter() - t0

"""The bad-input matrix: each case a hostile user tried (issue 14) through the real CLI —
exit code 1, one line naming the file, field or option and what was expected, and nothing
written that looks complete or partial. (Cases of other commands live beside their
commands: history in test_history.py, score --allow-failed in test_method_cli.py, sweep
folders in test_sweep_cli.py.)"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXE = str(Path(sys.executable).parent / "borebench")


def one_line_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    assert result.returncode == 1, (result.stdout, result.stderr)
    lines = [x for x in result.stderr.strip().splitlines() if x.strip()]
    errors = [x for x in lines if x.startswith("error:")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])


def scene_with(tmp_path: Path, old: str, new: str) -> Path:
    text = (ROOT / "scenes" / "tiny.toml").read_text()
    assert old in text
    path = tmp_path / "scene.toml"
    path.write_text(text.replace(old, new))
    tomllib.loads(path.read_text())  # still TOML: the value is what is wrong
    return path


RENDER_CASES = {
    "infinite diameter": ('diameter = "20 mm"', 'diameter = "inf mm"', ["pipe.diameter", "finite"]),
    "atlas of 686 TiB": (
        'atlas_resolution = "8 px/mm"',
        'atlas_resolution = "100000 px/mm"',
        ["wall.atlas_resolution", "GB"],
    ),
    "100 kHz frame rate": (
        'frame_rate = "10 Hz"',
        'frame_rate = "100 kHz"',
        ["200000 frames", "probe.camera.frame_rate", "--frames"],
    ),
}


@pytest.mark.parametrize("case", sorted(RENDER_CASES))
def test_render_refuses_before_it_starts(tmp_path, case):
    old, new, needles = RENDER_CASES[case]
    out = tmp_path / "out"
    args = [EXE, "render", str(scene_with(tmp_path, old, new)), "-o", str(out)]
    one_line_error(subprocess.run(args, capture_output=True, text=True), *needles)
    assert not out.exists() and not list(tmp_path.glob("out*"))


def test_a_cuda_variant_without_a_gpu_is_one_line(tmp_path):
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("this machine has CUDA: the variant is valid here")
    out = tmp_path / "out"
    args = [EXE, "render", "tiny", "-o", str(out), "--variant", "cuda_ad_rgb", "--frames", "1"]
    result = subprocess.run(args, capture_output=True, text=True)
    one_line_error(result, "--variant cuda_ad_rgb", "llvm_ad_rgb")
    assert not list(tmp_path.glob("out*"))


def _edit_json(path: Path, edit) -> None:
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))


def _nan_params(d: dict) -> dict:
    d["params"][0] = float("nan")  # json.dumps writes NaN, which Python's reader accepts
    return d


RECONSTRUCT_CASES = {
    "NaN camera params": ("camera.json", _nan_params, [], ["camera.json", "params[0]", "finite"]),
    "inspection.json a JSON array": (
        "inspection.json",
        lambda d: [1, 2],
        [],
        ["inspection.json", "JSON object", "list"],
    ),
    "camera.json larger than the video": (
        "camera.json",
        lambda d: {**d, "width": 640, "height": 480},
        [],
        ["camera.json", "640×480", "256×256"],
    ),
    "--set a number to banana": (
        None,
        None,
        ["--set", "sfm.max_features=banana"],
        ["sfm.max_features"],
    ),
}


@pytest.mark.parametrize("case", sorted(RECONSTRUCT_CASES))
def test_reconstruct_refuses_before_it_writes(tmp_path, tiny_dataset, case):
    name, edit, extra, needles = RECONSTRUCT_CASES[case]
    observed = tmp_path / "observed"
    shutil.copytree(tiny_dataset / "observed", observed)
    if name:
        _edit_json(observed / name, edit)
    run = tmp_path / "run"
    args = [EXE, "reconstruct", str(tmp_path), "--method", "videoscope-unwrap", "-o", str(run)]
    result = subprocess.run([*args, *extra], capture_output=True, text=True)
    one_line_error(result, *needles)
    assert not run.exists()


def test_sigterm_ends_a_render_as_ctrl_c_does(tmp_path):
    """SIGTERM (a scheduler, `kill`, a container stop) ends as Ctrl-C: exit 130, no native
    stack dump (glog's handler, installed by pycolmap, printed ~35 lines), the frames
    already rendered kept in OUT.partial for the resume, no OUT that looks complete."""
    out = tmp_path / "out"
    args = [EXE, "render", "tiny", "-o", str(out), "--resolution", "128x128", "--spp", "64"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "out.partial" / "frames"
    deadline = time.monotonic() + 600
    while not list(partial.glob("*.png")) and proc.poll() is None:
        assert time.monotonic() < deadline, "no frame rendered in 10 minutes"
        time.sleep(0.2)
    assert proc.poll() is None, "the render ended before the signal: make it longer"
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "SIGTERM received" not in stderr and "@     0x" not in stderr
    assert len(stderr.strip().splitlines()) <= 4, stderr
    assert not out.exists() and list(partial.glob("*.png"))


@pytest.mark.parametrize(
    "item, needle",
    [("sfm.max_features=banana", "sfm.max_features"), ("nostage.x=1", "no stage 'nostage'")],
)
def test_a_matrix_set_key_is_checked_when_the_matrix_is_read(tmp_path, item, needle):
    """Before, a bad `[set]` entry surfaced only once the scene had been rendered."""
    matrix = tmp_path / "m.toml"
    matrix.write_text(
        'name = "q"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
        f'[set]\ntiny = ["{item}"]\n'
    )
    out = tmp_path / "sweep"
    args = [EXE, "sweep", str(matrix), "-o", str(out)]
    result = subprocess.run(args, capture_output=True, text=True)
    one_line_error(result, "m.toml: set.tiny", needle)
    assert not out.exists()


def test_an_interrupt_inside_a_drjit_custom_op_is_given_back_as_an_interrupt():
    """Caught in CI: SIGTERM landed while Mitsuba ran Python inside dr.custom, which
    re-raised it as RuntimeError (a traceback and exit 1 instead of Ctrl-C's exit)."""
    from sim.render import interrupt_as_such

    def wrapped():
        try:
            raise KeyboardInterrupt("SIGTERM")
        except KeyboardInterrupt as exc:
            raise RuntimeError("drjit.custom(<_RenderOp>): error while performing") from exc

    with pytest.raises(KeyboardInterrupt, match="SIGTERM"), interrupt_as_such():
        wrapped()
    with pytest.raises(RuntimeError, match="plain"), interrupt_as_such():
        raise RuntimeError("plain")

"""The panoramic method of 000 end to end through the CLI on `tiny-360`, and bad input.

Sanity bounds only: accuracy goals are measured by the bench on the real-sized presets
(docs/results-000.md)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BOREBENCH = Path(sys.executable).with_name("borebench")

GEOMETRY = {
    "geometry.accuracy_mean",
    "geometry.accuracy_median",
    "geometry.accuracy_sigma",
    "geometry.accuracy_p95",
    "geometry.deviation_mean",
    "geometry.deviation_max",
    "geometry.deviation_min",
    "geometry.deviation_sigma",
    "geometry.completeness_mean",
    "geometry.precision",
    "geometry.recall",
    "geometry.fscore",
}


def borebench(*args):
    return subprocess.run([str(BOREBENCH), *args], capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def panoramic_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny360") / "out"
    result = borebench("run", "tiny-360", "--method", "panoramic", "-o", str(out), "--spp", "4")
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def metric_values(run: Path) -> dict[str, float]:
    scores = json.loads((run / "scores.json").read_text())
    return {m["name"]: m["value"] for m in scores["metrics"]}


def test_panoramic_runs_every_stage_and_is_scored(panoramic_run):
    run = panoramic_run / "run"
    record = json.loads((run / "run.json").read_text())
    assert record["status"] == "complete", record.get("reason")
    assert set(record["timings_s"]) >= {"frames", "reproject", "sfm", "scale", "dense", "fuse"}
    assert record["dense"]["path"] == "cpu-sgbm+tsdf"
    depths = json.loads((run / "dense" / "depths.json").read_text())
    assert depths["views"] == "ring" and depths["flatten"] is True
    assert {d["view"] for d in depths["depths"]} <= {f"ring{k}" for k in range(8)}
    mesh = json.loads((run / "mesh.json").read_text())
    assert mesh["square_on_deg"] == 30.0 and mesh["consistent_views"] == 1
    assert mesh["consistency"] == 0.01
    views = json.loads((run / "views.json").read_text())
    # a one-lens camera (tiny-360): pycolmap.panorama's twelve pitched views, none dropped
    assert len(views["views"]) == 12 and views["scheme"]["layout"] == "pitched"
    assert views["scheme"]["drop"] is None and views["scheme"]["widen"] is None
    sfm = json.loads((run / "sfm.json").read_text())
    assert sfm["rig"]["intrinsics"] == "fixed" and sfm["rig"]["sensor_from_rig"] == "fixed"
    for name in ("sparse/images.bin", "mesh.ply", "dense.ply", "geometry_heatmap.png"):
        assert (run / name).is_file(), name
    v = metric_values(run)
    assert set(v) >= GEOMETRY
    assert v["trajectory.registered_fraction"] >= 0.8
    assert v["trajectory.ate_rmse_sim3"] < 0.01 * 0.3  # 1 % of the shaft's diameter
    assert v["geometry.fscore"] > 0.3 and v["geometry.accuracy_median"] < 0.02 * 0.3


def test_the_side_view_baseline_has_one_view(panoramic_run, tmp_path):
    out = tmp_path / "side"
    result = borebench(
        "reconstruct",
        str(panoramic_run / "dataset"),
        "--method",
        "panoramic-side-view",
        "-o",
        str(out),
    )
    views = json.loads((out / "views.json").read_text())
    assert list(views["views"]) == ["front"]  # across the shaft
    if (out / "dense" / "depths.json").is_file():  # its stereo uses that one view
        depths = json.loads((out / "dense" / "depths.json").read_text())
        assert depths["views"] == "reprojected"
    record = json.loads((out / "run.json").read_text())
    assert (result.returncode == 0) == (record["status"] == "complete")


def observed_copy(panoramic_run: Path, tmp_path: Path) -> Path:
    obs = tmp_path / "observed"
    shutil.copytree(panoramic_run / "dataset" / "observed", obs)
    return obs


def test_a_video_that_is_not_2_to_1_fails_in_one_line(panoramic_run, tmp_path):
    import cv2

    from formats.video import frame_rate, read_frames, write_video

    obs = observed_copy(panoramic_run, tmp_path)
    cam = json.loads((obs / "camera.json").read_text())
    cam.update(width=900, params=[900, cam["height"]])
    (obs / "camera.json").write_text(json.dumps(cam))
    # A camera.json that does not match the video is refused before anything is written.
    result = borebench("reconstruct", str(obs), "--method", "panoramic", "-o", str(tmp_path / "x"))
    assert result.returncode == 1 and "900×" in result.stderr and not (tmp_path / "x").exists()
    # A video that is itself 900 px wide, camera.json saying so: the stage's 2:1 check.
    video = obs / "video.mp4"
    rate = frame_rate(video)
    frames = [cv2.resize(f, (900, cam["height"])) for _, _, f in read_frames(video)]
    write_video(video, iter(frames), rate)
    result = borebench("reconstruct", str(obs), "--method", "panoramic", "-o", str(tmp_path / "r"))
    assert result.returncode == 1
    assert "camera.json" in result.stderr and "2:1 EQUIRECTANGULAR" in result.stderr
    record = json.loads((tmp_path / "r" / "run.json").read_text())
    assert record["status"] == "failed" and "2:1" in record["reason"]


def failed_run(panoramic_run: Path, out: Path, change: str) -> dict:
    """run.json of `panoramic` on the tiny-360 dataset with one stage key changed,
    checked to exit 1 with status failed."""
    result = borebench(
        "reconstruct",
        str(panoramic_run / "dataset"),
        *("--method", "panoramic", "-o", str(out), "--set", change),
    )
    assert result.returncode == 1
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "failed"
    return record


def test_too_few_panoramas_fail_the_run(panoramic_run, tmp_path):
    record = failed_run(panoramic_run, tmp_path / "r", "frames.per_second=0.1")
    assert "at least 3" in record["reason"]
    assert (tmp_path / "r" / "views.json").is_file()  # what was done is kept


def test_too_little_registered_fails_with_the_reason(panoramic_run, tmp_path):
    record = failed_run(panoramic_run, tmp_path / "r", "sfm.min_matches=100000")
    assert "registered" in record["reason"]
    assert (tmp_path / "r" / "sfm.json").is_file()


def test_fusion_with_no_depth_is_an_error(tmp_path):
    from formats.errors import InputError
    from pipeline import fuse

    dense = tmp_path / "dense"
    dense.mkdir()
    (dense / "depths.json").write_text(
        json.dumps(
            {
                "path": "cpu-sgbm",
                "z_range_m": [0.1, 1.0],
                "depths": [{"name": "a", "valid_fraction": 0.0}],
            }
        )
    )
    insp = tmp_path / "inspection.json"
    insp.write_text(json.dumps({"section": "round", "diameter_m": 0.3, "frame_rate_hz": 2}))
    with pytest.raises(InputError, match="no depth map holds any depth"):
        fuse.main(fuse.confs["tsdf"], {"dense": dense, "inspection": insp}, tmp_path)

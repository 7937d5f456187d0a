"""`borebench run/reconstruct/score` end to end on `tiny`, and bad input to them."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BOREBENCH = Path(sys.executable).with_name("borebench")
REQUIRED = {
    "trajectory.registered_fraction",
    "trajectory.ate_rmse_sim3",
    "trajectory.ate_rmse_se3",
    "trajectory.rpe_per_m",
    "trajectory.scale_error",
    "fit.diameter_error",
    "fit.axis_angle_error",
    "surface.truth_area",
    "surface.panorama_area",
    "surface.panorama_coverage",
    "surface.panorama_coverage_seen",
    "surface.mesh_area",
    "surface.mesh_coverage",
    "panorama.displacement_median",
    "panorama.displacement_p95",
    "panorama.ncc",
    "cost.total_s",
    "cost.peak_rss_bytes",
}


def borebench(*args, cwd=None):
    return subprocess.run(
        [str(BOREBENCH), *args], capture_output=True, text=True, timeout=900, cwd=cwd
    )


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "out"
    result = borebench("run", "tiny", "-o", str(out), "--spp", "4")
    assert result.returncode == 0, result.stderr[-2000:]
    return out, result


def test_run_renders_reconstructs_and_scores(tiny_run):
    out, result = tiny_run
    run = json.loads((out / "run" / "run.json").read_text())
    assert run["status"] == "complete" and run["method"] == "videoscope-unwrap"
    assert set(run["timings_s"]) >= {"frames", "sfm", "scale", "fit", "unwrap", "stitch", "mesh"}
    for name in ("sparse/cameras.bin", "fit.json", "panorama.png", "panorama.json", "mesh.ply"):
        assert (out / "run" / name).is_file(), name
    scores = json.loads((out / "run" / "scores.json").read_text())
    metrics = {m["name"]: m for m in scores["metrics"]}
    assert set(metrics) >= REQUIRED
    assert all({"name", "value", "unit", "params"} == set(m) for m in scores["metrics"])
    # Sanity, not accuracy goals (those are measured by the bench on real-sized scenes):
    assert metrics["trajectory.registered_fraction"]["value"] > 0.8
    assert metrics["trajectory.ate_rmse_sim3"]["value"] < 0.002  # 2 mm in a 20 mm pipe
    assert metrics["surface.panorama_coverage"]["value"] > 0.5
    # The forward fisheye never images the wall beside its first position.
    seen = metrics["surface.panorama_coverage_seen"]
    assert 0.5 < seen["params"]["seen_share"] < 1 and 0.5 < seen["value"] <= 1
    assert metrics["fit.diameter_error"]["value"] < 0.05
    # tiny has no clip, so the method ran with the nominal camera (calibrate.source=auto):
    # its camera is observed/camera.json, scored against truth/camera.json.
    assert metrics["calibration.max_displacement_px"]["params"]["source"] == "nominal"
    assert metrics["calibration.max_displacement_px"]["value"] == pytest.approx(
        metrics["calibration.nominal_max_displacement_px"]["value"]
    )
    assert "calibration.reprojection_rms_px" not in metrics
    assert "trajectory.ate_rmse_sim3" in result.stdout and "mm" in result.stdout


def test_run_again_resumes_every_stage(tiny_run, tmp_path):
    out, _ = tiny_run
    run = tmp_path / "again"
    shutil.copytree(out / "run", run)
    result = borebench("reconstruct", str(out / "dataset"), "-o", str(run))
    assert result.returncode == 0, result.stderr[-2000:]
    before = json.loads((out / "run" / "run.json").read_text())
    after = json.loads((run / "run.json").read_text())
    # Skipped (same conf, same inputs), keeping the time it took when it ran.
    assert set(after["resumed_stages"]) == {
        "calibrate",
        "frames",
        "sfm",
        "scale",
        "fit",
        "unwrap",
        "stitch",
        "mesh",
    }
    assert after["timings_s"]["sfm"] == before["timings_s"]["sfm"] > 0


def test_floor_is_the_truth_pose_panorama_and_is_below_the_run(tiny_run, tmp_path):
    out, _ = tiny_run
    run = tmp_path / "floored"
    shutil.copytree(out / "run", run)
    result = borebench("score", str(out / "dataset"), str(run), "--floor")
    assert result.returncode == 0, result.stderr[-2000:]
    assert (run / "floor" / "panorama.png").is_file() and "truth-pose floor" in result.stdout
    scores = json.loads((run / "scores.json").read_text())
    metric = {m["name"]: m for m in scores["metrics"]}["panorama.displacement_median"]
    floor = metric["params"]["truth_pose_floor_m"]
    # True poses and surface on a well-textured cement wall: nearly no displacement.
    assert floor < 1e-4 and floor <= metric["value"]


def test_score_refuses_a_dataset_without_truth(tiny_run, tmp_path):
    out, _ = tiny_run
    real = tmp_path / "real"
    shutil.copytree(out / "dataset" / "observed", real / "observed")
    result = borebench("score", str(real), str(out / "run"))
    assert result.returncode == 1 and "no truth/" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_score_refuses_a_run_of_another_dataset(tiny_run, tmp_path):
    out, _ = tiny_run
    other = tmp_path / "other"
    shutil.copytree(out / "dataset", other)
    (other / "observed" / "inspection.json").write_text(
        (other / "observed" / "inspection.json").read_text().replace("cement", "concrete")
    )
    result = borebench("score", str(other), str(out / "run"))
    assert result.returncode == 1 and "another dataset" in result.stderr


@pytest.mark.parametrize("status", ["running", "failed"])
def test_score_refuses_an_unfinished_or_failed_run(tiny_run, tmp_path, status):
    """A run cut off (run.json still "running") or failed is not scored as if it were a
    result, unless asked; nothing is written when refused."""
    out, _ = tiny_run
    run = tmp_path / "run"
    shutil.copytree(out / "run", run)
    (run / "scores.json").unlink(missing_ok=True)
    record = json.loads((run / "run.json").read_text())
    record.update(status=status, reason="killed" if status == "failed" else None)
    (run / "run.json").write_text(json.dumps(record))
    result = borebench("score", str(out / "dataset"), str(run))
    assert result.returncode == 1, result.stdout[-500:]
    assert len(result.stderr.strip().splitlines()) == 1
    assert "run.json" in result.stderr and repr(status) in result.stderr
    assert "--allow-failed" in result.stderr and not (run / "scores.json").exists()
    result = borebench("score", str(out / "dataset"), str(run), "--allow-failed")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"scored a {status} run" in result.stderr
    assert json.loads((run / "scores.json").read_text())["status"] == status


@pytest.mark.parametrize(
    ("break_it", "message"),
    [
        (lambda obs: (obs / "video.mp4").unlink(), "video.mp4: missing"),
        (
            lambda obs: (obs / "video.mp4").write_bytes(b"not a video at all"),
            "not a readable video",
        ),
        (
            lambda obs: (obs / "camera.json").write_text(
                '{"model": "OPENCV_FISHEYE", "width": 64, "height": 64, "params": [1, 2]}'
            ),
            "pycolmap rejects this camera",
        ),
        (lambda obs: (obs / "camera.json").write_text("{broken"), "camera.json: not valid JSON"),
        (
            lambda obs: (obs / "inspection.json").write_text('{"section": "oval"}'),
            "field 'section' must be",
        ),
    ],
)
def test_bad_observed_input_is_one_line(tiny_run, tmp_path, break_it, message):
    out, _ = tiny_run
    data = tmp_path / "broken"
    shutil.copytree(out / "dataset" / "observed", data / "observed")
    break_it(data / "observed")
    result = borebench("reconstruct", str(data), "-o", str(tmp_path / "run"))
    assert result.returncode == 1
    assert message in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_run_and_its_outputs_as_files_get_the_same_scores(tiny_run, tmp_path):
    """One scorer: the run's trajectory (its COLMAP model, then as TUM), mesh, panorama and
    camera scored as another tool's files give the run's own metrics."""
    import numpy as np

    from formats.tum import write_tum
    from pipeline.colmap_model import poses_by_name, read_model

    out, _ = tiny_run
    run, dataset = out / "run", out / "dataset"
    own_metrics = json.loads((run / "scores.json").read_text())["metrics"]
    own = {m["name"]: m["value"] for m in own_metrics}
    own_params = {m["name"]: m["params"] for m in own_metrics}
    given = json.loads((run / "sfm.json").read_text())["frames"]
    files = ["--cloud", str(run / "mesh.ply"), "--panorama", str(run / "panorama.png")]
    files += ["--camera", str(run / "camera.json")]
    files += ["--given-frames", str(given), "--metric-scale"]
    poses = poses_by_name(read_model(run / "sparse"))
    rate = json.loads((dataset / "observed" / "inspection.json").read_text())["frame_rate_hz"]
    tum = tmp_path / "t.tum"
    write_tum(tum, np.array([int(n[:6]) / rate for n in poses]), np.array(list(poses.values())))
    for trajectory, exact in ((run / "sparse", True), (tum, False)):
        target = tmp_path / f"scored-{trajectory.suffix or 'model'}" / "scores.json"
        result = borebench(
            "score", str(dataset), "--trajectory", str(trajectory), *files, "-o", str(target)
        )
        assert result.returncode == 0, result.stderr[-2000:]
        their_metrics = json.loads(target.read_text())["metrics"]
        theirs = {m["name"]: m["value"] for m in their_metrics}
        # A run also has its fit and its cost, which files from another tool do not carry.
        expected = {k for k in own if not k.startswith(("cost.", "fit."))}
        assert set(theirs) == expected
        for name in expected - {n for n in expected if n.startswith("geometry.")}:
            # The TUM text rounds positions and quaternions to 1e-9, which moves values near
            # zero (a scale error of 1e-3) by a few 1e-9 absolute, and can carry a sample
            # that lay within 1e-9 of τ across it: a share of ~10⁶ samples moves by 1e-6
            # (CI, 2026-12-18: geometry_unrefined.fscore 0.1927319 for 0.1927305).
            tolerance = {"rel": 0} if exact else {"rel": 1e-6, "abs": 1e-7}
            if not exact and name.startswith("geometry_unrefined."):
                tolerance = {"rel": 1e-4}
            assert theirs[name] == pytest.approx(own[name], **tolerance), name
        # Open3D's multi-threaded ICP is not bitwise repeatable, and on a near-cylinder the
        # turn about the axis is hardly observed: from the TUM-rounded start it ended where
        # geometry.completeness_mean moved by 6 % (CI, 2026-12-17). So geometry values are
        # compared loosely; how they were made must be the same to the letter.
        for m in their_metrics:
            if m["name"].startswith("geometry."):
                assert m["value"] == pytest.approx(own[m["name"]], rel=0.15, abs=1e-6)
                for key in ("points", "kind", "alignment", "tau_m", "wall_points", "source"):
                    assert m["params"].get(key) == own_params[m["name"]].get(key), key
        for heatmap in ("panorama_displacement.png", "geometry_heatmap.png"):
            assert (target.parent / heatmap).is_file()


def test_stitch_makes_the_strips_unwrap_writes_and_caches_them_faithfully(tiny_run, tmp_path):
    from formats.images import read_png
    from pipeline import stitch, unwrap
    from pipeline.strip_source import strip_source

    out, _ = tiny_run
    run = out / "run"
    inputs = {
        "images": run / "sfm" / "images",
        "mask": run / "frames_mask.png",
        "sparse": run / "sparse",
        "fit": run / "fit.json",
    }
    unwrap.main(unwrap.confs["paper-strips"], inputs, tmp_path)
    plan = json.loads((tmp_path / "unwrap.json").read_text())
    assert plan["strip_images"] == "unwrap" and len(plan["strips"]) >= 10
    make = strip_source(plan, inputs, tmp_path / "unwrap.json")
    for rec in plan["strips"][::5]:
        written = read_png(tmp_path / "unwrap" / rec["name"])
        assert written.shape[0] == rec["row1"] - rec["row0"]
        assert np.array_equal(written, make(rec))
    # Strips kept from the measuring pass or made again: the same panorama, and the run's.
    for name, cache_mb in (("kept", 1024.0), ("remade", 0.0)):
        conf = stitch.confs["weighted"].model_copy(update={"cache_mb": cache_mb})
        stitch.main(conf, {**inputs, "unwrap": tmp_path / "unwrap.json"}, tmp_path / name)
    kept, remade = (read_png(tmp_path / n / "panorama.png") for n in ("kept", "remade"))
    assert np.array_equal(kept, remade) and np.array_equal(kept, read_png(run / "panorama.png"))
    assert not (run / "unwrap").exists()  # the method's own preset writes no strip images


def test_mapping_after_a_gap_goes_on_from_the_model_it_is_given(tiny_run, tmp_path):
    """Gap filling maps again from the largest model (sfm.fill_from): the frames of the
    model given keep their place, the others are registered to it."""
    import pycolmap

    from pipeline import sfm

    out, _ = tiny_run
    run = out / "run"
    shutil.copy(run / "sfm" / "database.db", tmp_path / "database.db")
    start = pycolmap.Reconstruction(run / "sfm" / "model")
    ids = sorted(start.reg_image_ids(), key=lambda i: start.images[i].name)
    for i in ids[len(ids) // 2 :]:
        start.deregister_frame(start.images[i].frame_id)
    (tmp_path / "start").mkdir()
    start.write(tmp_path / "start")
    (tmp_path / "models").mkdir()
    conf = sfm.confs["sequential-incremental"].model_copy(update={"threads": 1})
    models = sfm._map(
        conf,
        tmp_path / "database.db",
        run / "sfm" / "images",
        tmp_path / "models",
        tmp_path / "start",
    )
    best = max(models.values(), key=lambda r: r.num_reg_frames())
    assert best.num_reg_frames() == len(ids)
    kept = ids[: len(ids) // 2]
    before = np.array([start.images[i].projection_center() for i in kept])
    after = np.array([best.images[i].projection_center() for i in kept])
    spread = np.linalg.norm(before - before.mean(axis=0), axis=1).max()
    # The same gauge, not a new one: a fresh map would place and scale them anew.
    assert np.abs(after - before).max() < 0.02 * spread


def matched_pairs(db) -> set[frozenset]:
    """The pairs of frame names with matches in a COLMAP database."""
    import pycolmap

    with pycolmap.Database.open(db) as database:
        names = {im.image_id: im.name for im in database.read_all_images()}
        return {
            frozenset((names[a], names[b]))
            for a in names
            for b in names
            if a < b and database.exists_matches(a, b)
        }


def test_frames_left_out_with_no_video_frame_to_add_are_matched_again_guided(
    tiny_run, tmp_path, monkeypatch
):
    """Plumbing of sfm.guided_fallback: the first mapping is made to leave the last
    frames out (every frame of `tiny`'s video is extracted already, so there is nothing to
    fill); then the pairs with a left-out frame, and only those, are matched again,
    guided, mapping goes on from the model, and the result is kept because it registers
    more. (On a real left-out case, `tiny` at seed 18, it took 14 of 20 frames to 20:
    docs/videoscope-unwrap.md.)"""
    from pipeline import sfm

    out, _ = tiny_run
    run = out / "run"
    real_map, real_match = sfm._map, sfm._match
    calls: list[bool] = []

    def first_map_leaves_frames_out(conf, db, images, models, start=None):
        result = real_map(conf, db, images, models, start)
        if len(calls) == 1:  # the first, unguided round
            best = max(result.values(), key=lambda r: r.num_reg_frames())
            ids = sorted(best.reg_image_ids(), key=lambda i: best.images[i].name)
            for i in ids[-5:]:
                best.deregister_frame(best.images[i].frame_id)
        return result

    pairs: dict[str, set] = {}  # after the first matching; as the guided one begins

    def match(conf, db, guided=False):
        calls.append(guided)
        if guided:
            pairs["at_guided"] = matched_pairs(db)
        real_match(conf, db, guided)
        pairs.setdefault("first", matched_pairs(db))

    monkeypatch.setattr(sfm, "_map", first_map_leaves_frames_out)
    monkeypatch.setattr(sfm, "_match", match)
    inputs = {
        "frames": run / "frames",
        "camera": run / "camera.json",
        "video": out / "dataset" / "observed" / "video.mp4",
    }
    conf = sfm.confs["sequential-incremental"].model_copy(
        update={"threads": 1, "guided_fallback": True}
    )
    sfm.main(conf, inputs, tmp_path)
    record = json.loads((tmp_path / "sfm.json").read_text())
    assert calls == [False, True]
    assert record["guided_fallback"] == "kept" and record["filled_frames"] == []
    assert record["registered_fraction"] == 1.0 and record["models"] == [20]
    # The pairs matched again are those with one of the five left-out frames.
    left_out = set(sorted(record["registered"])[-5:])
    again = pairs["first"] - pairs["at_guided"]
    assert again == {p for p in pairs["first"] if p & left_out}
    assert record["guided_pairs"] == len(again) > 0
    # Where those pairs are too large a share of all, the fallback is not tried.
    calls.clear()
    sfm.main(conf.model_copy(update={"guided_max_share": 0.05}), inputs, tmp_path / "capped")
    record = json.loads((tmp_path / "capped" / "sfm.json").read_text())
    assert calls == [False] and record["guided_fallback"].startswith("not tried")
    assert record["registered_fraction"] == 15 / 20
    # Without the fallback the left-out frames stay out.
    calls.clear()
    sfm.main(conf.model_copy(update={"guided_fallback": False}), inputs, tmp_path / "off")
    record = json.loads((tmp_path / "off" / "sfm.json").read_text())
    assert calls == [False] and record["guided_fallback"] is None
    assert record["registered_fraction"] == 15 / 20


def test_a_frame_out_of_line_makes_mapping_begin_again_far_from_it(tiny_run, tmp_path, monkeypatch):
    """Plumbing of sfm.pose_check: the first mapping is made to pose a middle frame far
    off and turned (as a wrong initial pair left a frame of stress-duct-bend); the check
    finds it, the mapper begins again from a frame far from it, and the model it keeps
    has every frame in line."""
    import numpy as np
    import pycolmap

    from pipeline import sfm

    out, _ = tiny_run
    run = out / "run"
    real_map = sfm._map
    firsts: list[int] = []

    def first_map_misplaces_a_frame(conf, db, images, models, start=None, first=-1):
        result = real_map(conf, db, images, models, start, first)
        firsts.append(first)
        if len(firsts) == 1:
            best = max(result.values(), key=lambda r: r.num_reg_frames())
            ids = sorted(best.reg_image_ids(), key=lambda i: best.images[i].name)
            step = np.linalg.norm(
                best.images[ids[11]].projection_center() - best.images[ids[9]].projection_center()
            )
            frame = best.frames[best.images[ids[10]].frame_id]
            c, s = np.cos(1.2), np.sin(1.2)
            turn = pycolmap.Rotation3d(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))
            pose = frame.rig_from_world
            frame.rig_from_world = pycolmap.Rigid3d(
                turn * pose.rotation, pose.translation + [0.0, 50 * step, 0.0]
            )
        return result

    monkeypatch.setattr(sfm, "_map", first_map_misplaces_a_frame)
    inputs = {
        "frames": run / "frames",
        "camera": run / "camera.json",
        "video": out / "dataset" / "observed" / "video.mp4",
    }
    conf = sfm.confs["sequential-incremental"].model_copy(update={"threads": 1})
    sfm.main(conf, inputs, tmp_path)
    record = json.loads((tmp_path / "sfm.json").read_text())
    check = record["pose_check"]
    misplaced = sorted(record["registered"])[10]
    assert check["out_of_line"] == [misplaced] and check["left_out"] == []
    assert check["mapped_again_from"] is not None and firsts[1] >= 0
    far = abs(int(check["mapped_again_from"][:6]) - int(misplaced[:6]))
    assert far >= 5  # the 11th of 20 frames: the farthest is 10 away, half as far at least
    assert record["registered_fraction"] == 1.0
    model = pycolmap.Reconstruction(tmp_path / "sfm" / "model")
    assert sfm.out_of_line(conf, model) == []
    # Without the check the misplaced frame stays.
    firsts.clear()
    sfm.main(conf.model_copy(update={"pose_check": False}), inputs, tmp_path / "off")
    record = json.loads((tmp_path / "off" / "sfm.json").read_text())
    assert record["pose_check"] is None and len(firsts) == 1
    model = pycolmap.Reconstruction(tmp_path / "off" / "sfm" / "model")
    assert sfm.out_of_line(conf, model) == [misplaced]

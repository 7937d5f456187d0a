"""The shared file contract (formats/): atomic writes, names, grids, centrelines, observed
files, TUM, PNG, PLY, video and versions, each read back and each bad input one line."""

from __future__ import annotations

import json
import math
import os
import stat

import numpy as np
import pytest

from formats import centreline, files, grid, images, names, observed, ply, tum, versions, video
from formats.errors import BoreBenchError, InputError


def one_line(err) -> str:
    message = str(err.value)
    assert "\n" not in message
    return message


# --------------------------------------------------------------------------- files


def test_an_atomic_write_replaces_the_whole_file_or_leaves_the_old_one(tmp_path):
    path = tmp_path / "a" / "out.json"
    files.write_json(path, {"v": 1})
    os.chmod(path, 0o640)
    with pytest.raises(RuntimeError), files.atomic_path(path) as tmp:
        tmp.write_text('{"v": 2, "half')
        raise RuntimeError("interrupted")
    assert json.loads(path.read_text()) == {"v": 1}
    assert sorted(p.name for p in path.parent.iterdir()) == ["out.json"]  # no leftovers
    files.write_json(path, {"v": 3})
    assert json.loads(path.read_text()) == {"v": 3}
    assert stat.S_IMODE(path.stat().st_mode) == 0o640  # the mode of the file it replaced


def test_temporary_files_are_hidden_from_frame_listings_and_keep_the_name_when_asked(tmp_path):
    with files.atomic_path(tmp_path / "000001.png") as tmp:
        assert tmp.name.startswith(".") and tmp.name.endswith(".tmp")
        tmp.write_bytes(b"x")
        assert names.frame_names(tmp_path) == []
    with files.atomic_path(tmp_path / "mesh.ply", keep_name=True) as tmp:
        assert tmp.name == "mesh.ply" and tmp.parent.name.startswith(".")
        tmp.write_bytes(b"ply")
    assert (tmp_path / "mesh.ply").read_bytes() == b"ply"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000001.png", "mesh.ply"]


def test_a_path_that_cannot_be_written_is_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError) as err:
        files.write_json(tmp_path / "file" / "scores.json", {})
    assert one_line(err).startswith(f"{tmp_path / 'file' / 'scores.json'}: cannot be written")


def test_json_reads_name_the_file_and_what_it_should_be(tmp_path):
    with pytest.raises(InputError) as err:
        files.read_json(tmp_path / "no.json", "a run's run.json")
    assert one_line(err).startswith(f"{tmp_path / 'no.json'}: missing (expected a run's")
    (tmp_path / "bad.json").write_text("{broken")
    with pytest.raises(InputError, match="not valid JSON"):
        files.read_json(tmp_path / "bad.json", "x")
    (tmp_path / "list.json").write_text("[1]")
    with pytest.raises(InputError, match="expected a JSON object"):
        files.read_json_object(tmp_path / "list.json", "x")
    with pytest.raises(ValueError):
        files.write_json(tmp_path / "nan.json", {"v": math.nan}, allow_nan=False)


def test_every_input_error_is_a_borebench_error():
    assert issubclass(InputError, BoreBenchError)


# --------------------------------------------------------------------------- names


def test_frame_names_are_the_video_index():
    assert names.frame_name(123) == "000123.png" and names.frame_index("000123.png") == 123
    assert names.frame_name(7, ".npy") == "000007.npy"
    with pytest.raises(ValueError):
        names.frame_index("front/abc.png")
    assert names.number_in_name("img_0042.jpg") == 42 and names.number_in_name("x.png") is None


def test_frame_listing_is_in_video_order_and_only_frames(tmp_path):
    for n in ("000010.png", "000002.png", "mask.png", "000003.npy"):
        (tmp_path / n).write_bytes(b"")
    assert names.frame_names(tmp_path) == ["000002.png", "000010.png"]


# --------------------------------------------------------------------------- grids


def test_a_grid_round_trips_and_bad_fields_are_named(tmp_path):
    g = grid.SThetaGrid(1000.0, 0.25, 0.0628, 63, 40, "round")
    path = tmp_path / "pano.json"
    files.write_json(path, g.to_json(origin="test"))
    back, data = grid.read_grid(path)
    assert back == g and data["origin"] == "test" and data["coords"] == "s-theta"
    assert back.row_s()[0] == pytest.approx(0.25 + 0.5 / 1000)
    assert back.cell_area_m2 == pytest.approx(0.0628 / 63 / 1000)
    for field, value, words in [
        ("px_per_m", "10", "field 'px_per_m' must be a number"),
        ("width_px", 0, "field 'width_px' must be a positive number"),
        ("coords", "x-y", "field 'coords' must be 's-theta'"),
    ]:
        data = g.to_json() | {field: value}
        with pytest.raises(InputError) as err:
            grid.SThetaGrid.from_json(data, "p.json")
        assert one_line(err).startswith("p.json: ") and words in str(err.value)


def test_a_centreline_with_samples_of_unequal_length_is_refused(tmp_path):
    s = np.linspace(0, 1, 3)
    pts = np.c_[s, 0 * s, 0 * s]
    data = centreline.centreline_json(s, pts, pts, pts, "round", np.full((3, 2), 0.02))
    centreline.write_centreline(tmp_path / "c.json", data)
    assert centreline.read_centreline(tmp_path / "c.json")["diameters"] == [0.02] * 3
    with pytest.raises(InputError, match="field 'ups' has 2 samples, 's' has 3"):
        centreline.check_centreline({**data, "ups": data["ups"][:2]}, "c.json")
    with pytest.raises(InputError, match="field 'widths'"):
        centreline.check_centreline({**data, "section": "box"}, "c.json")


# --------------------------------------------------------------------------- observed


def test_observed_files_are_checked_on_write_and_on_read(tmp_path):
    cam = {
        "model": "OPENCV_FISHEYE",
        "width": 64,
        "height": 64,
        "params": [30, 30, 32, 32, 0, 0, 0, 0],
    }
    observed.write_camera(tmp_path / "camera.json", cam)
    assert observed.read_camera(tmp_path / "camera.json").model.name == "OPENCV_FISHEYE"
    with pytest.raises(InputError, match="pycolmap rejects this camera"):
        observed.write_camera(tmp_path / "bad.json", {**cam, "params": [1, 2]})
    assert not (tmp_path / "bad.json").exists()
    insp = {"section": "box", "width_m": 0.02, "height_m": 0.01, "frame_rate_hz": 30}
    observed.write_inspection(tmp_path / "inspection.json", insp)
    read = observed.read_inspection(tmp_path / "inspection.json")
    assert read.size == 0.02 and read.perimeter == pytest.approx(0.06) and not read.changes_size
    with pytest.raises(InputError) as err:
        observed.inspection_from_json({**insp, "height_m": -1}, "i.json")
    assert one_line(err) == "i.json: field 'height_m' must be a positive finite number, got -1"
    with pytest.raises(InputError, match="'width_m' must be a positive finite number, got inf"):
        observed.inspection_from_json({**insp, "width_m": float("inf")}, "i.json")
    assert read.camera_lenses == 1  # not given: one lens
    two = observed.inspection_from_json({**insp, "probe": {"camera_lenses": 2}}, "i.json")
    assert two.camera_lenses == 2
    with pytest.raises(InputError) as err:
        observed.inspection_from_json({**insp, "probe": {"camera_lenses": 3}}, "i.json")
    assert one_line(err) == "i.json: field 'probe.camera_lenses' must be 1 or 2, got 3"
    with pytest.raises(InputError, match=r"'params' must be finite numbers, got params\[1\] = nan"):
        observed.camera_from_json(
            {**cam, "params": [cam["params"][0], float("nan"), *cam["params"][2:]]}, "c.json"
        )


def test_the_observed_hash_is_the_content_of_the_observed_files(tmp_path):
    (tmp_path / "camera.json").write_text("{}")
    before = observed.observed_hash(tmp_path)
    (tmp_path / "notes.txt").write_text("not part of the input")
    assert observed.observed_hash(tmp_path) == before
    (tmp_path / "camera.json").write_text("{ }")
    assert observed.observed_hash(tmp_path) != before


# --------------------------------------------------------------------------- TUM


def rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_tum_round_trips_poses_and_quaternions(tmp_path):
    poses = np.tile(np.eye(4), (4, 1, 1))
    for k, angle in enumerate((0.0, 1.0, math.pi, -2.5)):
        poses[k, :3, :3] = rotation(angle)
        poses[k, :3, 3] = [k, -k, 0.5 * k]
    tum.write_tum(tmp_path / "t.tum", np.arange(4) / 10, poses)
    times, back, lines = tum.read_tum(tmp_path / "t.tum")
    assert np.allclose(times, np.arange(4) / 10) and lines.tolist() == [1, 2, 3, 4]
    assert np.abs(back - poses).max() < 1e-8
    q = tum.matrix_to_quat(rotation(1.0))
    assert np.allclose(tum.quat_to_matrix(q[None])[0], rotation(1.0))


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ("0 1 2 3 0 0 0", "line 3 has 7 fields, expected 8"),
        ("0 1 2 x 0 0 0 1", "line 3 holds a field that is not a number"),
        ("0 1 2 nan 0 0 0 1", "line 3 holds a non-finite number"),
        ("0 1 2 3 0 0 0 0", "line 3 has a zero quaternion"),
    ],
)
def test_a_bad_tum_line_is_named_by_its_number(tmp_path, line, words):
    path = tmp_path / "t.tum"
    path.write_text(f"# header\n0 0 0 0 0 0 0 1\n{line}\n")
    with pytest.raises(InputError) as err:
        tum.read_tum(path)
    assert one_line(err) == f"{path}: {words}" + (
        " 'timestamp tx ty tz qx qy qz qw'" if "fields" in words else ""
    )


def test_a_tum_file_without_poses_or_missing_is_refused(tmp_path):
    (tmp_path / "empty.tum").write_text("# nothing\n\n")
    with pytest.raises(InputError, match="no poses"):
        tum.read_tum(tmp_path / "empty.tum")
    with pytest.raises(InputError, match="missing"):
        tum.read_tum(tmp_path / "none.tum")


# --------------------------------------------------------------------------- images, PLY


@pytest.mark.parametrize(
    "image",
    [
        np.arange(48, dtype=np.uint8).reshape(4, 4, 3),
        np.arange(64, dtype=np.uint8).reshape(4, 4, 4),
        np.arange(16, dtype=np.uint8).reshape(4, 4),
        (np.arange(16, dtype=np.uint16) * 4000).reshape(4, 4),
    ],
)
def test_png_round_trips_in_rgb_order(tmp_path, image):
    images.write_png(tmp_path / "i.png", image)
    back = images.read_png(tmp_path / "i.png")
    assert back.dtype == image.dtype and np.array_equal(back, image)


def test_read_rgba_gives_any_8_bit_png_as_rgba(tmp_path):
    rgb = np.arange(48, dtype=np.uint8).reshape(4, 4, 3)
    grey = np.arange(16, dtype=np.uint8).reshape(4, 4)
    rgba = np.arange(64, dtype=np.uint8).reshape(4, 4, 4)
    for name, image in (("rgb", rgb), ("grey", grey), ("rgba", rgba)):
        images.write_png(tmp_path / f"{name}.png", image)
    assert np.array_equal(images.read_rgba(tmp_path / "rgba.png"), rgba)
    back = images.read_rgba(tmp_path / "rgb.png")
    assert np.array_equal(back[..., :3], rgb) and (back[..., 3] == 255).all()
    back = images.read_rgba(tmp_path / "grey.png")
    assert np.array_equal(back[..., 1], grey) and (back[..., 3] == 255).all()
    images.write_png(tmp_path / "deep.png", (np.arange(16, dtype=np.uint16) * 4000).reshape(4, 4))
    with pytest.raises(InputError, match="deep.png: not a readable 8-bit image"):
        images.read_rgba(tmp_path / "deep.png")


def test_an_unreadable_image_is_an_input_error(tmp_path):
    (tmp_path / "x.png").write_text("no")
    with pytest.raises(InputError, match="not a readable image"):
        images.read_png(tmp_path / "x.png")


def test_ply_meshes_round_trip_and_bad_files_are_named(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5]], float)
    f = np.array([[0, 1, 2]])
    ply.write_mesh_ply(tmp_path / "m.ply", v, f, normals=np.tile([0, 0, 1.0], (3, 1)))
    vertices, triangles = ply.read_ply(tmp_path / "m.ply")
    assert np.array_equal(vertices, v) and np.array_equal(triangles, f)
    (tmp_path / "bad.ply").write_text("not a ply")
    with pytest.raises(InputError, match="not a PLY file"):
        ply.read_ply(tmp_path / "bad.ply")


# --------------------------------------------------------------------------- video


def test_video_round_trips_frames_at_a_stride_and_refuses_garbage(tmp_path):
    frames = [np.full((32, 48, 3), 20 * k, np.uint8) for k in range(6)]
    path = tmp_path / "v.mp4"
    assert video.write_video(path, iter(frames), 10.0) == 6
    assert video.count_frames(path) == 6 and video.frame_rate(path) == pytest.approx(10.0)
    read = list(video.read_frames(path, stride=2))
    assert [k for k, _, _ in read] == [0, 2, 4]
    assert all(abs(float(img.mean()) - 20 * k) < 3 for k, _, img in read)
    assert [k for k, _, _ in video.read_frames(path, only={1, 5})] == [1, 5]
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="not a readable video"):
        video.check_video(tmp_path / "bad.mp4")


# --------------------------------------------------------------------------- versions


def test_versions_name_borebench_its_libraries_and_python():
    v = versions.versions("pycolmap", "numpy")
    assert {"borebench", "pycolmap", "numpy", "python"} <= set(v)
    if versions.git_state() is not None:  # a checkout
        assert v["git_commit"].split("-")[0] == versions.git_commit()
    assert len(versions.source_hash("pipeline")) == 16

"""Scoring other tools' outputs (bench.outputs.load_files through the one scorer) and
exporting datasets for them (bench.export), on the tiny preset (read only) with inputs of
known error built in tmp_path."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import pipeline  # noqa: F401  (OpenCV before pycolmap)
from bench.export import export_dataset
from bench.score import score_files
from bench.truth import ScoreError, load_truth
from formats.errors import InputError

TINY = Path()  # the rendered `tiny` dataset, set by _tiny below


@pytest.fixture(scope="module", autouse=True)
def _tiny(tiny_dataset):
    global TINY
    TINY = tiny_dataset


def score_external(dataset: Path, **files) -> dict:
    return score_files(dataset, **files)[0]


def values(scores: dict) -> dict[str, float]:
    return {m["name"]: m["value"] for m in scores["metrics"]}


def params(scores: dict, name: str) -> dict:
    return next(m["params"] for m in scores["metrics"] if m["name"] == name)


def rotation(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_quat()


# A tool's frame: x_tool = S R x_truth + T.
S, R, T = 3.7, rotation([1, -2, 0.5], 0.9), np.array([0.4, -1.2, 2.0])


def write_tum(path: Path, times, poses) -> Path:
    lines = ["# t tx ty tz qx qy qz qw"]
    for t, p in zip(times, poses, strict=True):
        q = matrix_to_quat(p[:3, :3])
        lines.append(" ".join(f"{v:.12g}" for v in [t, *p[:3, 3], *q]))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def truth():
    return load_truth(TINY)


def tool_poses(truth, noise: float, seed: int = 0) -> np.ndarray:
    """The true poses with noise on the centres, in the tool's frame."""
    rng = np.random.default_rng(seed)
    poses = truth.poses.copy()
    centres = poses[:, :3, 3] + rng.normal(0, noise, (len(poses), 3))
    poses[:, :3, 3] = S * centres @ R.T + T
    poses[:, :3, :3] = R @ poses[:, :3, :3]
    return poses


def test_tum_with_noise_and_a_similarity_scores_the_noise(tmp_path, truth):
    noise = 5e-5
    poses = tool_poses(truth, noise)
    rate = 10.0
    times = np.arange(len(poses)) / rate  # video times: the truth's are mid-exposure
    scores = score_external(TINY, trajectory=write_tum(tmp_path / "t.tum", times, poses))
    v = values(scores)
    assert scores["status"] == "complete" and scores["method"] == "external"
    assert v["trajectory.registered_fraction"] == 1.0
    # RMSE of 3-D noise after fitting 7 parameters to 20 centres: about √3 σ √(1 - 7/60)
    assert v["trajectory.ate_rmse_sim3"] == pytest.approx(math.sqrt(3) * noise, rel=0.35)
    sim3 = np.array(params(scores, "trajectory.ate_rmse_sim3")["matrix"])
    assert np.linalg.det(sim3[:3, :3]) ** (1 / 3) == pytest.approx(1 / S, rel=1e-2)
    # No metric scale claimed: no SE(3) figures (they would measure the tool's units).
    metric_only = {"trajectory.ate_rmse_se3", "trajectory.rpe_per_m", "trajectory.scale_error"}
    assert not metric_only & set(v)
    tum = write_tum(tmp_path / "t.tum", times, poses)
    v = values(score_files(TINY, trajectory=tum, metric=True)[0])
    assert v["trajectory.ate_rmse_se3"] > 10 * v["trajectory.ate_rmse_sim3"]  # scale is wrong
    assert v["trajectory.scale_error"] == pytest.approx(abs(1 / S - 1), rel=0.05)
    # Half the frames registered: the fraction is of the video's frames.
    half = write_tum(tmp_path / "half.tum", times[::2], poses[::2])
    v = values(score_external(TINY, trajectory=half))
    assert v["trajectory.registered_fraction"] == 0.5


def test_colmap_model_of_the_true_poses_scores_zero(tmp_path, truth):
    import pycolmap

    v = values(score_files(TINY, trajectory=TINY / "truth" / "model", metric=True)[0])
    assert v["trajectory.registered_fraction"] == 1.0
    assert v["trajectory.ate_rmse_sim3"] < 1e-8 and v["trajectory.ate_rmse_se3"] < 1e-8
    # A text model whose images are named otherwise, with four frames not registered.
    rec = pycolmap.Reconstruction(str(TINY / "truth" / "model"))
    for image in list(rec.images.values()):
        index = int(Path(image.name).stem)
        image.name = f"frame_{index}.jpg"
        if index in (0, 5, 6, 19):
            rec.deregister_frame(image.frame_id)
    model = tmp_path / "sparse" / "0"
    model.mkdir(parents=True)
    rec.write_text(str(model))
    v = values(score_external(TINY, trajectory=tmp_path / "sparse"))  # finds sparse/0
    assert v["trajectory.registered_fraction"] == pytest.approx(16 / 20)
    assert v["trajectory.ate_rmse_sim3"] < 1e-8


def write_cloud(path: Path, points: np.ndarray) -> Path:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    assert o3d.io.write_point_cloud(str(path), cloud)
    return path


@pytest.fixture(scope="module")
def wall_cloud(truth) -> np.ndarray:
    """Points on the truth surface, every ~0.07 mm (well under τ = 0.2 mm)."""
    from bench.metrics.surface import sample_mesh

    return sample_mesh(*truth.surface(), spacing=7e-5, seed=1)


def inward(truth, points: np.ndarray, distance: float) -> np.ndarray:
    """Points moved toward the pipe's axis by `distance`."""
    cl = np.asarray(truth.centreline["points"])
    tan = np.asarray(truth.centreline["tangents"])
    i = truth._nearest_sample(points)
    d = points - cl[i]
    d -= (d * tan[i]).sum(1, keepdims=True) * tan[i]
    return points - distance * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_the_traversed_area_is_the_truth_surface_in_range(truth):
    """One definition of the traversed wall: the truth triangles projecting into the range
    (here 10–30 mm along tiny's straight 20 mm bore, clear of its defects: π D L)."""
    from bench.score import traversed_area

    s0 = float(truth.centreline["s"][0])
    area = traversed_area(truth, s0 + 0.010, s0 + 0.030)
    assert area == pytest.approx(math.pi * 0.020 * 0.020, rel=2e-3)


def test_cloud_on_the_truth_surface_and_shifted_by_2_mm(tmp_path, truth, wall_cloud):
    scores = score_external(TINY, cloud=write_cloud(tmp_path / "on.ply", wall_cloud))
    v = values(scores)
    assert v["geometry.accuracy_mean"] < 1e-6 and v["geometry.accuracy_p95"] < 1e-6
    assert v["geometry.completeness_mean"] < 3e-4
    assert v["geometry.fscore"] > 0.999 and v["geometry.recall"] > 0.999
    tau = params(scores, "geometry.fscore")["tau_m"]
    assert tau == pytest.approx(0.01 * 0.02)  # 1 % of the bore
    assert params(scores, "geometry.accuracy_mean")["alignment"] == "none (as given) + ICP at τ"
    assert "surface.mesh_area" not in v  # a cloud has no area

    shifted = write_cloud(tmp_path / "in.ply", inward(truth, wall_cloud, 2e-3))
    v = values(score_external(TINY, cloud=shifted))
    assert v["geometry_unrefined.accuracy_median"] == pytest.approx(2e-3, abs=2e-5)
    assert v["geometry_unrefined.accuracy_mean"] == pytest.approx(2e-3, abs=1e-4)
    # 10 τ off: ICP's coarsest round reaches 4 τ, so it pulls some of the way, not onto it.
    assert 2e-3 - 4 * tau < v["geometry.accuracy_median"] <= 2e-3 + 2e-5
    unrefined = v["geometry_unrefined.precision"], v["geometry_unrefined.fscore"]
    assert max(unrefined) < 0.05  # 2 mm > τ = 0.2 mm
    assert v["geometry.deviation_mean"] < -2e-3 + 4 * tau  # still inside the wall


def test_cloud_in_the_tool_frame_is_aligned_by_its_trajectory(tmp_path, truth, wall_cloud):
    tum = write_tum(tmp_path / "t.tum", truth.times, tool_poses(truth, 0.0))
    cloud = write_cloud(tmp_path / "c.ply", S * wall_cloud @ R.T + T)
    scores = score_external(TINY, trajectory=tum, cloud=cloud, method="orb-slam")
    v = values(scores)
    assert scores["method"] == "orb-slam"
    assert params(scores, "geometry.accuracy_mean")["alignment"].startswith(
        "sim3 from the trajectory"
    )
    assert v["geometry.accuracy_p95"] < 1e-6 and v["geometry.fscore"] > 0.999
    v = values(score_external(TINY, cloud=cloud))  # unaligned: far from the truth
    assert v["geometry.accuracy_median"] > 0.1 and v["geometry.fscore"] == 0.0


def test_mesh_is_sampled_and_its_area_reported(tmp_path, truth):
    import open3d as o3d

    from bench.metrics.surface import mesh_area

    vertices, triangles = truth.surface()
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(inward(truth, vertices, 1e-4)),
        o3d.utility.Vector3iVector(triangles),
    )
    path = tmp_path / "mesh.ply"
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    scores = score_external(TINY, cloud=path)
    v = values(scores)
    assert v["surface.mesh_area"] == pytest.approx(
        mesh_area(np.asarray(mesh.vertices), triangles), rel=1e-6
    )
    assert v["surface.mesh_area"] < mesh_area(vertices, triangles)  # smaller radius
    assert params(scores, "geometry.accuracy_mean")["kind"] == "mesh"
    assert v["geometry.accuracy_median"] == pytest.approx(1e-4, abs=2e-5)
    assert v["geometry.completeness_mean"] == pytest.approx(1e-4, abs=3e-5)
    assert v["geometry.fscore"] > 0.95  # 0.1 mm < τ = 0.2 mm


def test_the_atlas_as_a_panorama_matches_itself(tmp_path):
    import shutil

    png = shutil.copyfile(TINY / "truth" / "atlas.png", tmp_path / "pano.png")
    shutil.copyfile(TINY / "truth" / "atlas.json", tmp_path / "pano.json")  # found by name
    v = values(score_external(TINY, panorama=png))
    assert v["panorama.ncc"] > 0.99
    assert v["panorama.displacement_median"] < 1e-5
    assert v["surface.panorama_coverage"] == pytest.approx(1.0)
    assert not list(TINY.rglob("panorama_displacement.png"))  # nothing written there


@pytest.fixture(scope="module")
def exported_images(tmp_path_factory) -> Path:
    return export_dataset(TINY, "images", tmp_path_factory.mktemp("x") / "images_out")


def test_export_images_gives_every_frame(exported_images, truth, tmp_path):
    import cv2

    names = sorted(p.name for p in (exported_images / "images").iterdir())
    assert names == [f"{i:06d}.png" for i in range(len(truth.times))] and len(names) == 20
    assert cv2.imread(str(exported_images / "images" / names[0])).shape == (256, 256, 3)
    assert not exported_images.with_name("images_out.partial").exists()
    out = export_dataset(TINY, "images", tmp_path / "s", stride=3)
    assert sorted(p.name for p in (out / "images").iterdir()) == [
        f"{i:06d}.png" for i in range(0, 20, 3)
    ]


def test_export_colmap_has_the_nominal_camera(tmp_path):
    import json

    import pycolmap

    out = export_dataset(TINY, "colmap", tmp_path / "c", stride=10)
    assert len(list((out / "images").glob("*.png"))) == 2
    rec = pycolmap.Reconstruction(str(out / "sparse" / "0"))
    cam = rec.cameras[1]
    want = json.loads((TINY / "observed" / "camera.json").read_text())
    assert cam.model.name == want["model"] and (cam.width, cam.height) == (256, 256)
    assert np.allclose(cam.params, want["params"], rtol=1e-12)
    assert rec.num_images() == 0 and rec.num_points3D() == 0


def test_export_tum_round_trips(tmp_path):
    out = export_dataset(TINY, "tum", tmp_path / "t")
    tum = out / "trajectory.tum"
    assert tum.read_bytes() == (TINY / "truth" / "trajectory.tum").read_bytes()
    v = values(score_files(TINY, trajectory=tum, metric=True)[0])
    assert v["trajectory.registered_fraction"] == 1.0 and v["trajectory.ate_rmse_se3"] < 1e-8


def test_export_refusals(tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "observed").symlink_to(TINY / "observed")
    with pytest.raises(InputError, match="no truth/trajectory.tum") as err:
        export_dataset(bare, "tum", tmp_path / "t")
    assert str(bare) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError, match="expected one of colmap, images, tum"):
        export_dataset(TINY, "nerf", tmp_path / "n")
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="exists"):
        export_dataset(TINY, "tum", full)
    assert (full / "keep.txt").read_text() == "mine"
    export_dataset(TINY, "tum", full, overwrite=True)
    assert [p.name for p in full.iterdir()] == ["trajectory.tum"]
    assert not (tmp_path / "t").exists() and not (tmp_path / "t.partial").exists()


def bad_inputs(tmp_path: Path) -> dict[str, tuple[dict, Path, str]]:
    truth_lines = (TINY / "truth" / "trajectory.tum").read_text().splitlines()
    short = tmp_path / "short.tum"
    short.write_text("\n".join(truth_lines[:2] + [" ".join(truth_lines[2].split()[:7])]) + "\n")
    late = tmp_path / "late.tum"
    late.write_text("\n".join(truth_lines[:3] + ["99.0 0 0 0 0 0 0 1"]) + "\n")
    garbage = tmp_path / "garbage.ply"
    garbage.write_text("not a point cloud\n")
    empty_ply = tmp_path / "empty.ply"
    empty_ply.write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    empty = tmp_path / "empty_model"
    empty.mkdir()
    broken = tmp_path / "broken_model"
    broken.mkdir()
    for name in ("cameras.bin", "images.bin", "points3D.bin"):
        (broken / name).write_bytes(b"\x07garbage")
    return {
        "missing trajectory": ({"trajectory": tmp_path / "no.tum"}, tmp_path / "no.tum", "missing"),
        "7 fields": ({"trajectory": short}, short, "line 3 has 7 fields, expected 8"),
        "no frame's time": ({"trajectory": late}, late, "line 4: timestamp 99"),
        "not a PLY": ({"cloud": garbage}, garbage, "not a PLY file"),
        "empty PLY": ({"cloud": empty_ply}, empty_ply, "unreadable or empty PLY"),
        "missing cloud": ({"cloud": tmp_path / "no.ply"}, tmp_path / "no.ply", "missing"),
        "bad COLMAP": ({"trajectory": broken}, broken, "not a COLMAP model pycolmap can read"),
        "empty COLMAP": ({"trajectory": empty}, empty, "not a COLMAP model pycolmap can read"),
        "no pano json": ({"panorama": garbage}, garbage.with_suffix(".json"), "missing"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing trajectory",
        "7 fields",
        "no frame's time",
        "not a PLY",
        "empty PLY",
        "missing cloud",
        "bad COLMAP",
        "empty COLMAP",
        "no pano json",
    ],
)
def test_bad_inputs_are_one_line_naming_the_file(tmp_path, case):
    kwargs, path, words = bad_inputs(tmp_path)[case]
    with pytest.raises(ScoreError) as err:
        score_external(TINY, **kwargs)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and words in message and "\n" not in message


def test_nothing_to_score_and_no_truth(tmp_path):
    with pytest.raises(ScoreError, match="nothing to score"):
        score_external(TINY)
    with pytest.raises(ScoreError, match="no truth/"):
        score_external(tmp_path, trajectory=TINY / "truth" / "trajectory.tum")

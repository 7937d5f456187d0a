"""Sweeps: matrix validation, and a real 2-worker Dask LocalCluster sweep of `tiny` with
one job made to fail."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.history import History
from bench.sweep import SweepError, expand, load_matrix, reconstruct_args, run_sweep
from sim.spec import SCENES_DIR


def write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "body, message",
    [
        ('name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\ncolour = 1\n', "colour"),
        ('name = "m"\nscenes = ["nowhere"]\nmethods = ["videoscope-unwrap"]\n', "scenes[0]"),
        ('name = "m"\nscenes = ["tiny"]\nmethods = ["magic"]\n', "methods[0]: unknown method"),
        ('name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\nseeds = "1"\n', "seeds"),
        ('name = "m"\nscenes = ["tiny"\n', "not valid TOML"),
        (
            'name = "m"\nscenes = ["tiny"]\nmethods = ["panoramic"]\n[set]\ncopper-15mm = []\n',
            "set.copper-15mm: not one of the matrix's scenes",
        ),
        (
            'name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
            '[[factors]]\nfield = "wall.richnes"\nlevels = [0.5]\n',
            "factors[0] (wall.richnes = 0.5) on tiny: ",
        ),
        (
            'name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
            '[[factors]]\nfield = "wall.richness"\nlevels = [0.5, 3]\n',
            "factors[0] (wall.richness = 3) on tiny: ",
        ),
        (
            'name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
            '[[factors]]\nfield = "wall/richness"\nlevels = [0.5]\n',
            "factors[0].field: String should match pattern",
        ),
    ],
)
def test_bad_matrix_is_one_line_naming_file_and_field(tmp_path, body, message):
    path = write(tmp_path / "matrix.toml", body)
    with pytest.raises(SweepError) as err:
        load_matrix(path)
    assert str(err.value).startswith(str(path)) and message in str(err.value)
    assert "\n" not in str(err.value)


def test_factors_expand_to_every_level_of_each_with_the_rest_of_the_scene_as_it_is(tmp_path):
    from bench.sweep import _render_args, dataset_dir

    path = write(
        tmp_path / "m.toml",
        'name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\nseeds = [1, 2]\n'
        '[[factors]]\nfield = "wall.richness"\nlevels = [1.0, 0.2]\n'
        '[[factors]]\nfield = "motion.offset"\nlevels = ["3 mm"]\n',
    )
    jobs = expand(load_matrix(path))
    assert len(jobs) == 6 and len({j.key for j in jobs}) == 6
    assert {j.label for j in jobs} == {
        "tiny@wall.richness=1.0",
        "tiny@wall.richness=0.2",
        "tiny@motion.offset=3 mm",
    }
    offset = next(j for j in jobs if j.changes == (("motion.offset", "3 mm"),))
    assert _render_args(offset, Path("d"))[-2:] == ["--set", 'motion.offset="3 mm"']
    # Each level is its own dataset (its own spec hash), under the scene's own name.
    folders = {dataset_dir(tmp_path, j)[0] for j in jobs}
    assert len(folders) == 6 and all(f.name.startswith("tiny-") for f in folders)


def test_matrix_expands_to_every_scene_method_and_seed(tmp_path):
    path = write(
        tmp_path / "m.toml",
        'name = "m"\nscenes = ["tiny", "copper-15mm"]\nmethods = ["videoscope-unwrap"]\n'
        "seeds = [1, 2, 3]\n[render]\nspp = 2\n",
    )
    jobs = expand(load_matrix(path))
    assert len(jobs) == 6 and len({j.key for j in jobs}) == 6
    assert all(j.render == {"spp": 2} for j in jobs)


def test_a_scene_set_reaches_only_that_scenes_reconstruct(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(
        'name = "m"\nscenes = ["tiny-360", "pvc-drain"]\nmethods = ["panoramic"]\n'
        '[set]\npvc-drain = ["frames.per_second=10"]\n'
    )
    jobs = expand(load_matrix(path))
    assert {j.set for j in jobs if j.scene == "pvc-drain"} == {("frames.per_second=10",)}
    assert {j.set for j in jobs if j.scene == "tiny-360"} == {()}
    drain = next(j for j in jobs if j.scene == "pvc-drain")
    args = reconstruct_args(drain, Path("d"), Path("r"))
    assert args[-2:] == ["--set", "frames.per_second=10"] and args[:2] == ["reconstruct", "d"]


@pytest.mark.parametrize("name", ["quick", "nightly", "nightly-360", "nightly-laser", "robustness"])
def test_shipped_matrices_load(name):
    import bench

    matrix = load_matrix(Path(bench.__file__).parent / f"{name}.toml")
    jobs = expand(matrix)
    assert jobs and len({j.key for j in jobs}) == len(jobs)


@pytest.mark.slow
def test_dask_sweep_records_a_failure_and_resumes(tmp_path):
    # A tiny pipe with two frames: it renders, but SfM cannot work with it.
    broken = write(
        tmp_path / "broken.toml",
        (SCENES_DIR / "tiny.toml").read_text().replace('name = "tiny"', 'name = "broken"'),
    )
    text = broken.read_text()
    assert "[render]" in text
    broken.write_text(text.replace("[render]", "[render]\nframes = 2", 1))
    matrix = load_matrix(
        write(
            tmp_path / "m.toml",
            f'name = "dask-test"\nscenes = ["tiny", "{broken}"]\n'
            'methods = ["videoscope-unwrap"]\nseeds = [7]\njob_threads = 1\n[render]\nspp = 4\n',
        )
    )
    out = tmp_path / "sweep"
    first = run_sweep(matrix, out, dask_workers=2)
    assert (first.done, first.failed) == (1, 1)
    with History(out / "results.sqlite") as history:
        sweep_id = history.find_sweep("dask-test")
        jobs = {j["scene"]: j for j in history.jobs(sweep_id)}
        assert jobs["tiny"]["status"] == "complete"
        assert jobs[str(broken)]["status"] == "failed" and jobs[str(broken)]["reason"]
        names = {m["name"] for m in history.metrics(sweep_id) if m["scene"] == "tiny"}
        assert "surface.panorama_coverage" in names
    # The job was held to its one thread (the matrix's job_threads): pycolmap was told so.
    sfm = json.loads((Path(jobs["tiny"]["run_dir"]) / "sfm.json").read_text())
    assert sfm["threads"] == 1
    # Again: the finished job is skipped, the failed one tried again (and fails again).
    again = run_sweep(matrix, out, workers=1)
    assert (again.skipped, again.done, again.failed) == (1, 0, 1)


def test_unreachable_scheduler_is_one_line(tmp_path):
    path = write(
        tmp_path / "m.toml", 'name = "m"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
    )
    with pytest.raises(SweepError) as err:
        run_sweep(load_matrix(path), tmp_path / "out", scheduler="tcp://127.0.0.1:9")
    assert str(err.value).startswith("tcp://127.0.0.1:9: no Dask scheduler reachable")


@pytest.mark.slow
def test_killing_a_dask_worker_loses_no_finished_result(tmp_path):
    import os
    import signal
    import threading
    import time

    from distributed import Client, LocalCluster

    matrix = load_matrix(
        write(
            tmp_path / "m.toml",
            'name = "kill"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\n'
            "seeds = [7, 8, 9]\n[render]\nspp = 2\n",
        )
    )
    out = tmp_path / "sweep"
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        result = {}
        sweep = threading.Thread(
            target=lambda: result.update(
                p=run_sweep(matrix, out, scheduler=cluster.scheduler_address)
            )
        )
        sweep.start()
        db, first = out / "results.sqlite", None
        deadline = time.monotonic() + 600
        while first is None and time.monotonic() < deadline:
            time.sleep(1)
            if db.is_file():
                with History(db) as history:
                    sid = history.find_sweep("kill")
                    jobs = history.jobs(sid) if sid else []
                    first = jobs[0] if jobs else None
        assert first is not None, "no job finished"
        with Client(cluster) as client:
            pids = client.run(os.getpid)
        os.kill(next(iter(pids.values())), signal.SIGKILL)  # mid-sweep
        sweep.join(timeout=900)
        assert not sweep.is_alive()
    progress = result["p"]
    assert progress.done + progress.failed == 3
    with History(db) as history:
        jobs = {j["key"]: j for j in history.jobs(history.find_sweep("kill"))}
    assert len(jobs) == 3 and jobs[first["key"]]["finished"] == first["finished"]


def test_a_job_past_its_deadline_is_recorded_as_timed_out(tmp_path):
    matrix = load_matrix(
        write(
            tmp_path / "m.toml",
            'name = "t"\nscenes = ["tiny"]\nmethods = ["videoscope-unwrap"]\nseeds = [7]\n'
            "timeout_s = 2\n",
        )
    )
    progress = run_sweep(matrix, tmp_path / "out")
    assert (progress.done, progress.failed) == (0, 1)
    with History(tmp_path / "out" / "results.sqlite") as history:
        (job,) = history.jobs(history.find_sweep("t"))
    assert job["status"] == "failed" and "timed out" in job["reason"]
    assert job["attempts"] == 1  # a timeout would only repeat: not retried


@pytest.mark.parametrize("name", ["/somewhere/else", "../../x", "a/b c", ".hidden", "é/.."])
def test_a_scenes_name_cannot_lead_folders_outside_the_sweep(tmp_path, name):
    """The dataset cache and run folders take a sanitised scene name: one harmless
    component inside the sweep folder, whatever the TOML's `name` says."""
    from bench.sweep import Job, dataset_dir

    text = (SCENES_DIR / "tiny.toml").read_text()
    lines = [
        f"name = {name!r}".replace("'", '"') if ln.startswith("name =") else ln
        for ln in text.splitlines()
    ]
    scene = write(tmp_path / "scene.toml", "\n".join(lines) + "\n")
    cache = tmp_path / "sweep" / "datasets"
    folder, digest, safe = dataset_dir(cache, Job(str(scene), "videoscope-unwrap", 0))
    assert folder.parent == cache and folder.name == f"{safe}-{digest}"
    assert "/" not in safe and not safe.startswith(".") and ".." not in safe.split("_")
    assert folder.resolve().is_relative_to(cache.resolve())

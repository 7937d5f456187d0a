"""Methods as data: the runner's one loop, plans checked before anything runs, typed
stage confs, resume keys that follow the code, and a method added by one entry."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from formats.errors import InputError
from pipeline import methods, runner, stage
from pipeline.methods import METHODS, Method, Step

# A new stage module, as a user would write one: it declares its inputs and outputs and
# reads only what the runner hands it.
EXAMPLE_STAGE = '''
"""Stage: the mean brightness of every extracted frame."""

from pathlib import Path

import numpy as np
from pydantic import Field

from formats.files import write_json
from formats.images import read_png
from formats.names import frame_names
from pipeline.stage import Produced, StageConf

NAME = "brightness"
INPUTS = {"frames": Produced("frames")}
OUTPUTS = ("brightness.json",)


class Conf(StageConf):
    channel: int = Field(1, ge=0, le=2)


confs = {"green": Conf()}


def main(conf, inputs, out_dir):
    means = {
        n: float(np.mean(read_png(inputs["frames"] / n)[..., conf.channel]))
        for n in frame_names(inputs["frames"])
    }
    write_json(Path(out_dir) / OUTPUTS[0], means)
    return Path(out_dir) / OUTPUTS[0]
'''


def install_method(tmp_path, monkeypatch, method, package, module, text, about) -> str:
    """A stage module `package.module` from `text` and a method running frames → it."""
    folder = tmp_path / package
    folder.mkdir()
    (folder / "__init__.py").write_text("")
    (folder / f"{module}.py").write_text(textwrap.dedent(text))
    monkeypatch.syspath_prepend(str(tmp_path))
    steps = (Step("frames", "videoscope"), Step(f"{package}.{module}", "green"))
    monkeypatch.setitem(METHODS, method, Method(about, steps))
    return method


@pytest.fixture
def example_method(tmp_path, monkeypatch):
    """One entry in METHODS and one new stage module: all a new method needs."""
    return install_method(
        tmp_path,
        monkeypatch,
        "example",
        "borebench_example",
        "brightness",
        EXAMPLE_STAGE,
        "a test: frames and their brightness",
    )


def test_a_method_is_one_entry_and_its_new_stage_module(tiny_dataset, tmp_path, example_method):
    result = runner.reconstruct(tiny_dataset, example_method, tmp_path / "run")
    assert result.status == "complete", result.reason
    means = json.loads((tmp_path / "run" / "brightness.json").read_text())
    assert len(means) == 20 and all(0 < v < 255 for v in means.values())
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert [s["name"] for s in record["conf"]["steps"]] == ["frames", "brightness"]
    assert record["conf"]["stages"]["brightness"] == {"channel": 1}
    assert set(record["timings_s"]) == {"frames", "brightness", "total"}
    again = runner.reconstruct(tiny_dataset, example_method, tmp_path / "run")
    assert json.loads((tmp_path / "run" / "run.json").read_text())["resumed_stages"] == [
        "frames",
        "brightness",
    ]
    assert again.status == "complete"


def test_every_shipped_method_plans_its_inputs_from_earlier_steps():
    for name in METHODS:
        steps = runner.plan(name)
        made: set[str] = set()
        for s in steps:
            for where in s.module.INPUTS.values():
                if isinstance(where, stage.Produced) and not where.optional:
                    assert where.name in made, (name, s.name, where.name)
            made |= set(s.module.OUTPUTS)


def test_a_method_whose_stage_input_no_step_makes_is_refused(monkeypatch):
    monkeypatch.setitem(
        METHODS, "broken", Method("unwraps without SfM", (Step("unwrap", "paper"),))
    )
    with pytest.raises(TypeError, match="unwrap's input images is made by no step"):
        runner.plan("broken")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"sfm": {"overlap": "ten"}}, "sfm.overlap: Input should be a valid integer"),
        ({"sfm": {"mapper": "magic"}}, "sfm.mapper: Input should be 'incremental' or 'global'"),
        ({"sfm": {"overlapp": 3}}, "stage sfm has no key 'overlapp'"),
        ({"dense": {"block": 3}}, "no stage 'dense' to change"),
        ({"frames": {"blur_ratio": 2}}, "frames.blur_ratio: Input should be less than or equal"),
    ],
)
def test_changes_to_a_stage_conf_are_type_checked_in_one_line(changes, message):
    with pytest.raises(InputError) as err:
        runner.plan("videoscope-unwrap", changes)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith("method videoscope-unwrap: ")


def test_a_valid_change_reaches_the_step_and_the_others_keep_their_preset():
    steps = {s.name: s for s in runner.plan("videoscope-unwrap", {"frames": {"per_second": 10}})}
    assert steps["frames"].conf.per_second == 10.0
    assert steps["sfm"].conf == steps["sfm"].module.confs["sequential-incremental"]


def test_resume_keys_follow_the_code_the_conf_and_the_inputs(tmp_path, monkeypatch):
    from pipeline import frames

    video = tmp_path / "video.mp4"
    video.write_bytes(b"x")
    conf = frames.confs["videoscope"]
    key = stage.stage_key("frames", conf, {"video": video})
    assert key == stage.stage_key("frames", conf, {"video": video})
    other_conf = conf.model_copy(update={"per_second": 5.0})
    assert stage.stage_key("frames", other_conf, {"video": video}) != key
    video.write_bytes(b"xy")  # another input
    changed_input = stage.stage_key("frames", conf, {"video": video})
    assert changed_input != key
    # An edited stage (another source hash of the pipeline) is a different key: it reruns.
    real = stage.code_identity()
    monkeypatch.setattr(stage, "code_identity", lambda: {**real, "source": "edited"})
    assert stage.stage_key("frames", conf, {"video": video}) != changed_input


def test_the_source_hash_covers_every_pipeline_and_formats_module(tmp_path, monkeypatch):
    from formats import versions

    root = tmp_path / "tree"
    for package in ("pipeline", "formats"):
        (root / package).mkdir(parents=True)
        (root / package / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(versions, "ROOT", root)
    versions.source_hash.cache_clear()
    before = versions.source_hash("pipeline")
    (root / "formats" / "a.py").write_text("x = 2\n")
    versions.source_hash.cache_clear()
    assert versions.source_hash("pipeline") != before
    versions.source_hash.cache_clear()


def test_the_registered_fraction_check_fails_the_run_with_its_reason(tmp_path):
    (tmp_path / "sfm.json").write_text(
        json.dumps({"frames": 20, "registered": ["000000.png"], "registered_fraction": 0.05})
    )
    with pytest.raises(stage.RunFailed, match="only 1 of 20 frames registered"):
        methods.MinRegistered(0.5)(Path(tmp_path))


def test_a_split_run_names_each_piece_of_the_video_it_holds(tmp_path):
    pieces = [
        {"frames": 6, "first": 0, "last": 10, "video_share": 11 / 40},
        {"frames": 4, "first": 20, "last": 27, "video_share": 8 / 40},
    ]
    info = {"frames": 20, "registered": ["x"] * 6, "registered_fraction": 0.3, "pieces": pieces}
    (tmp_path / "sfm.json").write_text(json.dumps(info))
    with pytest.raises(stage.RunFailed, match="split into 2 models: frames 0–10: 6 .28% of") as e:
        methods.MinRegistered(0.5)(Path(tmp_path))
    assert "frames 20–27: 4 (20% of the video)" in str(e.value)


def test_model_pieces_of_two_models():
    from types import SimpleNamespace

    from formats.names import frame_name
    from pipeline.sfm import model_pieces

    def model(ks):
        images = {i: SimpleNamespace(name=frame_name(k)) for i, k in enumerate(ks)}
        return SimpleNamespace(images=images, reg_image_ids=lambda: list(images))

    names = [frame_name(k) for k in range(0, 40, 2)]
    pieces = model_pieces([model([30, 32, 34]), model([0, 2, 4, 6, 8])], names)
    assert [p["frames"] for p in pieces] == [5, 3]
    assert pieces[0] == {"frames": 5, "first": 0, "last": 8, "video_share": 9 / 39}


def test_classic_is_videoscope_unwrap_with_003s_opencv_sfm_in_place_of_pycolmaps():
    unwrap = [(s.name, s.preset) for s in runner.plan("videoscope-unwrap")]
    for name, bundle in (("classic", True), ("classic-no-ba", False)):
        steps = runner.plan(name)
        names = [s.name for s in steps]
        # 003's optional stabilisation (off by default) between the frames and the SfM.
        assert names[names.index("frames") + 1] == "stabilise"
        assert not next(s for s in steps if s.name == "stabilise").conf.enabled
        swapped = [(s.name, s.preset) for s in steps if s.name != "stabilise"]
        assert [n for n, _ in swapped] == ["classic_sfm" if n == "sfm" else n for n, _ in unwrap]
        assert [p for n, p in swapped if n != "classic_sfm"] == [p for n, p in unwrap if n != "sfm"]
        sfm = next(s for s in steps if s.name == "classic_sfm")
        assert sfm.conf.bundle is bundle and sfm.conf.ratio == 0.65
        assert sfm.checks == methods.REGISTERED
    assert METHODS["classic"].source.startswith("003: classic OpenCV SfM (SIFT, FLANN ratio 0.65")
    steps = {s.name: s for s in runner.plan("classic", {"classic_sfm": {"ratio": 0.7}})}
    assert steps["classic_sfm"].conf.ratio == 0.7
    with pytest.raises(InputError, match="classic_sfm.ratio: Input should be less than 1"):
        runner.plan("classic", {"classic_sfm": {"ratio": 1.5}})


@pytest.mark.parametrize("error", ["RuntimeError('a bug')", "KeyboardInterrupt()"])
def test_an_unexpected_error_still_ends_run_json_as_failed(
    tiny_dataset, tmp_path, monkeypatch, error
):
    """A bug in a stage or Ctrl-C: the exception goes on, but run.json says "failed" with
    what happened, never "running" (which reads as a run in progress)."""
    package = "borebench_boom_" + error.split("(")[0].lower()  # one module per case
    stage_text = EXAMPLE_STAGE.replace('NAME = "brightness"', 'NAME = "boom"').replace(
        "    means = {", f"    raise {error}\n    means = {{"
    )
    text, about = stage_text, "a test: a stage that raises"
    install_method(tmp_path, monkeypatch, "boom", package, "boom", text, about)
    expected = RuntimeError if error.startswith("Runtime") else KeyboardInterrupt
    with pytest.raises(expected):
        runner.reconstruct(tiny_dataset, "boom", tmp_path / "run")
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["status"] == "failed" and record["reason"].startswith("interrupted: ")
    assert expected.__name__ in record["reason"] and "frames" in record["timings_s"]


def test_join_pairs_span_each_gap_between_consecutive_pieces():
    from pipeline.sfm import join_pairs

    frames = list(range(0, 30))
    pieces = [list(range(20, 30)), list(range(0, 12))]  # given in any order; 12-19 in none
    pairs = join_pairs(pieces, frames, window=3)
    near = set(range(9, 23))  # the last 3 of the first piece … the first 3 of the second
    assert set(pairs) == {(x, y) for x in near for y in near if x < y}
    assert join_pairs([list(range(10))], frames, 3) == []  # one piece: nothing to join


def test_piece_bends_tell_a_rigidly_placed_piece_from_a_bent_one():
    import numpy as np

    from pipeline.sfm import piece_bends

    # Two pieces along a slightly shaky straight path, each in its own frame and scale.
    rng = np.random.default_rng(0)
    path = np.c_[np.linspace(0, 1, 40), 0.01 * rng.standard_normal((40, 2))]
    names = [f"{k:06d}.png" for k in range(40)]
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    piece_a = {n: 3.0 * rot @ p + 1 for n, p in zip(names[:25], path[:25], strict=True)}
    piece_b = {n: 0.5 * p for n, p in zip(names[25:], path[25:], strict=True)}
    joined = dict(zip(names, path, strict=True))
    assert max(piece_bends([piece_a, piece_b], joined)) < 1e-9
    # A join that bends the first piece by 20° halfway along its length.
    bent = path.copy()
    k = 12
    c, s = np.cos(0.35), np.sin(0.35)
    bent[k:] = (bent[k:] - bent[k]) @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + bent[k]
    bends = piece_bends([piece_a, piece_b], dict(zip(names, bent, strict=True)))
    assert bends[0] > 0.02 and bends[1] < 1e-9
    # A piece with too few frames in the joined model is left out.
    assert piece_bends([piece_a], dict(list(joined.items())[:3])) == []


def test_distinct_drops_a_model_whose_frames_all_lie_in_a_larger_one():
    """Given a model to start from, COLMAP's mapper can return it unchanged beside a new
    model that took its frames in again; only the new one is a piece of the video."""
    from pipeline.sfm import distinct

    class Model:  # the two things `distinct` reads of a pycolmap.Reconstruction
        def __init__(self, frames):
            self.images = {k: type("Image", (), {"name": f"{k:06d}.png"}) for k in frames}

        def reg_image_ids(self):
            return list(self.images)

    start, grown, other = Model(range(14)), Model(range(20)), Model(range(18, 30))
    assert list(distinct({0: start, 1: grown, 2: other})) == [1, 2]  # a shared frame stays
    assert list(distinct({0: grown, 1: Model(range(20))})) == [0]  # the same frames: one


def turned_about_z(angles):
    """Rotation matrices about z by `angles` (rad)."""
    import numpy as np

    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((len(c), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1
    return out


def test_pose_outliers_find_the_frame_out_of_line_and_spare_its_neighbours():
    """A shaky walk down a pipe with slow turns of the view: a frame placed far off or
    turned 70° is found; its neighbours, the clean walk and the ends are not."""
    import numpy as np

    from pipeline.sfm import pose_outliers

    rng = np.random.default_rng(4)
    n = 60
    centres = np.c_[np.linspace(0, 0.1, n), 3e-4 * rng.standard_normal((n, 2))]
    rotations = turned_about_z(np.linspace(0, 0.5, n) + 0.01 * rng.standard_normal(n))
    check = {"factor": 5.0, "min_turn_deg": 10.0}
    assert pose_outliers(centres, rotations, **check).tolist() == []
    far, turned, first = centres.copy(), rotations.copy(), centres.copy()
    far[30] += [0.0, 0.06, 0.0]
    turned[40] = turned_about_z([1.2])[0]
    first[0] += [0.0, 0.06, 0.0]
    assert pose_outliers(far, rotations, **check).tolist() == [30]
    assert pose_outliers(centres, turned, **check).tolist() == [40]
    assert pose_outliers(first, rotations, **check).tolist() == []  # an end is not judged
    assert pose_outliers(centres[:2], rotations[:2], **check).tolist() == []

"""Seeds from the scene seed: stable values, independent keys, names or integers."""

from __future__ import annotations

import numpy as np
import pytest

from sim.seeding import stream, stream_seed, sub_seed


def test_streams_keep_the_values_they_had_when_keys_were_one_name_and_indices():
    # Pinned from the scheme `stream(seed, name, *index)` before keys were generalised:
    # datasets rendered before keep their calibration, motion, sensor noise and render seeds.
    assert stream_seed(0, "wall") == 999146096
    assert stream_seed(7, "paint") == 2004685194
    assert stream_seed(3, "cap", 1) == 697411188
    assert stream_seed(11, "render", 4) == 270541300
    assert stream(0, "calibration").random(2).tolist() == [0.22346829372440336, 0.753836916212051]
    assert stream(5, "noise", 2).integers(0, 1000, 3).tolist() == [115, 77, 816]
    assert stream(42, "motion").normal() == 0.6184090703517183


def test_texture_seeds_keep_the_values_every_published_wall_was_drawn_with():
    # Pinned from sim/materials.py's sub_seed before the split: the same walls as before.
    assert sub_seed(0, "brick") == 1934953040
    assert sub_seed(123, "rust1") == 352765484
    assert sub_seed(sub_seed(5, "cement"), "agg", 1) == 1489921644
    assert sub_seed(7, 3) == 708825980


def test_every_key_path_is_its_own_stream():
    seeds = [
        stream_seed(1, *keys)
        for keys in [("a",), ("b",), ("a", 0), ("a", 1), (0, "a"), (5,), ("5",), ("a", "b")]
    ]
    assert len(set(seeds)) == len(seeds)
    assert stream_seed(2, "a") != stream_seed(1, "a")


def test_the_same_keys_give_the_same_stream_and_numpy_integers_count_as_integers():
    assert stream_seed(9, "defect", 3) == stream_seed(9, "defect", np.int64(3))
    a = stream(9, "leaf", 2, "shape").random(4)
    b = stream(9, "leaf", 2, "shape").random(4)
    np.testing.assert_array_equal(a, b)


def test_stream_seeds_are_31_bit_and_seed_streams_in_turn():
    seeds = [stream_seed(s, "wall") for s in range(200)]
    assert all(isinstance(s, int) and 0 <= s < 2**31 - 1 for s in seeds)
    assert max(seeds) > 2**30  # they use the range
    child = stream_seed(seeds[0], "brick")
    assert child == stream_seed(stream_seed(0, "wall"), "brick") != seeds[0]


def test_keys_must_be_names_or_non_negative_integers():
    with pytest.raises(TypeError):
        stream(0, "a", 1.5)
    with pytest.raises(ValueError):
        stream(0, "a", -1)

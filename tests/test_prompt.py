"""One prompt type, one validation rule (pipeline, prompter, both trackers, CLI)."""

from __future__ import annotations

import numpy as np
import pytest

from stereotrack.prompt import Prompt


def test_box_is_clipped_to_the_image_and_must_overlap_it() -> None:
    p = Prompt(1, box=(-5, 10, 50, 200)).validate(160, 120)
    assert p.box == (0.0, 10.0, 50.0, 120.0)
    with pytest.raises(
        ValueError, match=r"object 1: box \[160.0, 0.0, 170.0, 10.0\] lies outside the 160x120"
    ):
        Prompt(1, box=(160, 0, 170, 10)).validate(160, 120)
    with pytest.raises(ValueError, match="x0 < x1 and y0 < y1"):
        Prompt(1, box=(10, 10, 10, 20))
    with pytest.raises(ValueError, match="4 finite numbers"):
        Prompt(1, box=(0, 0, np.nan, 5))


def test_points_lie_in_the_half_open_image() -> None:
    Prompt(2, points=((0, 0), (159.5, 119.9))).validate(160, 120)
    for bad in ((160, 5), (5, 120), (-0.1, 5)):
        with pytest.raises(ValueError, match="outside the 160x120 image"):
            Prompt(2, points=(bad,)).validate(160, 120)


def test_labels_default_to_foreground_and_one_must_be() -> None:
    assert Prompt(3, points=((1, 2), (3, 4))).labels == (1, 1)
    with pytest.raises(ValueError, match="one label in"):
        Prompt(3, points=((1, 2),), labels=(1, 0))
    with pytest.raises(ValueError, match="at least one point must be foreground"):
        Prompt(3, points=((1, 2),), labels=(0,))
    with pytest.raises(ValueError, match="labels= needs points="):
        Prompt.make(3, labels=[1])


def test_mask_alone_with_the_image_shape() -> None:
    mask = np.zeros((120, 160), bool)
    mask[5:9, 5:9] = True
    p = Prompt(4, mask=mask).validate(160, 120)
    assert p.tracker_kwargs()["mask"].sum() == 16
    with pytest.raises(ValueError, match="mask alone"):
        Prompt(4, box=(0, 0, 5, 5), mask=mask)
    with pytest.raises(ValueError, match="mask is empty"):
        Prompt(4, mask=np.zeros((120, 160), bool))
    with pytest.raises(ValueError, match="mask is 100x120, the image is 160x120"):
        Prompt(4, mask=mask[:, :100]).validate(160, 120)
    with pytest.raises(ValueError, match="give a box, points or a mask"):
        Prompt(4)


def test_box_with_points_is_one_prompt() -> None:
    p = Prompt.make(5, box=[10, 10, 40, 40], points=[[20, 20], [35, 12]], labels=[1, 0]).validate(160, 120)
    kw = p.tracker_kwargs()
    np.testing.assert_array_equal(kw["box"], [10, 10, 40, 40])
    np.testing.assert_array_equal(kw["points"], [[20, 20], [35, 12]])
    np.testing.assert_array_equal(kw["labels"], [1, 0])


def test_round_trips_through_plain_data() -> None:
    from stereotrack.config import from_dict, to_dict

    p = Prompt(6, box=(1, 2, 3, 4), points=((2, 3),), label="cup")
    q = from_dict(Prompt, to_dict(p))
    assert (q.obj_id, q.box, q.points, q.labels, q.label, q.kind) == (
        6,
        (1, 2, 3, 4),
        ((2, 3),),
        (1,),
        "cup",
        "user",
    )

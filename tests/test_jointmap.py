"""The joint map: defaults per morphology, paired tick conversions, JSON round trip and validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hilgait.errors import UserError
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.robot.jointmap import JointMap, JointSpec, default_joint_map, joint_map_from_dict, load_joint_map, save_joint_map


@pytest.mark.parametrize("name", MORPHOLOGIES)
def test_default_map_ids_and_limits(name) -> None:
    morph = morphology(name)
    jmap = default_joint_map(morph)
    jmap.check_for(morph)
    assert jmap.ids == ((1, 2, 4, 5) if name == "nofoot" else (1, 2, 3, 4, 5, 6))
    lo, hi = jmap.tick_limits
    assert (jmap.to_rad(lo) >= np.asarray(morph.lower) - 1e-12).all() and (jmap.to_rad(hi) <= np.asarray(morph.upper) + 1e-12).all()


def test_direction_and_offset_round_trip(tmp_path) -> None:
    jmap = JointMap("x", (JointSpec("a", 1, -1, 7, -1.0, 1.0), JointSpec("b", 2, 1, -20, -0.5, 2.0)))
    q = np.array([0.3, -0.2])
    ticks = jmap.to_ticks(q)
    assert ticks[0] == round(512 + 7 - 0.3 / (np.radians(300) / 1024))
    assert np.abs(jmap.to_rad(ticks) - q).max() < 0.003
    assert (jmap.to_ticks(np.array([5.0, -5.0])) == [jmap.tick_limits[0][0], jmap.tick_limits[0][1]]).all()
    save_joint_map(jmap, tmp_path / "map.json")
    assert load_joint_map(tmp_path / "map.json") == jmap


def test_validation_names_the_field(tmp_path) -> None:
    good = default_joint_map(morphology("static")).to_dict()
    bad = json.loads(json.dumps(good))
    bad["joints"][2]["direction"] = 0
    with pytest.raises(UserError, match="direction"):
        joint_map_from_dict(bad)
    bad = json.loads(json.dumps(good))
    del bad["joints"][1]["id"]
    with pytest.raises(UserError, match=r"joints\[1\] is missing 'id'"):
        joint_map_from_dict(bad)
    bad = json.loads(json.dumps(good))
    bad["joints"][1]["id"] = 1
    with pytest.raises(UserError, match="unique"):
        joint_map_from_dict(bad)
    bad = json.loads(json.dumps(good))
    bad["joints"][0]["zero_offset_ticks"] = 400
    with pytest.raises(UserError, match="offset"):
        joint_map_from_dict(bad)
    (tmp_path / "m.json").write_text("{nope")
    with pytest.raises(UserError, match="not valid JSON"):
        load_joint_map(tmp_path / "m.json")
    with pytest.raises(UserError, match="needs"):
        joint_map_from_dict(good).check_for(morphology("nofoot"))

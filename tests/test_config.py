"""Robot files: the bundled one loads; each kind of bad value raises a typed, clear error."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from qpflip.config import ROBOTS_DIR, load_robot_config, parse_robot_config, resolve_robot_file
from qpflip.errors import ConfigError, RobotModelError
from qpflip.servo.robot import FingerRobot


def _doc() -> dict:
    return tomllib.loads((ROBOTS_DIR / "ur5.toml").read_text())


def test_bundled_file_loads_with_its_values(ur5_config):
    assert ur5_config.period == 0.008
    assert ur5_config.finger.stick_length == 0.15
    assert ur5_config.pad.rows == ur5_config.pad.cols == 4
    assert np.all(ur5_config.limits.q_min < ur5_config.limits.q_max)
    assert ur5_config.servo.solver == "daqp"


def test_repository_robots_folder_points_at_the_bundled_files():
    assert (Path(__file__).parents[1] / "robots" / "ur5.toml").read_text() == (
        ROBOTS_DIR / "ur5.toml"
    ).read_text()


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        ("limits", "q_min", [3.5, -3, 0.15, -3.1, -3, -3.1], "q_min must be below q_max"),
        ("control", "period", -0.008, "period"),
        ("control", "period", 0.0, "period"),
        ("limits", "velocity_max", [1, 1, 1, 1, 1, -1], "velocity_max must be positive"),
        ("limits", "q_max", [1, 2, 3], "must hold 6 numbers"),
        ("limits", "position_margin", 10.0, "twice the margin"),
        ("posture", "q_nominal", [0, 0, 1.5, -1.5, -1.5, 0], "q_nominal is outside"),
        ("servo", "damping", -1.0, "must be >= 0"),
    ],
)
def test_bad_values_raise_config_error_naming_the_key(section, key, value, message):
    doc = _doc()
    doc[section][key] = value
    with pytest.raises(ConfigError, match=message):
        parse_robot_config(doc)


def test_missing_section_is_named():
    doc = _doc()
    del doc["limits"]
    with pytest.raises(ConfigError, match=r"\[limits\]"):
        parse_robot_config(doc)


def test_unknown_tool_frame_raises_robot_model_error():
    doc = _doc()
    doc["robot"]["tool_frame"] = "no_such_frame"
    with pytest.raises(RobotModelError, match="unknown tool frame 'no_such_frame'"):
        FingerRobot(parse_robot_config(doc))


def test_missing_urdf_raises_robot_model_error(tmp_path):
    doc = _doc()
    doc["robot"]["urdf"] = "missing/ur5.urdf"
    with pytest.raises(RobotModelError, match="not found"):
        FingerRobot(parse_robot_config(doc, source=tmp_path / "robot.toml"))


def test_example_robot_data_model_is_the_loaders_without_its_meshes(ur5_config):
    import example_robot_data

    from qpflip.servo.robot import _erd_kinematic_model

    fast = _erd_kinematic_model("ur5")
    assert fast is not None  # the fast path is taken for the bundled robot
    assert fast == example_robot_data.load("ur5").model
    assert FingerRobot(ur5_config).model.nq == 6
    assert _erd_kinematic_model("no_such_robot") is None  # -> load(), which names the robot


def test_unknown_example_robot_data_name_raises_robot_model_error():
    doc = _doc()
    doc["robot"]["urdf"] = "example-robot-data:no_such_robot"
    with pytest.raises(RobotModelError, match="has no robot 'no_such_robot'"):
        FingerRobot(parse_robot_config(doc))


def test_limits_beyond_the_urdf_range_are_refused():
    doc = _doc()
    doc["limits"]["q_max"] = [7.0, -0.1, 3.0, 0.0, -0.15, 3.1]
    with pytest.raises(RobotModelError, match="exceed the URDF"):
        FingerRobot(parse_robot_config(doc))


def test_missing_robot_file_is_a_config_error():
    with pytest.raises(ConfigError, match="not found"):
        load_robot_config("no_such_robot.toml")


def test_invalid_toml_is_a_config_error(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[robot\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_robot_config(p)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (
            lambda d: d["limits"].update(veloctiy_max=[1.0] * 6),
            "[limits] unknown key 'veloctiy_max'; did you mean 'velocity_max'?",
        ),
        (lambda d: d.update(limts={}), "unknown section [limts]; did you mean 'limits'?"),
        (lambda d: d.pop("servo"), "[servo] section is missing (required: [robot], [finger], [limits]"),
        (lambda d: d["servo"].pop("solver"), "[servo] is missing 'solver'"),
        (
            lambda d: d["limits"].update(acceleration_max=["4.0"] * 6),
            "[limits] acceleration_max[0] must be a number, got str '4.0'",
        ),
        (lambda d: d["control"].update(period=True), "[control] period must be a number, got bool True"),
        (lambda d: d["pad"].update(rows=4.0), "[pad] rows must be an integer, got float 4.0"),
        (lambda d: d["robot"].update(urdf=3), "[robot] urdf must be a string, got int 3"),
        (lambda d: d["finger"].update(rpy=[0, 0]), "[finger] rpy must hold 3 numbers, got 2"),
        (lambda d: d.update(servo=3), "[servo] must be a table"),
    ],
)
def test_robot_files_are_strict_with_the_section_and_key_first(mutate, message):
    doc = _doc()
    mutate(doc)
    with pytest.raises(ConfigError) as exc:
        parse_robot_config(doc)
    assert str(exc.value).splitlines()[0].startswith(message)


def test_constraints_tables_are_accepted_at_the_top_level():
    doc = _doc()
    doc["constraints"] = []
    parse_robot_config(doc)


def test_the_packaged_file_is_used_unless_a_path_is_given(tmp_path, monkeypatch):
    stray = tmp_path / "ur5.toml"
    stray.write_text((ROBOTS_DIR / "ur5.toml").read_text().replace("period = 0.008", "period = 0.002"))
    monkeypatch.chdir(tmp_path)
    assert resolve_robot_file() == ROBOTS_DIR / "ur5.toml"
    assert load_robot_config().period == 0.008  # the stray ./ur5.toml is not picked up
    named = load_robot_config("ur5.toml")  # ... unless named
    assert named.period == 0.002 and named.source == stray.resolve()


def test_a_bad_file_names_itself_then_the_key(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text((ROBOTS_DIR / "ur5.toml").read_text().replace("[servo]", "[servoo]"))
    with pytest.raises(ConfigError) as exc:
        load_robot_config(p)
    assert str(exc.value) == f"robot file {p.resolve()}: unknown section [servoo]; did you mean 'servo'?"

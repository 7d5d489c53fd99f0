"""Stage configs from TOML: one config, [[variant]] tables, strict keys and types."""

from __future__ import annotations

import math

import pytest

from qpflip.app.stage_file import load_stage_config, load_stage_variants
from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError, QpflipError


def write(tmp_path, text, name="stages.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_one_config_overrides_fields_and_nested_gains(tmp_path):
    path = write(
        tmp_path,
        """
delta_alpha_c = 0.03
max_rub_trials = 40        # an int field
p_des_limit = 11000        # an integer is a number
return_to_start = false
[press_gains]
kp = 2.0e-5
""",
    )
    cfg = load_stage_config(path)
    default = StageConfig()
    assert cfg.delta_alpha_c == 0.03 and cfg.max_rub_trials == 40 and cfg.return_to_start is False
    assert cfg.p_des_limit == 11000.0 and isinstance(cfg.p_des_limit, float)
    assert cfg.press_gains.kp == 2.0e-5
    # the gains not named keep the default loop's, not PIDGains' own defaults
    assert cfg.press_gains.out_max == default.press_gains.out_max
    assert cfg.press_gains.ki == default.press_gains.ki
    assert cfg.tilt_gains == default.tilt_gains
    assert cfg.v_t_rub == default.v_t_rub


@pytest.mark.parametrize(
    "text, message",
    [
        ("delta_alpha = 0.03", "unknown key 'delta_alpha'; did you mean 'delta_alpha_c'?"),
        ("[press_gains]\nkpp = 1e-5", "press_gains: unknown key 'kpp'; did you mean 'kp'?"),
        ("max_rub_trials = 40.5", "max_rub_trials must be an integer, got float 40.5"),
        ("return_to_start = 1", "return_to_start must be true or false, got int 1"),
        ("p_des_limit = true", "p_des_limit must be a number, got bool True"),
        ("p_des_limit = '12000'", "p_des_limit must be a number, got str '12000'"),
        ("press_gains = 3.0", "press_gains must be a [PIDGains] table"),
        ("p_des_limit = 20000.0", "need p_des_0 < p_des_limit < p_max"),
        ("dp = -5.0", "StageConfig.dp must be finite and > 0"),
        ("[tilt_gains]\nkp = -1.0", "PID kp must be finite and >= 0"),
        ("dp = ", "is not valid TOML"),
    ],
)
def test_bad_values_are_errors_naming_the_file_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_stage_config(path)
    assert message in str(exc.value)
    assert str(path) in str(exc.value)


def test_missing_file_is_a_qpflip_error(tmp_path):
    with pytest.raises(QpflipError, match="stage file .* not found"):
        load_stage_config(tmp_path / "nope.toml")


def test_variants_start_from_the_top_level_config(tmp_path):
    path = write(
        tmp_path,
        """
rub_timeout = 20.0
[[variant]]
name = "paper"
[[variant]]
name = "slow-rub"
v_t_rub = 0.003
[variant.press_gains]
ki = 0.0
""",
    )
    variants = load_stage_variants(path)
    assert [n for n, _ in variants] == ["paper", "slow-rub"]
    paper, slow = variants[0][1], variants[1][1]
    assert paper.rub_timeout == slow.rub_timeout == 20.0
    assert paper.v_t_rub == StageConfig().v_t_rub and slow.v_t_rub == 0.003
    assert slow.press_gains.ki == 0.0 and slow.press_gains.kp == StageConfig().press_gains.kp
    assert paper.press_gains == StageConfig().press_gains
    with pytest.raises(ConfigError, match=r"\[\[variant\]\] tables: .*load_stage_variants"):
        load_stage_config(path)


def test_a_file_without_variants_is_one_named_after_its_stem(tmp_path):
    path = write(tmp_path, "delta_alpha_c = 0.02", name="robust.toml")
    ((name, cfg),) = load_stage_variants(path)
    assert name == "robust" and math.isclose(cfg.delta_alpha_c, 0.02)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[[variant]]\nv_t_rub = 0.003", "variant #1 needs name"),
        ('[[variant]]\nname = ""', "variant #1 needs name"),
        ('[[variant]]\nname = "a"\n[[variant]]\nname = "a"', "variant name 'a' is used twice"),
        (
            '[[variant]]\nname = "a"\nrub_timout = 3.0',
            "variant 'a': unknown key 'rub_timout'; did you mean 'rub_timeout'?",
        ),
        ('[[variant]]\nname = "a"\nrub_timeout = "3"', "variant 'a': rub_timeout must be a number"),
        ("variant = 3", "'variant' must be an array of tables"),
    ],
)
def test_bad_variants(tmp_path, text, message):
    with pytest.raises(ConfigError) as exc:
        load_stage_variants(write(tmp_path, text))
    assert message in str(exc.value)

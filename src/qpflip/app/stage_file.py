"""Stage-machine parameters from a TOML file: one :class:`StageConfig`, or named variants.

One config: the top-level keys are :class:`~qpflip.control.stage_config.StageConfig` field names; the
fields not named keep their defaults. The PID gains are nested tables that override the gains
they name on the default loop::

    delta_alpha_c = 0.0349      # rad
    p_des_limit = 12000.0

    [press_gains]
    kp = 2.0e-5                 # ki, kd, limits: StageConfig's default press gains

Variants: ``[[variant]]`` tables, each with a ``name`` and the overrides of that variant. The
top-level keys, if any, are the base every variant starts from::

    rub_timeout = 20.0          # all variants

    [[variant]]
    name = "paper"              # the base as it is

    [[variant]]
    name = "slow-rub"
    v_t_rub = 0.003

Every key is checked (an unknown one is an error with a "did you mean" suggestion) and every
value type-checked against the field (``max_rub_trials`` an integer, ``return_to_start`` a
boolean, the rest numbers); :class:`StageConfig`'s own consistency checks then run per variant.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qpflip.control.stage_config import StageConfig
from qpflip.errors import ConfigError
from qpflip.tables import build_dataclass, read_toml

VARIANTS_KEY = "variant"
"""The array of tables holding the variants."""


def stage_config_from_table(
    table: Mapping[str, Any], *, where: str, base: StageConfig | None = None
) -> StageConfig:
    """A :class:`StageConfig` from a table of overrides.

    Args:
        table: StageConfig field name -> value (nested tables for the PID gains).
        where: Where the table is, for the messages.
        base: The config the overrides apply to (default ``StageConfig()``).

    Returns:
        The config.

    Raises:
        ConfigError: An unknown key (with a suggestion), a wrong type, or values StageConfig
            rejects (e.g. ``p_des_limit`` above ``p_max``).
    """
    return build_dataclass(StageConfig, table, where=where, base=base or StageConfig())


def load_stage_config(path: str | Path) -> StageConfig:
    """One :class:`StageConfig` from a TOML file whose top-level keys are its fields.

    Args:
        path: The stage file.

    Returns:
        ``StageConfig()`` with the file's values.

    Raises:
        ConfigError: The file is missing or not TOML, holds ``[[variant]]`` tables (load it with
            :func:`load_stage_variants`), an unknown key, or a value of the wrong type.
    """
    data = read_toml(path, "stage file")
    if VARIANTS_KEY in data:
        raise ConfigError(
            f"stage file {str(path)!r} defines [[{VARIANTS_KEY}]] tables: it holds several "
            "configs, load it with load_stage_variants (qpflip sweep --stages does)"
        )
    return stage_config_from_table(data, where=str(path))


def load_stage_variants(path: str | Path) -> list[tuple[str, StageConfig]]:
    """The named stage configs of a TOML file.

    Args:
        path: The stage file: top-level StageConfig keys, and optionally ``[[variant]]``
            tables, each with ``name`` and overrides of the top-level config.

    Returns:
        ``[(name, config), ...]`` in file order; a file without variants gives one config
        named after the file's stem.

    Raises:
        ConfigError: The file is missing or not TOML; a variant without a name, with an empty or
            repeated name; an unknown key; a value of the wrong type; a config StageConfig rejects.
    """
    p = Path(path)
    data = read_toml(p, "stage file")
    variants = data.get(VARIANTS_KEY)
    top = {k: v for k, v in data.items() if k != VARIANTS_KEY}
    base = stage_config_from_table(top, where=str(p))
    if variants is None:
        return [(p.stem, base)]
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants) or not variants:
        raise ConfigError(
            f"{p}: '{VARIANTS_KEY}' must be an array of tables ([[{VARIANTS_KEY}]] with a "
            "name and overrides each)"
        )
    out: list[tuple[str, StageConfig]] = []
    for i, table in enumerate(variants, 1):
        name = table.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f'{p}: variant #{i} needs name = "..." (a non-empty string), got {name!r}')
        name = name.strip()
        if any(name == n for n, _ in out):
            raise ConfigError(f"{p}: variant name {name!r} is used twice; names key the sweep's rows")
        overrides = {k: v for k, v in table.items() if k != "name"}
        out.append((name, stage_config_from_table(overrides, where=f"{p}: variant {name!r}", base=base)))
    return out

"""The controller is a function of what it reads: replayed a run's observations (no world behind
them), it sends the same commands bit for bit and logs the same rows (qpflip.testing.replay)."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.app.episodes import run_sim_episode
from qpflip.control.controller import ControllerConfig
from qpflip.control.log import COLUMNS
from qpflip.testing.replay import RecordingBackend, ReplayBackend, ReplayDivergedError
from qpflip.testing.sim_delays import DelayConfig, DelayedBackend

TIMING = {COLUMNS.index("solve_us"), COLUMNS.index("step_us")}  # wall-clock columns


def _rows(log):
    return repr([tuple(v for i, v in enumerate(r) if i not in TIMING) for r in log.rows])


def _record(book, config, delays=None, **kwargs):
    recorders = []

    def wrap(sim):
        inner = sim if delays is None else DelayedBackend(sim, delays)
        recorders.append(RecordingBackend(inner))
        return recorders[-1]

    episode = run_sim_episode(book, controller_config=config, wrap_backend=wrap, **kwargs)
    return episode, recorders[-1]


def _replay(book, config, record, **kwargs):
    replays = []

    def wrap(sim):
        replays.append(ReplayBackend(record.period, record.observations))
        return replays[-1]

    episode = run_sim_episode(book, controller_config=config, wrap_backend=wrap, **kwargs)
    return episode, replays[-1]


@pytest.mark.parametrize(
    ("book", "config", "delays"),
    [
        # Press, Rub with its adaptive raises (book 3 raises P_des twice by 12 s)
        (3, ControllerConfig(max_duration=12.0), None),
        # the rig's delays in between, and the controller's latency compensation reading them
        (
            1,
            ControllerConfig(max_duration=6.0, latency_cycles=1, tactile_latency=0.012),
            DelayConfig(command_cycles=2, tactile_rate=100.0, tactile_transport=0.004),
        ),
    ],
)
def test_the_replayed_controller_sends_the_recorded_commands(book, config, delays):
    recorded, record = _record(book, config, delays)
    replayed, replay = _replay(book, config, record)
    assert len(record.commands) > 500  # a real run: tare, Press, Rub (and settling)
    assert len(replay.commands) == len(record.commands)
    pairs = enumerate(zip(replay.commands, record.commands))
    different = [i for i, (a, b) in pairs if not np.array_equal(a, b)]
    assert different == []
    assert _rows(replayed.log) == _rows(recorded.log)
    assert replayed.log.events == recorded.log.events
    assert replayed.result.outcome == recorded.result.outcome


def test_a_replay_the_controller_outruns_is_reported():
    config = ControllerConfig(max_duration=2.0)
    _, record = _record(1, config)
    longer = ControllerConfig(max_duration=4.0)  # reads past the end of the record
    with pytest.raises(ReplayDivergedError, match="recorded observations"):
        _replay(1, longer, record)

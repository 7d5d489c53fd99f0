"""The taxel model's noise drawn ahead in blocks is the per-sample stream (same seeded values)."""

from types import SimpleNamespace

import numpy as np

from qpflip.sim.pad import PadGeometry
from qpflip.sim.taxels import NOISE_BLOCK, TaxelConfig, TaxelModel


def test_block_noise_equals_per_sample_draws_across_blocks_and_reset():
    cfg = TaxelConfig()
    model = TaxelModel(PadGeometry(), cfg, np.random.default_rng(11))
    ref = np.random.default_rng(11)
    offsets = cfg.rest + ref.normal(0.0, cfg.offset_sigma, (16, 3))
    free = SimpleNamespace(contact=False, normal_force=0.0, tangential_force=0.0,
                           penetration=0.0, relative_tilt=0.0)
    for k in range(NOISE_BLOCK + 40):  # crosses a block boundary
        if k == 100:
            model.reset()  # the stream goes on: reset forgets the held frame, not the noise
        expected = np.clip(np.rint(offsets + ref.normal(0.0, cfg.noise_sigma, (16, 3))), 0, 65535)
        np.testing.assert_array_equal(model.sample(free), expected)

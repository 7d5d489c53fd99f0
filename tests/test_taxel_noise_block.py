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


def test_sample_is_offsets_plus_gain_forces_plus_noise_clipped_including_saturation():
    cfg = TaxelConfig()
    model = TaxelModel(PadGeometry(), cfg, np.random.default_rng(5))
    ref = np.random.default_rng(5)
    offsets = cfg.rest + ref.normal(0.0, cfg.offset_sigma, (16, 3))
    rng = np.random.default_rng(2)
    for k in range(600):
        n = [0.0, 0.4, 40.0, 80.0][k % 4] * rng.uniform(0.5, 1.0)  # 40-80 N saturates 16 bits
        contact = SimpleNamespace(contact=n > 0.0, normal_force=n, tangential_force=rng.uniform(-1.0, 1.0) * n,
                                  penetration=rng.uniform(0.0, 5e-4), relative_tilt=rng.uniform(-0.3, 0.3))
        forces = model.forces(n, contact.tangential_force, contact.penetration, contact.relative_tilt)
        raw = offsets + cfg.counts_per_newton * forces
        expected = np.clip(np.rint(raw + ref.normal(0.0, cfg.noise_sigma, (16, 3))), 0, 65535)
        np.testing.assert_array_equal(model.sample(contact), expected)

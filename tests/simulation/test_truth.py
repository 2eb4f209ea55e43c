"""The truth simulation in blocks (what the distributed source generates ahead) against the same
simulation step by step: one seed, the same draws in the same order, equal to rounding."""

import numpy as np
import pytest

from odfdist.errors import InputError
from odfdist.model.discretize import discretize
from odfdist.runtime.run.spec import RunSpec
from odfdist.simulation.truth import TruthSimulator


@pytest.mark.parametrize("runs", [1, 3])
def test_blocks_give_the_step_by_step_trajectory_and_measurements(runs):
    config = RunSpec(system="chain:n=40,k=4", duration_s=30, rate_hz=10).config()
    scaled = config.system.scaled()
    model = discretize(scaled.A, scaled.W, scaled.C, scaled.R, 0.1)
    by_step, by_block = TruthSimulator(model, config.P0, runs, 5), TruthSimulator(model, config.P0, runs, 5)
    xs, zs = [], []
    for _ in range(300):
        xs.append(by_step.x.copy())
        zs.append(by_step.measure())
        by_step.advance()
    blocks = [by_block.block(n) for n in (1, 99, 200)]   # uneven blocks: the stream does not care
    x = np.concatenate([b[0] for b in blocks])
    z = np.concatenate([b[1] for b in blocks])
    scale = np.abs(np.array(zs)).max()
    np.testing.assert_allclose(z, np.array(zs), rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(x, np.array(xs), rtol=0, atol=1e-13 * np.abs(np.array(xs)).max())
    assert by_block.k == by_step.k == 300
    np.testing.assert_allclose(by_block.measure(), by_step.measure(), rtol=0, atol=1e-13 * scale)   # and go on alike


def test_a_block_of_no_steps_is_refused_naming_it():
    config = RunSpec(duration_s=1, rate_hz=10).config()
    scaled = config.system.scaled()
    truth = TruthSimulator(discretize(scaled.A, scaled.W, scaled.C, scaled.R, 0.1), config.P0, 1, 0)
    with pytest.raises(InputError, match="steps: 0"):
        truth.block(0)

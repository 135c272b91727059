"""models/spacecraft.py: SpacecraftStepper, the spacecraft FMU's and the library loop's object.

Every comparison here is exact (np.array_equal): the stepper must give the numbers of the
code it replaces bit for bit, and chunking may only change when draws happen.
"""

import copy

import numpy as np
import pytest

from models.spacecraft import (
    RelativeMotion,
    SpacecraftDisturbances,
    SpacecraftParameters,
    SpacecraftStepper,
    saturate,
)
from models.validation import InputShapeError, InputTypeError, InputValueError

FS = 1000.0
# a rolling-off attitude (a filter state to carry over blocks) and a thrust limit that clips
PRM = SpacecraftParameters(attitude_asd=30e-6, attitude_corner=1.0, thrust_max=20e-6)


def _commands(n, seed=3):
    """Commands that sometimes exceed the limit (±30 µN against 20 µN)."""
    return np.random.default_rng(seed).uniform(-30e-6, 30e-6, (n, 3))


def _slave_loop(prm, fs, seed, commands, block=1000):
    """The spacecraft FMU slave's step (mgrs_fmu/fmi/export/builder.py, _SPACECRAFT_SLAVE)
    written out over SpacecraftDisturbances, RelativeMotion and saturate: p and attitude
    after each step, and the count of clipped steps."""
    dist = SpacecraftDisturbances(prm, fs, seed=seed)
    motion = RelativeMotion(prm, fs)
    force, a_tm = dist.draw(block)
    att = dist.attitude(block)
    ps, atts, clipped = [], [], 0
    for command in commands:
        thrust, hit = saturate(np.array(command), prm.thrust_max)
        clipped += int(hit)
        acceleration = a_tm[0] - (thrust + force[0]) / prm.mass
        force, a_tm, att = force[1:], a_tm[1:], att[1:]
        ps.append(motion.step(acceleration[None, :])[0])
        if att.shape[0] == 0:
            force, a_tm = dist.draw(block)
            att = dist.attitude(block)
        atts.append(att[0])
    return np.array(ps), np.array(atts), clipped


def test_single_steps_are_the_fmu_slaves_loop_bit_for_bit():
    commands = _commands(2500)  # two block refills (at samples 1000 and 2000)
    p_ref, att_ref, clipped_ref = _slave_loop(PRM, FS, 7, commands)
    sc = SpacecraftStepper(PRM, FS, seed=7)
    np.testing.assert_array_equal(sc.p, np.zeros(3))
    np.testing.assert_array_equal(sc.attitude, SpacecraftDisturbances(PRM, FS, seed=7).attitude(1)[0])
    ps, atts = [], []
    for command in commands:
        sc.step(command)
        ps.append(sc.p)
        atts.append(sc.attitude)
    assert np.array_equal(np.array(ps), p_ref) and np.array_equal(np.array(atts), att_ref)
    # guards: the comparison saw real motion, attitude and clipping, not zeros
    assert np.abs(p_ref).max() > 1e-12 and np.abs(att_ref).max() > 1e-6
    assert sc.saturated_steps == clipped_ref and 0 < clipped_ref < len(commands)
    assert sc.index == len(commands)


def test_chunks_and_blocks_change_nothing():
    # step_chunk over uneven chunks, with a block that does not divide them, against single
    # steps with the default block: p at the end of each sample, attitude at its start.
    commands = np.repeat(_commands(8, seed=5), [1, 7, 150, 999, 1, 333, 512, 97], axis=0)
    single = SpacecraftStepper(PRM, FS, seed=2)
    p_one, att_one = [], []
    for command in commands:
        att_one.append(single.attitude)
        single.step(command)
        p_one.append(single.p)
    chunked = SpacecraftStepper(PRM, FS, seed=2, block=64)
    p_chunk, att_chunk = [], []
    for n, command in zip([1, 7, 150, 999, 1, 333, 512, 97], _commands(8, seed=5)):
        out = chunked.step_chunk(command, n)
        assert out.p.shape == out.attitude.shape == (n, 3)
        p_chunk.append(out.p)
        att_chunk.append(out.attitude)
    assert np.array_equal(np.concatenate(p_chunk), np.array(p_one))
    assert np.array_equal(np.concatenate(att_chunk), np.array(att_one))
    assert np.array_equal(chunked.p, single.p) and np.array_equal(chunked.attitude, single.attitude)
    # a clipped chunk counts each of its samples
    assert chunked.saturated_steps == single.saturated_steps > 0


def test_the_library_loops_draws_per_period():
    # run_dragfree's arithmetic before the stepper: one draw of `chunk` samples per control
    # period, the command held over it; the stepper with block = chunk gives the same.
    chunk, thrust = 100, np.array([5e-6, -15e-6, 1e-6])
    dist = SpacecraftDisturbances(PRM, FS, seed=11)
    motion = RelativeMotion(PRM, FS)
    sc = SpacecraftStepper(PRM, FS, seed=11, block=chunk)
    for _ in range(25):
        force, a_tm = dist.draw(chunk)
        p = motion.step(a_tm - (thrust[None, :] + force) / PRM.mass)
        out = sc.step_chunk(thrust, chunk)
        assert np.array_equal(out.p, p) and np.array_equal(out.attitude, dist.attitude(chunk))


def test_a_deep_copy_continues_as_the_original():
    commands = _commands(1600, seed=9)
    sc = SpacecraftStepper(PRM, FS, seed=4)
    for command in commands[:700]:
        sc.step(command)
    saved = copy.deepcopy(sc)  # FMU state: get at sample 700
    p_a = []
    for command in commands[700:]:  # crosses the block refill at 1000
        sc.step(command)
        p_a.append(sc.p)
    p_b = []
    for command in commands[700:]:
        saved.step(command)
        p_b.append(saved.p)
    assert np.array_equal(np.array(p_a), np.array(p_b)) and saved.saturated_steps == sc.saturated_steps
    assert np.array_equal(saved.attitude, sc.attitude)


def test_zero_samples_and_bad_arguments():
    sc = SpacecraftStepper(PRM, FS, seed=1)
    before = sc.attitude
    out = sc.step_chunk(np.zeros(3), 0)
    assert out.p.shape == (0, 3) and sc.index == 0 and np.array_equal(sc.attitude, before)
    with pytest.raises(InputValueError, match=r"^thrust: expected finite values \[N\], got thrust\[0\] = nan$"):
        sc.step([np.nan, 0.0, 0.0])
    with pytest.raises(InputShapeError, match=r"^thrust: expected shape \(3,\), got shape \(2,\)$"):
        sc.step([1e-6, 0.0])
    with pytest.raises(InputValueError, match=r"^n: expected an integer >= 0, got -1$"):
        sc.step_chunk(np.zeros(3), -1)
    with pytest.raises(InputValueError, match=r"^block: expected an integer >= 1, got 0$"):
        SpacecraftStepper(PRM, FS, seed=1, block=0)
    with pytest.raises(InputValueError, match=r"^sample_rate: expected a number > 0 \[Hz\], got -5\.0$"):
        SpacecraftStepper(PRM, -5.0, seed=1)
    with pytest.raises(InputTypeError, match=r"^thrust: expected an array of real numbers \[N\], got dtype <U1$"):
        sc.step(["1", "0", "0"])
    with pytest.raises(InputValueError, match=r"^spacecraft\.thrust_max: expected a number > 0 \[N\], got 0\.0$"):
        SpacecraftParameters(thrust_max=0.0)
    with pytest.raises(InputValueError, match=r"^sample_rate"):
        SpacecraftStepper(PRM, -5.0, seed=1)
    assert sc.index == 0  # refused steps change nothing

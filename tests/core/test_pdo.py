"""Process data images and integer scaling: per-mille torque, encoder increments, saturation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ecat_arm_core.pdo import (
    RXPDO_DTYPE,
    TXPDO_DTYPE,
    PdoScaling,
    quantize,
    rint,
    rxpdo_image,
    txpdo_image,
)

RATED = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])


@pytest.fixture
def scaling() -> PdoScaling:
    return PdoScaling(RATED, increments_per_rev=2**19, torque_sensor_resolution=0.01)


def test_rint_rounds_to_nearest_ties_to_even_like_numpy():
    assert [rint(x) for x in (0.5, 1.5, 2.5, -0.5, -2.5, 2.4999999999999996, -7.6)] \
        == [0.0, 2.0, 2.0, 0.0, -2.0, 2.0, -8.0]
    values = np.random.default_rng(3).uniform(-2.0**40, 2.0**40, 1000)
    values[:500] = np.round(values[:500]) + 0.5  # half of them exact ties
    assert [rint(x) for x in values.tolist()] == np.rint(values).tolist()


def test_torque_step_is_one_per_mille_of_rated(scaling):
    assert scaling.torque_step[3] == pytest.approx(0.176)
    assert scaling.torque_step[0] == pytest.approx(0.320)
    joint4 = PdoScaling([176.0])
    assert joint4.encode_torque([0.176]).tolist() == [1]
    assert joint4.encode_torque([0.087]).tolist() == [0]     # 0.494 per mille
    assert joint4.encode_torque([0.089]).tolist() == [1]     # 0.506 per mille
    assert joint4.encode_torque([-10.05]).tolist() == [-57]  # -57.1 per mille
    assert joint4.decode_torque([-57]).tolist() == pytest.approx([-10.032])


def test_torque_encoding_is_vectorised_per_drive(scaling):
    permille = scaling.encode_torque(np.full(7, 40.0))
    assert permille.dtype == np.int16
    assert permille.tolist() == [125, 125, 227, 227, 364, 1000, 1000]


def test_torque_round_trip_error_is_at_most_half_a_step(scaling):
    rng = np.random.default_rng(3)
    torque = rng.uniform(-1.0, 1.0, (1000, 7)) * RATED
    decoded = scaling.decode_torque(scaling.encode_torque(torque))
    error = np.abs(decoded - torque) / scaling.torque_step
    assert error.max() <= 0.5 + 1e-9
    assert error.max() > 0.49  # the steps are really there


def test_rounding_is_to_nearest_with_ties_to_even():
    unit = PdoScaling([1000.0])  # one per mille = 1 Nm
    assert unit.encode_torque([0.5, 1.5, 2.5, -0.5, -1.5, 0.49]).tolist() == [0, 2, 2, 0, -2, 0]


def test_torque_saturates_at_int16_limits(scaling):
    huge = np.array([1e9, -1e9, math.inf, -math.inf, 1e308, -1e308, 32767.4 * 0.04])
    assert scaling.encode_torque(huge).tolist() == [32767, -32768, 32767, -32768,
                                                    32767, -32768, 32767]


def test_subnormal_torque_encodes_to_zero(scaling):
    assert scaling.encode_torque(np.full(7, 5e-324)).tolist() == [0] * 7


def test_nan_cannot_be_encoded(scaling):
    with pytest.raises(ValueError, match='NaN'):
        scaling.encode_torque([0.0, math.nan, 0, 0, 0, 0, 0])


def test_encoder_increments_per_revolution(scaling):
    assert scaling.angle_step == pytest.approx(1.1984224905356572e-05)
    counts = scaling.encode_angle([2 * math.pi, math.pi / 2, -math.pi, 0.1])
    assert counts.dtype == np.int32
    assert counts.tolist() == [524288, 131072, -262144, 8344]
    assert scaling.decode_angle([8344])[0] == pytest.approx(0.1, abs=0.5 * scaling.angle_step)
    assert scaling.decode_angle([8344])[0] == pytest.approx(8344 * 2 * math.pi / 2**19)


def test_encoder_saturates_at_int32_limits(scaling):
    beyond = 4097 * 2 * math.pi  # 2**19 * 4097 > 2**31 increments
    assert scaling.encode_angle([beyond, -beyond]).tolist() == [2**31 - 1, -2**31]


def test_velocity_in_increments_per_second(scaling):
    assert scaling.encode_angle([1.0]).tolist() == [83443]  # 2**19 / (2 pi) = 83443.03
    assert scaling.decode_angle([83443])[0] == pytest.approx(0.99999968, abs=1e-8)


def test_torque_sensor_counts_at_configured_resolution():
    fine = PdoScaling([176.0], torque_sensor_resolution=0.001)
    assert fine.encode_sensor_torque([12.3456]).tolist() == [12346]
    assert fine.decode_sensor_torque([12346]).tolist() == pytest.approx([12.346])
    coarse = PdoScaling([176.0], torque_sensor_resolution=0.05)
    assert coarse.encode_sensor_torque([12.3456]).tolist() == [247]
    assert coarse.decode_sensor_torque([247]).tolist() == pytest.approx([12.35])


def test_quantize_generic_step_and_type():
    assert quantize([3.7, -3.7, 1e6], 2.0, np.int8).tolist() == [2, -2, 127]
    assert quantize([70000.0, -5.0], 1.0, np.uint16).tolist() == [65535, 0]
    with pytest.raises(ValueError, match='process data integers'):
        quantize([1.0], 1.0, np.int64)


def test_image_layouts_are_packed_little_endian():
    assert RXPDO_DTYPE.itemsize == 5
    assert TXPDO_DTYPE.itemsize == 19
    rx = rxpdo_image([0x0F, 0x06], [10, 10], [-2, 1000])
    assert rx.tobytes() == bytes([0x0F, 0x00, 0x0A, 0xFE, 0xFF, 0x06, 0x00, 0x0A, 0xE8, 0x03])
    tx = txpdo_image([0x1237], [10], [-1], [2], [-3], [258], [0x8250])
    assert tx.tobytes() == bytes([0x37, 0x12, 0x0A, 0xFF, 0xFF, 0xFF, 0xFF, 0x02, 0, 0, 0,
                                  0xFD, 0xFF, 0x02, 0x01, 0, 0, 0x50, 0x82])


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'rated_torque': [176.0, 0.0]}, 'finite and > 0'),
    ({'rated_torque': [[176.0]]}, '1-D'),
    ({'rated_torque': [math.nan]}, 'finite and > 0'),
    ({'rated_torque': [1.0], 'increments_per_rev': 0}, 'positive integer'),
    ({'rated_torque': [1.0], 'increments_per_rev': 2.5}, 'positive integer'),
    ({'rated_torque': [1.0], 'torque_sensor_resolution': -0.01}, 'finite and > 0 Nm'),
    ({'rated_torque': [1.0], 'torque_sensor_resolution': math.inf}, 'finite and > 0 Nm'),
])
def test_bad_scaling_parameters_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PdoScaling(**kwargs)


def test_list_forms_give_the_numpy_forms_numbers_including_ties_and_saturation(scaling):
    """torque/angle/sensor_torque_to_counts, counts_to_*, round_*, round_measurements: the
    numbers of encode_* and decode_*, in range, on ties (x.5 counts) and saturated."""
    rng = np.random.default_rng(11)
    torque = np.concatenate([rng.uniform(-2.0, 2.0, (300, 7)) * RATED,
                             (rng.integers(-2000, 2000, (100, 7)) + 0.5) * scaling.torque_step,
                             np.tile([1e9, -1e9, math.inf, -math.inf, 1e308, -1e308, 0.0],
                                     (1, 1))])
    for row in torque:
        counts = scaling.torque_to_counts(row.tolist())
        assert counts == scaling.encode_torque(row).tolist()
        assert scaling.counts_to_torque(counts) == scaling.decode_torque(counts).tolist()
        assert scaling.round_torque(row.tolist()) == scaling.counts_to_torque(counts)
    angles = np.concatenate([rng.uniform(-7.0, 7.0, 500),
                             (rng.integers(-10**6, 10**6, 200) + 0.5) * scaling.angle_step,
                             [1e12, -1e12, math.inf, -math.inf]])
    for chunk in angles.reshape(-1, 4):
        counts = scaling.angle_to_counts(chunk.tolist())
        assert counts == scaling.encode_angle(chunk).tolist()
        assert scaling.counts_to_angle(counts) == scaling.decode_angle(counts).tolist()
        assert scaling.round_angle(chunk.tolist()) == scaling.counts_to_angle(counts)
        sensed = (chunk * 50.0).tolist()
        counts = scaling.sensor_torque_to_counts(sensed)
        assert counts == scaling.encode_sensor_torque(np.array(sensed)).tolist()
        assert scaling.counts_to_sensor_torque(counts) == \
            scaling.decode_sensor_torque(counts).tolist()
        assert scaling.round_sensor_torque(sensed) == scaling.counts_to_sensor_torque(counts)
        angle = (chunk.tolist() * 2)[:7]
        torque = (chunk * 100.0).tolist() + [3.0] * 3
        assert scaling.round_measurements(angle, angle[::-1], torque, sensed + [1.0] * 3) == (
            scaling.round_angle(angle), scaling.round_angle(angle[::-1]),
            scaling.round_torque(torque), scaling.round_sensor_torque(sensed + [1.0] * 3))
    assert scaling.angle_to_counts([2.5 * scaling.angle_step, -3.5 * scaling.angle_step]) == \
        [2.0, -4.0]


def test_list_forms_refuse_nan(scaling):
    with pytest.raises(ValueError, match='NaN'):
        scaling.angle_to_counts([0.0, math.nan])
    with pytest.raises(ValueError, match='NaN'):
        scaling.torque_to_counts([0.0] * 6 + [math.nan])
    with pytest.raises(ValueError, match='NaN'):
        scaling.sensor_torque_to_counts([math.nan, math.inf])
    with pytest.raises(ValueError, match='NaN'):
        scaling.round_angle([math.nan])


def test_on_grid_measurements_pass_unchanged_and_equal_the_full_rounding(scaling):
    """round_measurements(on_grid=True) skips rounding position and torque that already are
    process-data values: bit for bit the numbers of the full rounding, saturation included."""
    rng = np.random.default_rng(5)
    step = scaling.angle_step
    for _ in range(200):
        position = (np.rint(rng.uniform(-7.0, 7.0, 7) / step) * step).tolist()
        torque = (rng.integers(-1000, 1001, 7) * scaling.torque_step).tolist()
        velocity = rng.uniform(-3.0, 3.0, 7).tolist()
        sensor = rng.uniform(-300.0, 300.0, 7).tolist()
        full = scaling.round_measurements(position, velocity, torque, sensor)
        fast = scaling.round_measurements(position, velocity, torque, sensor, on_grid=True)
        assert [np.array(f).tobytes() for f in fast] == [np.array(f).tobytes() for f in full]
        assert fast[0] == position and fast[2] == torque
    # Beyond the int32 range a grid position still saturates.
    far = [2.0**33 * step] + [0.0] * 6
    fast = scaling.round_measurements(far, [0.0] * 7, [0.0] * 7, [0.0] * 7, on_grid=True)
    assert fast[0][0] == (2**31 - 1) * step


def test_saturation_bounds_are_per_drive_low_below_and_high_above(scaling):
    """A torque inside the int16 range of the 320 Nm drives but beyond that of the 40 Nm ones
    (+-1310.68 Nm) saturates those alone, low end and high end, in every form."""
    torque = [5000.0, -5000.0, 5000.0, -5000.0, 5000.0, 2000.0, -2000.0]
    expected = [15625, -15625, 28409, -28409, 32767, 32767, -32768]
    assert scaling.encode_torque(torque).tolist() == expected
    assert scaling.torque_to_counts(torque) == expected
    assert scaling.round_torque(torque) == scaling.decode_torque(expected).tolist()
    rounded = scaling.round_measurements([0.0] * 7, [0.0] * 7, torque, [0.0] * 7)
    assert rounded[2] == scaling.decode_torque(expected).tolist()
    assert scaling.torque_in_range == (-32768 * 0.04, 32767 * 0.04)
    # In range everywhere: unchanged by the bounds.
    assert scaling.torque_to_counts([1.0] * 7) == [3, 3, 6, 6, 9, 25, 25]
    # Angles and sensor torques: one range, both ends.
    limit = 2**31 * scaling.angle_step
    assert scaling.angle_to_counts([2 * limit, -2 * limit, 1.0]) == [2**31 - 1, -2**31, 83443]
    assert scaling.round_angle([2 * limit, -2 * limit]) == [(2**31 - 1) * scaling.angle_step,
                                                            -2**31 * scaling.angle_step]
    sensor = [3e7, -3e7, 12.345]
    assert scaling.sensor_torque_to_counts(sensor) == [2**31 - 1, -2**31, 1234]
    assert scaling.round_sensor_torque(sensor) == [(2**31 - 1) * 0.01, -2**31 * 0.01, 12.34]
    position, velocity, _, sensed = scaling.round_measurements(
        [2 * limit] + [0.0] * 6, [-2 * limit] + [0.0] * 6, [0.0] * 7, [3e7] + [0.0] * 6)
    assert (position[0], velocity[0], sensed[0]) == ((2**31 - 1) * scaling.angle_step,
                                                    -2**31 * scaling.angle_step,
                                                    (2**31 - 1) * 0.01)


def test_quantize_saturates_before_dividing_at_both_ends():
    counts = quantize([-1e300, 1e300, -129.0, 128.0, -128.0, 127.0], 1.0, np.int8)
    assert counts.dtype == np.int8
    assert counts.tolist() == [-128, 127, -128, 127, -128, 127]
    counts = quantize([-1.0, 0.4, 65536.0], 1.0, np.uint16)
    assert counts.dtype == np.uint16 and counts.tolist() == [0, 0, 65535]
    counts = quantize([10.0, -10.0], [0.5, 2.0], np.int16)
    assert counts.dtype == np.int16 and counts.tolist() == [20, -5]
    # The bounds scale with the step: int8 in steps of 0.5 spans -64 .. 63.5.
    counts = quantize([-1e6, 1e6, -64.0, 63.5, 10.2], 0.5, np.int8)
    assert counts.tolist() == [-128, 127, -128, 127, 20]
    assert quantize([-1e6, 1e6], 4.0, np.int16).tolist() == [-32768, 32767]
    with pytest.raises(ValueError, match='NaN'):
        quantize([math.nan], 1.0, np.int16)


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'rated_torque': [[176.0]]}, r'^rated_torque must be a non-empty 1-D array, got shape '
                                  r'\(1, 1\)$'),
    ({'rated_torque': []}, r'^rated_torque must be a non-empty 1-D array, got shape \(0,\)$'),
    ({'rated_torque': [176.0, -1.0]}, r'^rated_torque must be finite and > 0, got '
                                      r'\[176\.0, -1\.0\]$'),
    ({'rated_torque': [math.inf]}, r'^rated_torque must be finite and > 0, got \[inf\]$'),
    ({'rated_torque': [1.0], 'increments_per_rev': 0},
     r'^encoder resolution must be a positive integer \(increments per revolution\), got 0$'),
    ({'rated_torque': [1.0], 'increments_per_rev': True},
     r'^encoder resolution must be a positive integer \(increments per revolution\), got True$'),
    ({'rated_torque': [1.0], 'torque_sensor_resolution': 0.0},
     r'^torque sensor resolution must be finite and > 0 Nm per count, got 0\.0$'),
    ({'rated_torque': [1.0], 'torque_sensor_resolution': True},
     r'^torque sensor resolution must be finite and > 0 Nm per count, got True$'),
    ({'rated_torque': [1.0], 'torque_sensor_resolution': '0.01'},
     r"^torque sensor resolution must be finite and > 0 Nm per count, got '0\.01'$"),
])
def test_bad_scaling_parameters_are_refused_with_the_exact_reason(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PdoScaling(**kwargs)


def test_scaling_accepts_numpy_integers_and_integral_resolutions():
    scaling = PdoScaling([100.0], increments_per_rev=np.int64(1000), torque_sensor_resolution=1)
    assert scaling.increments_per_rev == 1000 and isinstance(scaling.increments_per_rev, int)
    assert scaling.torque_sensor_resolution == 1.0
    assert scaling.angle_step == 2 * math.pi / 1000 and scaling.size == 1
    assert scaling.encode_sensor_torque([2.6]).tolist() == [3]
    assert scaling.encode_sensor_torque([2.6]).dtype == np.int32
    assert scaling.encode_angle([2.6]).dtype == np.int32
    assert scaling.encode_torque([2.6]).dtype == np.int16
    assert scaling.torque_fields == ((0.1, -32768 * 0.1, 32767 * 0.1),)
    assert scaling.torque_steps == (0.1,)
    assert not scaling.rated_torque.flags.writeable and not scaling.torque_step.flags.writeable
    with pytest.raises(ValueError, match=r'^process data integers are int8, int16, int32 or '
                                         r'uint16, got '):
        quantize([1.0], 1.0, np.uint32)
    with pytest.raises(ValueError, match=r'^cannot encode NaN as process data$'):
        scaling.torque_to_counts([math.nan])
    with pytest.raises(ValueError, match=r'^cannot encode NaN as process data$'):
        scaling.encode_angle([math.nan])


def test_defaults_and_list_forms_refuse_a_wrong_number_of_values():
    assert PdoScaling([1.0]).torque_sensor_resolution == 0.01
    assert PdoScaling([1.0]).increments_per_rev == 2**19
    scaling = PdoScaling(RATED)
    with pytest.raises(ValueError):
        scaling.counts_to_torque([1.0] * 6)
    with pytest.raises(ValueError):
        scaling.torque_to_counts([1e9] * 6)  # the saturating form
    # Without on_grid every measurement is rounded.
    step = scaling.angle_step
    position, _, torque, _ = scaling.round_finite_measurements(
        [0.4 * step] * 7, [0.0] * 7, (0.4 * scaling.torque_step).tolist(), [0.0] * 7)
    assert position == [0.0] * 7 and torque == [0.0] * 7


def test_round_measurements_refuses_nan_anywhere():
    scaling = PdoScaling(RATED)
    good = [0.0] * 7
    for field in range(4):
        values = [list(good) for _ in range(4)]
        values[field][3] = math.nan
        with pytest.raises(ValueError, match=r'^cannot encode NaN as process data$'):
            scaling.round_measurements(*values)

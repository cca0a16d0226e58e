"""EtherCAT process data images of the CiA 402 drives and their integer scaling.

Each drive exchanges, every bus cycle, one RxPDO (master -> drive) and one TxPDO
(drive -> master), laid out little-endian and packed as on the wire::

    RxPDO (5 bytes)  controlword 0x6040 uint16 | modes of operation 0x6060 int8 |
                     target torque 0x6071 int16 [per mille of rated torque]
    TxPDO (19 bytes) statusword 0x6041 uint16 | modes of operation display 0x6061 int8 |
                     position actual 0x6064 int32 [increments] |
                     velocity actual 0x606C int32 [increments/s] |
                     torque actual 0x6077 int16 [per mille of rated torque] |
                     joint torque sensor int32 [counts of the sensor resolution] |
                     error code 0x603F uint16 [CiA 301 emergency code, 0 if none]

Images for n drives are numpy structured arrays of :data:`RXPDO_DTYPE` / :data:`TXPDO_DTYPE`
(``image.tobytes()`` is the process data of the frame).

Scaling (round to nearest, ties to even, then saturation to the integer type's range)::

    target/actual torque  k = rint(1000 * tau / tau_rated)    tau = k * tau_rated / 1000
    position              k = rint(q * N / (2*pi))            q = k * 2*pi / N
    velocity              k = rint(v * N / (2*pi))            v = k * 2*pi / N
    torque sensor         k = rint(tau_s / r)                 tau_s = k * r

with ``tau_rated`` the rated torque (0x6076, here the joint's torque limit), ``N`` the encoder
increments per revolution and ``r`` the sensor resolution in Nm per count. :class:`PdoScaling`
does it on numpy arrays (``encode_*``/``decode_*``) and, for the bus's per-cycle hot path, on
plain lists (``*_to_counts``/``counts_to_*``, counts as integral floats; the same IEEE arithmetic
and ties-to-even rounding, so both give identical numbers up to the sign of a zero; for 7 values
the lists are several times cheaper). The quantisation is
real: the command resolution of a drive is ``tau_rated / 1000`` (0.176 Nm for tau_rated = 176 Nm)
and positions are resolved to ``2*pi / N`` (1.2e-5 rad for N = 2**19). Positions and velocities
are link-referred here (N increments per link revolution).
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Final

import numpy as np
from numpy.typing import ArrayLike

#: 1.5 * 2**52: every double in [2**52, 2**53) is an integer, one apart (see :func:`rint`).
_ROUNDING_SHIFT: Final = 1.5 * 2.0**52


def rint(x: float) -> float:
    """``np.rint(x)`` of one float: the nearest integer, ties to even, as a float, for
    ``|x| < 2**51`` (every process data count is far inside).

    ``x + 1.5 * 2**52`` lands in [2**52, 2**53), where the spacing of doubles is exactly 1, so
    the IEEE addition itself rounds ``x`` to an integer (round to nearest, ties to even, the
    default mode), and subtracting the shift again is exact. Two float additions: several times
    cheaper than ``round()`` or a numpy call per value on the per-cycle path.
    """
    return (x + _ROUNDING_SHIFT) - _ROUNDING_SHIFT


RXPDO_DTYPE: Final = np.dtype([
    ('controlword', '<u2'), ('modes_of_operation', 'i1'), ('target_torque', '<i2')])
TXPDO_DTYPE: Final = np.dtype([
    ('statusword', '<u2'), ('modes_of_operation_display', 'i1'), ('position_actual', '<i4'),
    ('velocity_actual', '<i4'), ('torque_actual', '<i2'), ('torque_sensor', '<i4'),
    ('error_code', '<u2')])

#: One drive's RxPDO / TxPDO as the frame carries it (the same layout as the dtypes).
RXPDO: Final = struct.Struct('<Hbh')
TXPDO: Final = struct.Struct('<HbiihiH')
assert RXPDO.size == RXPDO_DTYPE.itemsize and TXPDO.size == TXPDO_DTYPE.itemsize

PERMILLE: Final = 1000.0

_INT_RANGE: Final[dict[type, tuple[float, float]]] = {
    dtype: (float(np.iinfo(dtype).min), float(np.iinfo(dtype).max))
    for dtype in (np.int8, np.int16, np.int32, np.uint16)}


def quantize(value: ArrayLike, step: ArrayLike, dtype: type) -> np.ndarray:
    """``rint(value / step)`` saturated to the range of the integer ``dtype``.

    ``+-inf`` saturate to the range ends; NaN has no integer value and raises ValueError.
    """
    if dtype not in _INT_RANGE:
        raise ValueError(f'process data integers are int8, int16, int32 or uint16, got {dtype}')
    step = np.asarray(step, dtype=float)
    low, high = _INT_RANGE[dtype]
    return _quantize(value, step, low * step, high * step, dtype)


def _quantize(value: ArrayLike, step: np.ndarray | float, low: np.ndarray | float,
              high: np.ndarray | float, dtype: type) -> np.ndarray:
    x = np.asarray(value, dtype=float)
    if np.logical_or.reduce(np.isnan(x), axis=None):
        raise ValueError('cannot encode NaN as process data')
    # Saturate before dividing: no overflow for huge values, and the result is in range.
    return np.rint(np.minimum(np.maximum(x, low), high) / step).astype(dtype)


def rxpdo_image(controlword: ArrayLike, modes_of_operation: ArrayLike,
                target_torque: ArrayLike) -> np.ndarray:
    """The RxPDO image (RXPDO_DTYPE) of n drives from its integer fields."""
    controlword = np.asarray(controlword)
    image = np.zeros(controlword.shape, dtype=RXPDO_DTYPE)
    image['controlword'] = controlword
    image['modes_of_operation'] = modes_of_operation
    image['target_torque'] = target_torque
    return image


def txpdo_image(statusword: ArrayLike, modes_of_operation_display: ArrayLike,
                position_actual: ArrayLike, velocity_actual: ArrayLike, torque_actual: ArrayLike,
                torque_sensor: ArrayLike, error_code: ArrayLike) -> np.ndarray:
    """The TxPDO image (TXPDO_DTYPE) of n drives from its integer fields (in its order)."""
    statusword = np.asarray(statusword)
    image = np.zeros(statusword.shape, dtype=TXPDO_DTYPE)
    image['statusword'] = statusword
    image['modes_of_operation_display'] = modes_of_operation_display
    image['position_actual'] = position_actual
    image['velocity_actual'] = velocity_actual
    image['torque_actual'] = torque_actual
    image['torque_sensor'] = torque_sensor
    image['error_code'] = error_code
    return image


class PdoScaling:
    """The integer scaling of n drives' process data.

    ``rated_torque`` (n,) Nm: 1000 per mille; ``increments_per_rev``: encoder increments per
    revolution; ``torque_sensor_resolution``: Nm per count of the joint torque sensor value.
    All methods work on (n,) arrays, one entry per drive.
    """

    def __init__(self, rated_torque: ArrayLike, increments_per_rev: int = 2**19,
                 torque_sensor_resolution: float = 0.01) -> None:
        rated = np.array(rated_torque, dtype=float)
        if rated.ndim != 1 or rated.size == 0:
            raise ValueError(f'rated_torque must be a non-empty 1-D array, got shape {rated.shape}')
        if not np.all(np.isfinite(rated)) or np.any(rated <= 0.0):
            raise ValueError(f'rated_torque must be finite and > 0, got {rated.tolist()}')
        if isinstance(increments_per_rev, bool) \
                or not isinstance(increments_per_rev, (int, np.integer)) or increments_per_rev <= 0:
            raise ValueError(f'encoder resolution must be a positive integer (increments per '
                             f'revolution), got {increments_per_rev!r}')
        if isinstance(torque_sensor_resolution, bool) or not isinstance(
                torque_sensor_resolution, (int, float)) \
                or not (math.isfinite(torque_sensor_resolution) and torque_sensor_resolution > 0):
            raise ValueError(f'torque sensor resolution must be finite and > 0 Nm per count, '
                             f'got {torque_sensor_resolution!r}')
        rated.flags.writeable = False
        self.rated_torque = rated
        self.increments_per_rev = int(increments_per_rev)
        self.torque_sensor_resolution = float(torque_sensor_resolution)
        self._torque_step = rated / PERMILLE
        self._torque_step.flags.writeable = False
        self._angle_step = 2.0 * math.pi / self.increments_per_rev
        # Saturation bounds in physical units, (low, high) per field.
        int16_low, int16_high = _INT_RANGE[np.int16]
        int32_low, int32_high = _INT_RANGE[np.int32]
        self._torque_low = int16_low * self._torque_step
        self._torque_high = int16_high * self._torque_step
        self._angle_low = int32_low * self._angle_step
        self._angle_high = int32_high * self._angle_step
        self._sensor_low = int32_low * self.torque_sensor_resolution
        self._sensor_high = int32_high * self.torque_sensor_resolution
        #: Torque (step, low, high) per drive as plain floats (Nm), for the list forms.
        self.torque_fields = tuple(zip(self._torque_step.tolist(), self._torque_low.tolist(),
                                        self._torque_high.tolist(), strict=True))
        #: The torque step per drive (Nm) and the torque range (Nm) inside which no drive's
        #: int16 saturates, as plain floats, for the list forms.
        self.torque_steps = tuple(self._torque_step.tolist())
        self.torque_in_range = (float(np.max(self._torque_low)), float(np.min(self._torque_high)))
        # Input ranges that cannot saturate, for the list forms' fast path.
        self._angle_in_range = (self._angle_low, self._angle_high)
        self._sensor_in_range = (self._sensor_low, self._sensor_high)

    @property
    def size(self) -> int:
        return int(self.rated_torque.size)

    @property
    def torque_step(self) -> np.ndarray:
        """The torque resolution per drive, Nm (one per mille of rated torque)."""
        return self._torque_step

    @property
    def angle_step(self) -> float:
        """The position resolution, rad (velocity: rad/s), one encoder increment."""
        return self._angle_step

    def encode_torque(self, torque_nm: ArrayLike) -> np.ndarray:
        """Target torque 0x6071 / torque actual 0x6077: int16 per mille of rated torque
        (saturates at +-32767 = 32.767 x rated)."""
        return _quantize(torque_nm, self._torque_step, self._torque_low, self._torque_high,
                         np.int16)

    def decode_torque(self, permille: ArrayLike) -> np.ndarray:
        """Torque in Nm from per mille (0x6071 or 0x6077)."""
        return np.asarray(permille, dtype=float) * self._torque_step

    def encode_angle(self, angle: ArrayLike) -> np.ndarray:
        """Position actual 0x6064 (rad) or velocity actual 0x606C (rad/s) to int32 increments."""
        return _quantize(angle, self._angle_step, self._angle_low, self._angle_high, np.int32)

    def decode_angle(self, increments: ArrayLike) -> np.ndarray:
        """rad or rad/s from int32 increments."""
        return np.asarray(increments, dtype=float) * self._angle_step

    def encode_sensor_torque(self, torque_nm: ArrayLike) -> np.ndarray:
        """Joint torque sensor value, int32 counts of the sensor resolution."""
        return _quantize(torque_nm, self.torque_sensor_resolution, self._sensor_low,
                         self._sensor_high, np.int32)

    def decode_sensor_torque(self, counts: ArrayLike) -> np.ndarray:
        """Nm from joint torque sensor counts."""
        return np.asarray(counts, dtype=float) * self.torque_sensor_resolution

    # -- the same on plain lists of n floats (see the module docstring) -----------------------

    def torque_to_counts(self, torque_nm: Sequence[float]) -> list[float]:
        """:meth:`encode_torque` on a list; the counts are integral floats."""
        if _inside(torque_nm, self.torque_in_range):
            return [rint(x / step) for x, step in zip(torque_nm, self.torque_steps)]
        return [_saturated_count(x, step, low, high)
                for x, (step, low, high) in zip(torque_nm, self.torque_fields, strict=True)]

    def counts_to_torque(self, permille: Sequence[float]) -> list[float]:
        """:meth:`decode_torque` on a list."""
        return [k * step for k, step in zip(permille, self.torque_steps, strict=True)]

    def angle_to_counts(self, angle: Sequence[float]) -> list[float]:
        """:meth:`encode_angle` on a list; the counts are integral floats."""
        step = self._angle_step
        if _inside(angle, self._angle_in_range):
            return [rint(x / step) for x in angle]
        low, high = self._angle_low, self._angle_high
        return [_saturated_count(x, step, low, high) for x in angle]

    def counts_to_angle(self, increments: Sequence[float]) -> list[float]:
        """:meth:`decode_angle` on a list."""
        step = self._angle_step
        return [k * step for k in increments]

    def sensor_torque_to_counts(self, torque_nm: Sequence[float]) -> list[float]:
        """:meth:`encode_sensor_torque` on a list; the counts are integral floats."""
        step = self.torque_sensor_resolution
        if _inside(torque_nm, self._sensor_in_range):
            return [rint(x / step) for x in torque_nm]
        low, high = self._sensor_low, self._sensor_high
        return [_saturated_count(x, step, low, high) for x in torque_nm]

    def counts_to_sensor_torque(self, counts: Sequence[float]) -> list[float]:
        """:meth:`decode_sensor_torque` on a list."""
        step = self.torque_sensor_resolution
        return [k * step for k in counts]

    # Encoded and decoded in one pass: the values as the process data carries them.

    def round_torque(self, torque_nm: Sequence[float]) -> list[float]:
        """``counts_to_torque(torque_to_counts(torque_nm))``."""
        if _inside(torque_nm, self.torque_in_range):
            return [rint(x / step) * step for x, step in zip(torque_nm, self.torque_steps)]
        return self.counts_to_torque(self.torque_to_counts(torque_nm))

    def round_angle(self, angle: Sequence[float]) -> list[float]:
        """``counts_to_angle(angle_to_counts(angle))``."""
        if _inside(angle, self._angle_in_range):
            step = self._angle_step
            return [rint(x / step) * step for x in angle]
        return self.counts_to_angle(self.angle_to_counts(angle))

    def round_sensor_torque(self, torque_nm: Sequence[float]) -> list[float]:
        """``counts_to_sensor_torque(sensor_torque_to_counts(torque_nm))``."""
        if _inside(torque_nm, self._sensor_in_range):
            step = self.torque_sensor_resolution
            return [rint(x / step) * step for x in torque_nm]
        return self.counts_to_sensor_torque(self.sensor_torque_to_counts(torque_nm))

    def round_measurements(self, position: Sequence[float], velocity: Sequence[float],
                           torque_nm: Sequence[float], sensor_nm: Sequence[float], *,
                           on_grid: bool = False
                           ) -> tuple[list[float], list[float], list[float], list[float]]:
        """The four TxPDO measurements rounded as the process data carries them: ``round_angle``
        of position and velocity, ``round_torque``, ``round_sensor_torque`` (one call, one
        range check, for the bus's per-cycle feedback).

        ``on_grid``: ``position`` and ``torque_nm`` already are process-data values (multiples
        of the steps, e.g. a quantised encoder and the torque the bus applied), so they are
        returned unchanged (as lists): rounding is the identity on such values
        (``rint(k * step / step) = k`` for every ``|k| < 2**51``), and skipping it saves two
        passes. Out-of-range values still saturate.
        """
        if not math.isfinite(sum(position) + sum(velocity) + sum(torque_nm) + sum(sensor_nm)):
            return (self.round_angle(position), self.round_angle(velocity),
                    self.round_torque(torque_nm), self.round_sensor_torque(sensor_nm))
        return self.round_finite_measurements(position, velocity, torque_nm, sensor_nm,
                                              on_grid=on_grid)

    def round_finite_measurements(self, position: Sequence[float], velocity: Sequence[float],
                                  torque_nm: Sequence[float], sensor_nm: Sequence[float], *,
                                  on_grid: bool = False
                                  ) -> tuple[list[float], list[float], list[float], list[float]]:
        """:meth:`round_measurements` of values the caller has checked to be finite (the bus
        does, to fault a drive on a non-finite one)."""
        low, high = self._angle_in_range
        t_low, t_high = self.torque_in_range
        s_low, s_high = self._sensor_in_range
        if not (low <= min(position) and max(position) <= high
                and low <= min(velocity) and max(velocity) <= high
                and t_low <= min(torque_nm) and max(torque_nm) <= t_high
                and s_low <= min(sensor_nm) and max(sensor_nm) <= s_high):
            return (self.round_angle(position), self.round_angle(velocity),
                    self.round_torque(torque_nm), self.round_sensor_torque(sensor_nm))
        step, resolution = self._angle_step, self.torque_sensor_resolution
        velocity_rounded = [rint(x / step) * step for x in velocity]
        sensor_rounded = [rint(x / resolution) * resolution for x in sensor_nm]
        if on_grid:
            return list(position), velocity_rounded, list(torque_nm), sensor_rounded
        return ([rint(x / step) * step for x in position], velocity_rounded,
                [rint(x / t_step) * t_step for x, t_step in zip(torque_nm, self.torque_steps)],
                sensor_rounded)


def _inside(values: Sequence[float], bounds: tuple[float, float]) -> bool:
    """Every value finite and within ``bounds``, where no saturation can occur (NaN: False)."""
    return math.isfinite(sum(values)) and bounds[0] <= min(values) and max(values) <= bounds[1]


def _saturated_count(x: float, step: float, low: float, high: float) -> float:
    """``rint(clip(x, low, high) / step)`` of one value (+-inf saturate); NaN raises."""
    if x != x:
        raise ValueError('cannot encode NaN as process data')
    return float(round((low if x < low else high if x > high else x) / step))

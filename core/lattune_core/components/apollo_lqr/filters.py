"""Apollo's signal filters as the lateral controller uses them, ported line by line.

- :func:`lpf_coefficients` and :class:`DigitalFilter`: ``common/filters/digital_filter*.cc``,
  the second-order Butterworth low-pass on the steering command (``LpfCoefficients``, the
  bilinear transform without pre-warping, and the direct-form filter with its dead zone);
- :class:`MeanFilter`: ``common/filters/mean_filter.cc``, the mean of a sliding window
  without its smallest and largest value (the navigation-mode error filter);
- :class:`LeadlagController`: ``control/common/leadlag_controller.cc`` (wheelos/apollo-lite
  @ 81df115), the lead-lag compensator that augments the lateral-error feedback below the
  switch speed when ``enable_reverse_leadlag_compensation`` is set.
"""

from __future__ import annotations

import math
from collections import deque

K_DOUBLE_EPSILON = 1e-6  # digital_filter.cc's kDoubleEpsilon


def lpf_coefficients(ts: float, cutoff_freq: float) -> tuple[list[float], list[float]]:
    """(denominators, numerators) of the 2nd-order Butterworth low-pass (``LpfCoefficients``)."""
    wa = 2.0 * math.pi * cutoff_freq
    alpha = wa * ts / 2.0
    alpha_sqr = alpha * alpha
    tmp_term = math.sqrt(2.0) * alpha + alpha_sqr
    gain = alpha_sqr / (1.0 + tmp_term)
    den = [
        1.0,
        2.0 * (alpha_sqr - 1.0) / (1.0 + tmp_term),
        (1.0 - math.sqrt(2.0) * alpha + alpha_sqr) / (1.0 + tmp_term),
    ]
    return den, [gain, 2.0 * gain, gain]


class DigitalFilter:
    """``DigitalFilter``: y[0] = (Σ num·x − Σ den[1:]·y[1:]) / den[0], from rest."""

    def __init__(self, denominators: list[float], numerators: list[float]) -> None:
        self.denominators = list(denominators)
        self.numerators = list(numerators)
        self.x_values: deque[float] = deque([0.0] * len(numerators))
        self.y_values: deque[float] = deque([0.0] * len(denominators))
        self.dead_zone = 0.0
        self.last = 0.0

    def filter(self, x_insert: float) -> float:
        self.x_values.pop()
        self.x_values.appendleft(x_insert)
        xside = _compute(self.x_values, self.numerators, 0)
        self.y_values.pop()
        yside = _compute(self.y_values, self.denominators, 1)
        y_insert = 0.0
        if abs(self.denominators[0]) > K_DOUBLE_EPSILON:
            y_insert = (xside - yside) / self.denominators[0]
        self.y_values.appendleft(y_insert)
        return self._update_last(y_insert)

    def _update_last(self, value: float) -> float:
        if abs(value - self.last) < self.dead_zone:
            return self.last
        self.last = value
        return value


def _compute(values: deque[float], coefficients: list[float], start: int) -> float:
    total = 0.0
    for i, value in enumerate(values, start):
        total += value * coefficients[i]
    return total


class MeanFilter:
    """``MeanFilter``: the window's mean without its min and max once it holds 3 values.

    The min and max are kept as monotone queues of (time, value), time counted modulo
    2·window as ``std::uint_fast8_t`` is in the source.
    """

    def __init__(self, window_size: int) -> None:
        if not 0 < window_size <= 127:
            raise ValueError(f"mean filter window size must be in 1..127, got {window_size}")
        self.window_size = window_size
        self.values: deque[float] = deque()
        self.min_candidates: deque[tuple[int, float]] = deque()
        self.max_candidates: deque[tuple[int, float]] = deque()
        self.time = 0
        self.sum = 0.0

    def update(self, measurement: float) -> float:
        self.time = (self.time + 1) % (2 * self.window_size)
        if len(self.values) == self.window_size:
            self._remove_earliest()
        self._insert(measurement)
        if len(self.values) > 2:
            low = self.min_candidates[0][1] if self.min_candidates else math.inf
            high = self.max_candidates[0][1] if self.max_candidates else -math.inf
            return (self.sum - low - high) / float(len(self.values) - 2)
        return self.sum / float(len(self.values))

    def _should_pop_oldest(self, old_time: int) -> bool:
        if old_time < self.window_size:
            return old_time + self.window_size == self.time
        if self.time < self.window_size:
            return old_time == self.time + self.window_size
        return False

    def _remove_earliest(self) -> None:
        removed = self.values.popleft()
        self.sum -= removed
        if self._should_pop_oldest(self.min_candidates[0][0]):
            self.min_candidates.popleft()
        if self._should_pop_oldest(self.max_candidates[0][0]):
            self.max_candidates.popleft()

    def _insert(self, value: float) -> None:
        self.values.append(value)
        self.sum += value
        while self.min_candidates and self.min_candidates[-1][1] > value:
            self.min_candidates.pop()
        self.min_candidates.append((self.time, value))
        while self.max_candidates and self.max_candidates[-1][1] < value:
            self.max_candidates.pop()
        self.max_candidates.append((self.time, value))


class LeadlagController:
    """``LeadlagController``: β(τs + 1)/(ατs + 1) by Tustin at ``dt``, direct form II,
    the inner state saturated at ±``saturation``."""

    def __init__(self, alpha: float, beta: float, tau: float, saturation: float, dt: float):
        self.saturation_high = abs(saturation)
        self.saturation_low = -abs(saturation)
        self.previous_output = 0.0
        self.previous_innerstate = 0.0
        self.innerstate = 0.0
        a1, a0, b1, b0 = alpha * tau, 1.0, beta * tau, beta
        self.enabled = dt > 0.0 and 2 * a1 + dt * a0 > 0.0
        self.kn1 = 2 * b1 + dt * b0
        self.kn0 = dt * b0 - 2 * b1
        self.kd1 = 2 * a1 + dt * a0
        self.kd0 = dt * a0 - 2 * a1

    def control(self, error: float, dt: float) -> float:
        if not self.enabled:
            return error  # the source's unity compensator when the transform failed
        if dt <= 0.0:
            return self.previous_output
        self.innerstate = (error - self.previous_innerstate * self.kd0) / self.kd1
        self.innerstate = min(max(self.innerstate, self.saturation_low), self.saturation_high)
        output = self.innerstate * self.kn1 + self.previous_innerstate * self.kn0
        self.previous_innerstate = self.innerstate
        self.previous_output = output
        return output

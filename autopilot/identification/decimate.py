"""400 Hz -> 50 Hz decimation with an anti-alias filter (spec §6: IMU at 400 Hz, estimator at
50 Hz).

A Butterworth low-pass (default 4th order, 12 Hz corner: -3 dB at 12 Hz, about -30 dB at the
25 Hz Nyquist frequency of the 50 Hz output) runs at the input rate on every channel, in
second-order sections (transposed direct form II), and every ``factor``-th filtered sample is
returned. The same linear time-invariant filter on every signal leaves any static linear
relation between them (y = A x + B u, what the identification fits) exactly intact; its
group delay (about 25 ms at low frequency) is common to all channels. The filter starts in
steady state on the first sample (no start-up transient). Non-finite input samples would
poison the filter state forever, so they are passed through as NaN for that output instead
and the filter state is not updated with them.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfilt, sosfilt_zi


class Decimator:
    """``push(x)`` per input sample (a vector of channels); returns the 50 Hz sample on the
    first call and every ``factor``-th call after it, else None."""

    def __init__(self, factor: int = 8, fs_in_hz: float = 400.0, cutoff_hz: float = 12.0,
                 order: int = 4) -> None:
        if not isinstance(factor, int) or factor < 1:
            raise ValueError("factor must be a positive integer")
        if not 0.0 < cutoff_hz < 0.5 * fs_in_hz:
            raise ValueError("cutoff must be between 0 and the input Nyquist frequency")
        self.factor = factor
        self.fs_in_hz = float(fs_in_hz)
        self.sos = butter(order, cutoff_hz, fs=fs_in_hz, output="sos")
        self._zi_unit = sosfilt_zi(self.sos)  # (n_sections, 2) for a unit step
        self._z = None
        self._k = 0
        self._bad = False

    @property
    def fs_out_hz(self) -> float:
        return self.fs_in_hz / self.factor

    def reset(self) -> None:
        self._z = None
        self._k = 0
        self._bad = False

    def push(self, x: np.ndarray) -> np.ndarray | None:
        x = np.asarray(x, dtype=float).reshape(-1)
        finite = bool(np.all(np.isfinite(x)))
        if self._z is None and finite:
            self._z = self._zi_unit[:, :, None] * x[None, None, :]
        if finite and self._z is not None:
            y = x
            z = self._z
            for s, (b0, b1, b2, _a0, a1, a2) in enumerate(self.sos):
                out = b0 * y + z[s, 0]
                z[s, 0] = b1 * y - a1 * out + z[s, 1]
                z[s, 1] = b2 * y - a2 * out
                y = out
        else:
            y = np.full(x.shape, np.nan)
            self._bad = True
        emit = self._k % self.factor == 0
        self._k += 1
        if not emit:
            return None
        if self._bad:
            self._bad = False
            return np.full(x.shape, np.nan)
        return y.copy()

    def push_batch(self, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """``push`` for each row of ``rows`` (n, channels); returns the ``(row index, 50 Hz
        sample)`` pairs it emits. A finite batch on a started filter goes through one
        vectorised ``sosfilt`` call (the same transposed direct form II sections, state and
        emission phase as ``push``, ~10x cheaper than row by row); anything else row by row."""
        rows = np.asarray(rows, dtype=float)
        n = len(rows)
        if self._z is not None and not self._bad and bool(np.all(np.isfinite(rows))):
            y, self._z = sosfilt(self.sos, rows, axis=0, zi=self._z)
            first = (-self._k) % self.factor
            self._k += n
            return [(i, y[i].copy()) for i in range(first, n, self.factor)]
        out = []
        for k in range(n):
            d = self.push(rows[k])
            if d is not None:
                out.append((k, d))
        return out

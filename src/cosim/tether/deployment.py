"""The deployed length l(t) in closed form, one smooth piece at a time.

Every phase of the note's rate law (Eq. 23, with the Omega and bracket the print drops),
stationkeeping, and a rate held over a communication step all have the form

    l(t) = a + b exp(c (t - t0)) + d (t - t0)

so one small class covers them. The pieces join where d2l/dt2 jumps (l = l1, l = l2);
the simulator integrates up to a join and restarts there, never across it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class LengthPiece:
    t0: float
    t_end: float  # end of validity (math.inf for the last piece)
    a: float
    b: float
    c: float
    d: float

    def length(self, t: float) -> float:
        s = t - self.t0
        return self.a + self.b * math.exp(self.c * s) + self.d * s

    def rate(self, t: float) -> float:
        return self.b * self.c * math.exp(self.c * (t - self.t0)) + self.d

    def acceleration(self, t: float) -> float:
        return self.b * self.c * self.c * math.exp(self.c * (t - self.t0))

    def time_of(self, target: float) -> float:
        """First time >= t0 at which l reaches `target`, math.inf if it does not here."""
        if self.b == 0.0 or self.c == 0.0:
            rate = self.d + self.b * self.c
            if rate == 0.0:
                return math.inf
            s = (target - self.a - self.b) / rate
        elif self.d == 0.0:
            ratio = (target - self.a) / self.b
            if ratio <= 0.0:
                return math.inf
            s = math.log(ratio) / self.c
        else:  # not produced by the laws below
            raise NotImplementedError("mixed exponential and linear piece")
        t = self.t0 + s
        return t if s >= 0.0 and t <= self.t_end else math.inf


def constant_length(t0: float, length: float) -> list[LengthPiece]:
    return [LengthPiece(t0, math.inf, length, 0.0, 0.0, 0.0)]


def held_rate(t0: float, t_end: float, length: float, rate: float) -> list[LengthPiece]:
    """l' held at `rate` over [t0, t_end] (an externally commanded rate)."""
    return [LengthPiece(t0, t_end, length, 0.0, 0.0, rate)]


def rate_law(t0: float, l0: float, alpha: float, omega: float, l1: float, l2: float,
             length_max: float) -> list[LengthPiece]:
    """The note's law from length l0 at time t0, as consecutive pieces.

    dl/dt = k l              for l < l1       (k = alpha Omega)
          = k l1             for l1 <= l < l2
          = k (l1 - (l - l2)) for l >= l2      (approaches l2 + l1; equals L when l1 = L - l2)
    """
    k = alpha * omega
    pieces: list[LengthPiece] = []
    t, length = t0, l0
    if k == 0.0:
        return constant_length(t0, l0)
    if length < l1:
        t_next = t + math.log(l1 / length) / k
        pieces.append(LengthPiece(t, t_next, 0.0, length, k, 0.0))
        t, length = t_next, l1
    if length < l2:
        t_next = t + (l2 - length) / (k * l1)
        pieces.append(LengthPiece(t, t_next, length, 0.0, 0.0, k * l1))
        t, length = t_next, l2
    # l = l2 + l1 - (l2 + l1 - l_start) exp(-k (t - t_start))
    final = l2 + l1
    pieces.append(LengthPiece(t, math.inf, final, length - final, -k, 0.0))
    if final > length_max + 1e-9:
        # The law overshoots L when l1 > L - l2: stop at L (the tether is all out).
        last = pieces[-1]
        t_full = last.time_of(length_max)
        pieces[-1] = LengthPiece(last.t0, t_full, last.a, last.b, last.c, last.d)
        pieces.append(LengthPiece(t_full, math.inf, length_max, 0.0, 0.0, 0.0))
    return pieces


def piece_at(pieces: list[LengthPiece], t: float) -> LengthPiece:
    for piece in pieces:
        if t < piece.t_end:
            return piece
    return pieces[-1]

"""Where the spatial backbone is cut: tendon terminations, point loads, sample points
and the discs split it into pieces, each integrated with its share of the steps."""

from __future__ import annotations

import math
from typing import NamedTuple

from ._solver import SpatialSolver


class Cut(NamedTuple):
    """What happens at the end of a piece (all static)."""

    ending: tuple[int, ...]  # tendons that terminate here
    continuing: tuple[int, ...]  # tendons active on both sides
    loads: tuple[int, ...]  # indices of the point forces applied here
    samples: tuple[int, ...]  # indices of the sample points here
    tip: bool
    disc: bool = False  # a disc here: the continuing tendons lose tension to friction


class Piece(NamedTuple):
    start: float  # m
    end: float | None  # m; None: the tip (the robot's possibly traced length)
    steps: int
    active: tuple[int, ...]  # tendons along this piece
    cut: Cut
    discs_passed: int = 0  # the discs before this piece (each a friction drop)


def layout(ends: tuple[float | None, ...], length: float, load_at: tuple[float, ...],
           sample_at: tuple[float, ...], solver: SpatialSolver, discs: tuple[float, ...] = ()) -> tuple[Piece, ...]:
    """The pieces of the backbone between cuts, from static arc lengths (m): tendon
    `ends` (None = tip), point-load positions, sample positions and `discs` (where
    tendons lose tension to friction). A position within 1e-12 L of the tip is the
    tip."""
    tol = 1e-12 * length

    def key(s):
        return None if s is None or abs(s - length) <= tol else s

    ends = tuple(key(s) for s in ends)
    load_at = tuple(key(s) for s in load_at)
    sample_at = tuple(key(s) for s in sample_at)
    discs = tuple(key(s) for s in discs)
    interior = sorted({s for s in (*ends, *load_at, *sample_at, *discs) if s is not None})
    pieces = []
    start = 0.0
    for s in [*interior, None]:
        stop = length if s is None else s
        steps = max(solver.min_piece_steps, math.ceil(solver.steps * (stop - start) / length - 1e-9))
        active = tuple(i for i, e in enumerate(ends) if e is None or e >= stop - tol)
        ending = tuple(i for i, e in enumerate(ends) if e == s)
        continuing = tuple(i for i in active if i not in ending)
        cut = Cut(
            ending=ending,
            continuing=continuing,
            loads=tuple(j for j, a in enumerate(load_at) if a == s),
            samples=tuple(j for j, a in enumerate(sample_at) if a == s),
            tip=s is None,
            disc=s is not None and s in discs,
        )
        passed = sum(1 for a in discs if a is not None and a <= start + tol)
        pieces.append(Piece(start, s, steps, active, cut, passed))
        start = stop
    return tuple(pieces)


def groups(pieces: tuple[Piece, ...]) -> list[tuple[Piece, ...]]:
    """Runs of consecutive pieces that one `lax.scan` can integrate: the same steps
    and active tendons, each but the last ending at a cut that only applies point
    loads or takes samples (no tendon ends there, not the tip); the last piece's cut
    (a termination, the tip) is applied after the scan. Sensors or loads at every disc
    then cost one traced integration, the tip's piece included, not one per disc (the
    compile time)."""

    def simple(piece):
        return not piece.cut.ending and not piece.cut.tip

    groups: list[list[Piece]] = []
    for piece in pieces:
        last = groups[-1] if groups else None
        if (last is not None and simple(last[-1]) and piece.steps == last[-1].steps
                and piece.active == last[-1].active
                and (len(last) == 1 or last[-1].cut.disc == last[0].cut.disc)):
            last.append(piece)
        else:
            groups.append([piece])
    return [tuple(g) for g in groups]

"""The Pareto front of tracking error (or the objective) against pump movement."""

from __future__ import annotations

from collections.abc import Sequence


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points when both coordinates are minimised, by increasing first coordinate.

    Parameters
    ----------
    points : sequence of (float, float)
        (pump movement [h^-1], objective [its unit]) of each candidate; non-finite points are skipped.

    Returns
    -------
    list of int
        Indices into ``points``: no other point is at least as good in both coordinates and better
        in one. Of exact duplicates the first is kept.
    """
    order = sorted((i for i, (x, y) in enumerate(points) if x == x and y == y and abs(x) != float("inf")
                    and abs(y) != float("inf")), key=lambda i: (points[i][0], points[i][1], i))
    front: list[int] = []
    best = float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


__all__ = ["pareto_front"]
